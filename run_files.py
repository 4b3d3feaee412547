"""A training run's folder, runs/<run>/: its lock, checkpoints, metrics.csv, atomic writes.

Paper: Vollenweider et al., arXiv:2203.14912. Algorithm 1 (Sec. II-C) as multiamp.py runs it
on a 2-core CPU takes hours: a run must survive a stop, a crash or a full disk and resume as
the same run. So every write is atomic (a temporary file, then a rename), a checkpoint holds
everything to resume (the learners, every D^i and B^i, the random streams), metrics.csv a row
per iteration, and one trainer at a time holds a run (lock). Its own file because none of it
is the paper's: multiamp.py keeps Algorithm 1.
Imports: numpy, torch, the standard library, ppo (loading), train_config (the settings).
"""
from __future__ import annotations

import csv
import json
import os
import random
import shutil
import socket
import sys
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch

from train_config import ConfigError, TrainConfig, all_settings, config_from_dict

# what shapes the networks, buffers and robots of a run: a resumed run keeps them
FIXED_ON_RESUME = ("preset", "num_envs", "seed", "clips", "ppo.actor_hidden", "ppo.critic_hidden",
                   "ppo.normalize_obs", "disc.hidden", "disc.buffer_capacity")


class RunLock:
    """runs/<run>/lock: one trainer per run folder. It holds "pid host"; a lock whose pid is
    gone from this host is stale and taken over. acquire() refuses a live one in one line."""

    def __init__(self, run_dir: Path):
        self.path, self.held = run_dir / "lock", False
        self.made = [d for d in (run_dir, *run_dir.parents) if not d.exists()]   # folders the lock makes

    def holder(self) -> str:
        """"pid P on H" of a live lock, or "" (none, or stale)."""
        try:
            pid, host = self.path.read_text().split()
            if host == socket.gethostname():
                os.kill(int(pid), 0)                 # ProcessLookupError: that trainer has gone
            return f"pid {pid} on {host}"
        except (OSError, ValueError):                # no lock, gone, or garbled: nobody holds it
            return ""

    def acquire(self):
        """Create the lock (O_EXCL: of two trainers starting at once, one wins); a stale one is
        replaced, a live one refused."""
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            for _ in range(2):
                try:
                    with os.fdopen(os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY), "w") as f:
                        f.write(f"{os.getpid()} {socket.gethostname()}\n")
                    self.held = True
                    return
                except FileExistsError:
                    if who := self.holder():
                        raise ConfigError(f"{self.path.parent} is being trained by {who}: wait for it "
                                          f"or stop it") from None
                    self.path.unlink(missing_ok=True)                  # its trainer has gone
        except OSError as err:
            raise ConfigError(f"{self.path.parent}: cannot write here ({err.strerror})") from None
        raise ConfigError(f"{self.path.parent}: its lock keeps coming back; another trainer is starting")

    def release(self):
        if self.held:
            self.path.unlink(missing_ok=True)
            for folder in self.made:                 # refused before anything else was written
                if not any(folder.iterdir()):
                    folder.rmdir()
            self.held = False


def check_checkpoint_fits(saved: TrainConfig, run_dir: Path) -> None:
    """A checkpoint copied in from another run is refused: its FIXED_ON_RESUME settings must
    be those of the folder's config.json (where it has one)."""
    folder = run_dir / "config.json"
    if not folder.exists():
        return
    try:
        mine = all_settings(config_from_dict(json.loads(folder.read_text())))
    except (ValueError, KeyError, TypeError, AttributeError) as err:
        raise ConfigError(f"{folder}: not a run's config.json ({type(err).__name__}: {err})") from None
    theirs = all_settings(saved)
    for key in FIXED_ON_RESUME:
        if json.dumps(mine[key]) != json.dumps(theirs[key]):
            raise ConfigError(f"--resume: {run_dir / 'checkpoint.pt'} is of another run: its {key} is "
                              f"{json.dumps(theirs[key])}, config.json's {json.dumps(mine[key])}")


def save_checkpoint(path: Path, agent, discs, cfg: TrainConfig, iteration: int, samplers=()):
    """Everything to resume but the simulation, whose episodes restart from a reset. Tensors,
    numbers, strings, lists and dicts only, so it loads with torch.load(weights_only=True)."""
    kind, keys, pos, has_gauss, cached = np.random.get_state()
    state = {"iteration": iteration,
             "ppo": agent.state_dict(),            # policy, value, optimiser, lr, obs normaliser
             "discs": discs.state_dict(),          # every D^i, its normaliser, optimiser, buffer
             "config": json.loads(json.dumps(asdict(cfg))),          # tuples as lists
             "rng": {"torch": torch.get_rng_state(), "numpy": [kind, torch.from_numpy(keys.astype(np.int64)),
                                                               pos, has_gauss, cached],
                     "python": [random.getstate()[0], list(random.getstate()[1]), random.getstate()[2]],
                     "samplers": [s.state_dict() if hasattr(s, "state_dict") else None for s in samplers]}}
    write_atomically(path, lambda tmp: torch.save(state, tmp))


