"""Tests of env_aow.py's worker processes under faults: a dead parent, a killed, stopped or
silent worker, and the summed counters. Each test leaves no process behind: a worker still
alive at the end is resumed and killed.
"""
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import env_aow  # noqa: E402
from env_aow import AowEnv, EnvConfig, WorkerError  # noqa: E402

torch.set_num_threads(1)


def alive(pid):
    """pid is running; a zombie (dead, not yet reaped by its parent) counts as gone."""
    if Path("/proc/self").exists():
        try:
            return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] not in ("Z", "X")
        except (FileNotFoundError, ProcessLookupError):
            return False
    try:
        os.kill(pid, 0)
        return True
    except ProcessLookupError:
        return False


def wait_gone(pids, timeout_s):
    """True once no pid of pids is alive, False after timeout_s."""
    deadline = time.monotonic() + timeout_s
    while any(alive(pid) for pid in pids):
        if time.monotonic() > deadline:
            return False
        time.sleep(0.05)
    return True


def clean_up(pids):
    for pid in pids:
        if alive(pid):
            os.kill(pid, signal.SIGCONT)
            os.kill(pid, signal.SIGKILL)


def make(n=4, workers=2, **kw):
    return AowEnv(env_aow.env_config(num_envs=n, num_workers=workers, **kw))


# a parent that holds an env with 2 workers, says their pids, then sleeps; "thread": the env is
# built in a thread that has ended (Linux's parent-death signal would follow that thread)
PARENT = """
import sys, threading, time
sys.path.insert(0, {root!r})
import torch
import env_aow
from env_aow import AowEnv, EnvConfig
box = []
build = lambda: box.append(AowEnv(env_aow.env_config(num_envs=4, num_workers=2)))
if {in_thread}:
    worker = threading.Thread(target=build)
    worker.start()
    worker.join()
else:
    build()
env = box[0]
env.reset()
env.step(torch.zeros(4, 16))                       # the workers outlive the thread that built them
print(*env.worker_pids(), flush=True)
time.sleep(60)
"""


@pytest.mark.parametrize("sig, in_thread", [(signal.SIGKILL, False), (signal.SIGTERM, False),
                                            (signal.SIGKILL, True)],
                         ids=["kill-9", "sigterm", "kill-9-env-built-in-a-thread"])
def test_workers_die_with_their_parent(sig, in_thread):
    parent = subprocess.Popen([sys.executable, "-c", PARENT.format(root=str(ROOT), in_thread=in_thread)],
                              stdout=subprocess.PIPE, text=True, cwd=ROOT)
    pids = []
    try:
        pids = [int(pid) for pid in parent.stdout.readline().split()]
        assert len(pids) == 2 and all(alive(pid) for pid in pids)
        parent.send_signal(sig)
        parent.wait(10)
        # the parent-death signal at once; the watchdog thread (built in a thread) within ~1 s
        assert wait_gone(pids, 5.0), [pid for pid in pids if alive(pid)]
    finally:
        parent.kill()
        parent.wait()
        clean_up(pids)


def test_a_killed_worker_is_named_by_the_next_step():
    env = make(worker_timeout_s=2)
    env.reset()
    pids = env.worker_pids()
    try:
        os.kill(pids[1], signal.SIGKILL)
        assert wait_gone(pids[1:], 5.0)
        start = time.monotonic()
        # the step's message meets a broken pipe
        with pytest.raises(WorkerError, match=rf"^env_aow worker 1 \(pid {pids[1]}\) was killed by signal "
                                              r"SIGKILL \(waiting for step\)$"):
            env.step(torch.zeros(4, 16))
        assert time.monotonic() - start < 2.0
        assert env.worker_pids() == [] and wait_gone(pids, 2.0)         # the other one stopped too
        with pytest.raises(WorkerError, match="no workers left"):
            env.step(torch.zeros(4, 16))
        env.close()                                                      # a no-op now
    finally:
        clean_up(pids)


def test_a_build_slower_than_worker_timeout_s_is_no_hang():
    # a step timeout far below any build's time (tens of ms): the build waits at least 60 s
    env = make(worker_timeout_s=0.001)
    pids = env.worker_pids()
    try:
        assert len(pids) == 2
        env.close()
        assert wait_gone(pids, 2.0)
    finally:
        clean_up(pids)


def test_a_worker_killed_while_the_parent_waits_is_named():
    env = make(worker_timeout_s=30)
    env.reset()
    pids = env.worker_pids()
    try:
        os.kill(pids[0], signal.SIGSTOP)                                 # it will not answer ...
        threading.Timer(0.3, os.kill, (pids[0], signal.SIGKILL)).start()  # ... then it dies
        start = time.monotonic()
        with pytest.raises(WorkerError, match=rf"worker 0 \(pid {pids[0]}\) was killed by signal SIGKILL"):
            env.step(torch.zeros(4, 16))
        assert time.monotonic() - start < 15.0             # not the 30 s timeout; a busy machine is slow
        assert wait_gone(pids, 2.0)
    finally:
        clean_up(pids)


