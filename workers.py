"""The worker processes behind env_aow.AowEnv: one per core, each stepping its worlds.

Each worker closes the parent's pipe ends it inherits and exits with the parent (Linux's
parent-death signal, else a watchdog thread on the parent pid). A worker that dies, raises
or sends nothing for worker_timeout_s makes the env stop every worker and raise WorkerError
naming it, its pid and how it ended; closing never hangs. Its own file because none of it is
the paper's (whose Sec. III simulates 4096 robots on one GPU): a reader of env_aow.py can skip
it, and AowEnv keeps its interface.
Imports: numpy and the standard library.
"""
from __future__ import annotations

import atexit
import ctypes
import multiprocessing as mp
import os
import signal
import sys
import threading
import time
import traceback
import weakref

import numpy as np

# the parent checks a quiet worker's pulse this often (s); prctl's option number (linux/prctl.h)
WORKER_POLL_S, PR_SET_PDEATHSIG = 0.5, 1
BUILD_TIMEOUT_MIN_S = 60.0    # a build is no step, and a busy machine builds slowly


def concat_results(parts):
    """Results of several worlds as one: arrays end to end along the robot axis, dicts key by
    key (a key some worlds lack is joined over those that have it), numbers summed."""
    if isinstance(parts[0], dict):
        keys = dict.fromkeys(key for part in parts for key in part)
        return {key: concat_results([part[key] for part in parts if key in part]) for key in keys}
    return np.concatenate(parts) if isinstance(parts[0], np.ndarray) else sum(parts)


class WorkerError(RuntimeError):
    """A worker process died, hung (silent for worker_timeout_s) or raised; the env has stopped them all."""


def _leave_with_parent(inherited, parent_pid, death_signal):
    """Worker start: close the parent's pipe ends copied in by fork; exit when the parent dies."""
    for conn in inherited:                       # open here, a dead parent's pipes would never read EOF
        conn.close()
    if death_signal and sys.platform.startswith("linux"):
        # the kernel kills this process when the thread that started it ends (kill -9 included)
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, ctypes.c_ulong(signal.SIGKILL))

    def watch():                                 # portable fallback: an orphan's parent pid changes
        while os.getppid() == parent_pid:
            time.sleep(1.0)
        os._exit(1)
    threading.Thread(target=watch, name="env_aow-parent-watch", daemon=True).start()


def _worker(conn, build, args, inherited, parent_pid, death_signal):
    """Worker process: the worlds build(*args) returns, driven by (method, per-world args,
    concat) messages."""
    for stop in (signal.SIGINT, signal.SIGTERM):  # the trainer's: it checkpoints, then closes us
        signal.signal(stop, signal.SIG_IGN)
    _leave_with_parent(inherited, parent_pid, death_signal)
    try:
        try:
            worlds = build(*args)
        except Exception:
            return conn.send(("error", traceback.format_exc()))
        conn.send(("ok", None))
        while (msg := conn.recv())[0] != "close":
            try:
                out = [getattr(world, msg[0])(*args) for world, args in zip(worlds, msg[1])]
                reply = ("ok", concat_results(out) if msg[2] else out)
            except Exception:
                reply = ("error", traceback.format_exc())
            conn.send(reply)
    except (EOFError, OSError):                                  # the parent has gone (EOF, a broken pipe)
        return


_ENVS_WITH_WORKERS = weakref.WeakSet()          # what _stop_at_exit stops; a closed env leaves it


def _stop_at_exit():
    """Interpreter exit: the workers of every env not closed (an exception, a forgotten close())."""
    for env in list(_ENVS_WITH_WORKERS):
        env._stop_workers()