def write_atomically(path: Path, write) -> None:
    """write(tmp) then rename onto path: path is the old file or the new one, never half of one;
    a failed write (read-only, a full disk) removes tmp and raises an OSError naming path."""
    tmp = path.with_name(path.name + ".tmp")
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException as err:
        tmp.unlink(missing_ok=True)
        if isinstance(err, (OSError, RuntimeError)):           # torch.save's full disk: RuntimeError
            raise OSError(getattr(err, "errno", None), f"cannot write it ({str(err).splitlines()[0][:120]})",
                          str(path)) from None
        raise


def keep_checkpoint(path: Path, cfg: TrainConfig, iteration: int) -> None:
    """A copy of the checkpoint of a late iteration: the late policies can be compared
    (evaluate.py eval --checkpoint runs/<run>/kept/<iteration>/checkpoint.pt, eval.json beside)."""
    if cfg.keep_from and iteration >= cfg.keep_from:
        kept = path.parent / "kept" / str(iteration)
        kept.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(path, kept / path.name)


def read_checkpoint(path: Path) -> dict:
    """ppo.load_run (weights_only=True) of a checkpoint with everything a resume needs;
    a ConfigError naming the file if it is not one."""
    from ppo import CheckpointError, load_run
    try:
        return load_run(path, keys=("iteration", "ppo", "discs", "config", "rng"))
    except CheckpointError as err:
        raise ConfigError(str(err)) from None


def load_checkpoint(path: Path, agent, discs, samplers=()) -> int:
    """Restore agent and discriminators and the RNG streams; returns the iteration."""
    state = read_checkpoint(path)
    try:
        agent.load_state_dict(state["ppo"])
        discs.load_state_dict(state["discs"])
    except (RuntimeError, AssertionError, KeyError) as err:
        raise ConfigError(f"{path}: does not fit these settings ({str(err).splitlines()[0][:160]})") from None
    for sampler, s in zip(samplers, state["rng"].get("samplers", [])):
        if s is not None:
            sampler.load_state_dict(s)
    torch.set_rng_state(state["rng"]["torch"])
    kind, keys, pos, has_gauss, cached = state["rng"]["numpy"]
    np.random.set_state((kind, keys.numpy().astype(np.uint32), pos, has_gauss, cached))
    version, internal, gauss = state["rng"]["python"]
    random.setstate((version, tuple(internal), gauss))
    return int(state["iteration"])


class Logger:
    """Every metric, every iteration, to metrics.csv and TensorBoard events (run_dir/tb)."""

    def __init__(self, run_dir: Path, keep_until=None):    # resume: drop rows after keep_until
        from torch.utils.tensorboard import SummaryWriter
        self.path, self.rows, self.keys = run_dir / "metrics.csv", [], []
        if keep_until is not None:
            if self.path.exists():
                with open(self.path) as f:
                    reader = csv.DictReader(f)
                    rows, self.keys = list(reader), list(reader.fieldnames or [])
                rows = self._numbers(rows)
                self.rows = [r for r in rows if r.get("iteration", 0) <= keep_until]
            self._rewrite()
        # on resume, TensorBoard drops the steps after the checkpoint (they are done again)
        self.tb = SummaryWriter(str(run_dir / "tb"), purge_step=None if keep_until is None else keep_until + 1)
        self.close = self.tb.close

    def _numbers(self, rows: list) -> list:
        """The rows as numbers; a cut or garbled LAST row (a crash mid-write) is dropped, saying so."""
        out = []
        for i, row in enumerate(rows):
            try:
                if None in row or None in row.values():         # too many or too few cells
                    raise ValueError("cut")
                out.append({k: float(v) for k, v in row.items() if v != ""})
            except ValueError:
                if i + 1 < len(rows):
                    raise ConfigError(f"{self.path}: row {i + 2} is not numbers; fix or remove the "
                                      f"file to resume") from None
                print(f"multiamp: {self.path}: its last row was cut or garbled; dropped, the "
                      f"{len(out)} before it kept", file=sys.stderr)
        return out

    def _rewrite(self):               # the whole table: a metric first seen late adds a column
        tmp = self.path.with_suffix(".tmp")
        with open(tmp, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=self.keys)
            w.writeheader()
            w.writerows(self.rows)
        os.replace(tmp, self.path)

    def write(self, metrics: dict):
        self.rows.append(dict(metrics))
        new = [k for k in metrics if k not in self.keys]
        if new or not self.path.exists():     # a new column: rewrite; else append one row
            self.keys += new
            self._rewrite()
        else:
            with open(self.path, "a", newline="") as f:
                csv.DictWriter(f, fieldnames=self.keys).writerow(metrics)
        for k, v in metrics.items():
            if k != "iteration":
                self.tb.add_scalar(k, v, int(metrics["iteration"]))