@pytest.mark.slow
def test_a_stopped_worker_is_named_after_worker_timeout_s():
    env = make(worker_timeout_s=2)
    env.reset()
    pids = env.worker_pids()
    try:
        os.kill(pids[0], signal.SIGSTOP)                                 # hung: alive, silent
        start = time.monotonic()
        with pytest.raises(WorkerError, match=rf"^env_aow worker 0 \(pid {pids[0]}\) sent nothing for 2 s"):
            env.step(torch.zeros(4, 16))
        assert 2.0 <= time.monotonic() - start < 5.0                     # 2 s, then SIGKILL
        assert wait_gone(pids, 2.0)                                      # both ended by the env
    finally:
        clean_up(pids)


# a script that never closes its env: it ends normally, or by an uncaught exception
# (one closed env first, then two left open: one exit hook stops both, and hooks do not pile up)
UNCLOSED = """
import sys
sys.path.insert(0, {root!r})
import env_aow
from env_aow import AowEnv, EnvConfig
import workers
hook = workers._stop_at_exit
workers._stop_at_exit = lambda: (print("exit hook", flush=True), hook())   # counts its calls
AowEnv(env_aow.env_config(num_envs=4, num_workers=2)).close()
envs = [AowEnv(env_aow.env_config(num_envs=4, num_workers=2)) for _ in range(2)]
envs[1].reset()
print(*envs[0].worker_pids(), *envs[1].worker_pids(), flush=True)
if {fail}:
    raise RuntimeError("a bug in the user's script")
"""


@pytest.mark.slow
@pytest.mark.parametrize("fail", [False, True], ids=["normal-end", "uncaught-exception"])
def test_a_script_that_never_closes_its_env_still_exits(fail):
    # without the exit hook: multiprocessing SIGTERMs the workers, which ignore it, and waits forever
    proc = subprocess.Popen([sys.executable, "-c", UNCLOSED.format(root=str(ROOT), fail=fail)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    pids = []
    try:
        pids = [int(pid) for pid in proc.stdout.readline().split()]
        assert proc.wait(120) == (1 if fail else 0)        # a hang never ends; a busy machine is slow
        assert len(pids) == 4 and proc.stdout.read() == "exit hook\n"     # one hook for three envs
        assert ("a bug in the user's script" in proc.stderr.read()) == fail
        assert wait_gone(pids, 2.0)
    finally:
        proc.kill()
        proc.wait()
        clean_up(pids)


@pytest.mark.slow
def test_close_ends_a_stopped_worker():
    env = make(worker_timeout_s=2)
    env.reset()
    pids = env.worker_pids()
    try:
        os.kill(pids[1], signal.SIGSTOP)
        start = time.monotonic()
        env.close()                                                      # 2 s asked, then SIGKILL
        assert time.monotonic() - start < 5.0 and wait_gone(pids, 1.0)
    finally:
        clean_up(pids)


def test_a_failing_worker_names_the_call_and_its_traceback():
    env = make()
    pids = env.worker_pids()
    try:
        with pytest.raises(WorkerError, match=r"(?s)worker 0 .* raised:.*ValueError"):
            env._call("set_init_frames", [(0, np.zeros((1, 57)), "not a probability")] * 2)
        assert wait_gone(pids, 2.0)
    finally:
        clean_up(pids)


def test_nonfinite_actions_are_zeroed_and_summed_over_workers():
    # 4 robots, 2 per world: worlds {0, 2} and {1, 3}, one world per worker
    env = make(robots_per_world=2)
    env.reset()
    a = torch.zeros(4, 16)
    a[0, 0], a[1, 5], a[3] = float("nan"), float("inf"), float("nan")
    obs, rew, done, ex = env.step(a)
    assert (ex["nonfinite_actions"], ex["blowups"]) == (3, 3) and done.tolist() == [True, True, False, True]
    assert torch.isfinite(obs).all() and torch.isfinite(rew).all() and (obs[:, 40:56] == 0).all()
    ex = env.step(torch.zeros(4, 16))[3]
    assert (ex["nonfinite_actions"], ex["blowups"]) == (0, 0)
    env.close()


def test_large_builds_report_progress(capsys):
    spec = (np.arange(2), np.zeros(2, int), [0, 0])
    env_aow.build_worlds(env_aow.env_config(num_envs=8), [spec], "worker 0")
    assert capsys.readouterr().err == ""                             # small: silent
    worlds = env_aow.build_worlds(env_aow.env_config(num_envs=env_aow.BUILD_PROGRESS_ROBOTS), [spec, spec], "worker 1")
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("env_aow: worker 1: 2/2 worlds built (4/4 robots, ")
    for world in worlds:
        world.close()