class WorkerPool:
    """The process side of AowEnv (its base class): procs, conns, worlds (in-process) and the
    robots of each world and worker, which AowEnv sets before _start_workers."""

    def _start_workers(self, build, specs):
        """One process per worker, each building its worlds with build(cfg, its specs, its
        name); returns once all are ready."""
        # fork: fast, and the workers touch only numpy and pybullet (never torch)
        ctx = mp.get_context("fork" if sys.platform.startswith("linux") else "spawn")
        forked = ctx.get_start_method() == "fork"
        # the parent-death signal follows the starting thread: only the main thread lives as long
        death_signal = threading.current_thread() is threading.main_thread()
        for k, worlds in enumerate(self.worlds_of_worker):
            parent, child = ctx.Pipe()
            inherited = [parent, *self.conns] if forked else []     # fork copies them into the worker
            args = (self.cfg, [specs[i] for i in worlds], f"worker {k}")
            self.procs.append(ctx.Process(target=_worker, daemon=True, args=(
                child, build, args, inherited, os.getpid(), death_signal)))
            self.procs[-1].start()
            child.close()                        # the worker's end lives there alone: its death reads as EOF
            self.conns.append(parent)
        # a script ending without close() would hang at exit: multiprocessing's own exit hook
        # SIGTERMs daemonic children (ours ignore it) and joins them; this hook, registered
        # after that one, runs first (atexit is last-in first-out) and kills them; one hook for all envs
        atexit.unregister(_stop_at_exit)
        atexit.register(_stop_at_exit)
        _ENVS_WITH_WORKERS.add(self)
        for k, robots in enumerate(self.robots_of_worker):
            timeout = max(self.cfg.sim.worker_timeout_s, BUILD_TIMEOUT_MIN_S) * (1 + len(robots) / 256)
            self._answer(k, "the build", timeout)

    def worker_pids(self) -> list:
        """Process ids of the workers (empty in-process or once closed)."""
        return [proc.pid for proc in self.procs]

    def _send(self, k, msg):
        """msg to worker k; a broken pipe is a dead worker."""
        try:
            self.conns[k].send(msg)
        except OSError:
            self._fail(k, msg[0])

    def _answer(self, k, name, timeout_s):
        """Worker k's reply to `name`, waited for in slices that check it is alive; else WorkerError."""
        conn, proc, deadline = self.conns[k], self.procs[k], time.monotonic() + timeout_s
        while not conn.poll(WORKER_POLL_S):
            if not proc.is_alive():
                self._fail(k, name)
            if time.monotonic() > deadline:
                self._fail(k, name, f"sent nothing for {timeout_s:.0f} s")
        try:
            status, value = conn.recv()
        except (EOFError, OSError):                              # the worker died and closed its end
            self._fail(k, name)
        if status != "ok":
            self._fail(k, name, f"raised:\n{value}")
        return value

    def _fail(self, k, name, how=None):
        """Stop every worker, then raise WorkerError naming worker k, its pid and how it ended."""
        proc = self.procs[k]
        if how is None:
            proc.join(timeout=1.0)               # a dying worker's exit code follows its closed pipe
            code, names = proc.exitcode, {int(s): s.name for s in signal.Signals}
            how = "closed its pipe" if code is None else f"exited with code {code}" if code >= 0 else \
                f"was killed by signal {names.get(-code, -code)}"
        message = f"env_aow worker {k} (pid {proc.pid}) {how} (waiting for {name})"
        self._stop_workers()
        raise WorkerError(message) from None

    def _stop_workers(self):
        """End every worker at once with SIGKILL (workers ignore SIGINT and SIGTERM, the trainer's)."""
        for proc in self.procs:
            if proc.is_alive():
                proc.kill()
            proc.join(1.0)
        for conn in self.conns:
            conn.close()
        self.procs, self.conns = [], []
        _ENVS_WITH_WORKERS.discard(self)

    def _call(self, name, per_world_args=None, concat=False):
        """World.name(*args) in every world, the workers in parallel; results in world order, or
        concat: one result per worker (fewer, larger messages), robots as in self.robots_of_worker."""
        per_world_args = per_world_args or [()] * len(self.robots_of_world)
        if self.worlds:
            out = [getattr(world, name)(*args) for world, args in zip(self.worlds, per_world_args)]
            return [concat_results(out)] if concat else out
        if not self.conns:
            raise WorkerError("env_aow: no workers left (the env was closed or stopped by a WorkerError)")
        for k, worlds in enumerate(self.worlds_of_worker):
            self._send(k, (name, [per_world_args[i] for i in worlds], concat))
        answers = [self._answer(k, name, self.cfg.sim.worker_timeout_s) for k in range(len(self.conns))]
        if concat:
            return answers
        results = [None] * len(self.robots_of_world)
        for worlds, answer in zip(self.worlds_of_worker, answers):
            for i, result in zip(worlds, answer):
                results[i] = result
        return results

    def _in_robot_order(self, parts):
        """Concatenated per-worker arrays (or dicts of them) back in robot order (N, ...)."""
        if isinstance(parts[0], dict):
            return {key: self._in_robot_order([part[key] for part in parts]) for key in parts[0]}
        out = np.empty((self.num_envs,) + parts[0].shape[1:], dtype=parts[0].dtype)
        for robots, part in zip(self.robots_of_worker, parts):
            out[robots] = part
        return out

    def _close_workers(self):
        """Ask the workers to exit, end those still there after <= 5 s; never hangs."""
        for conn in self.conns:
            try:
                conn.send(("close", ()))
            except OSError:                      # a dead worker: _stop_workers reaps it
                pass
        deadline = time.monotonic() + min(5.0, self.cfg.sim.worker_timeout_s)   # a healthy one takes ms
        for proc in self.procs:
            proc.join(max(0.0, deadline - time.monotonic()))
        self._stop_workers()
