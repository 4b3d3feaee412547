"""Failure behaviour of the training program, by fault injection: bad settings and names are
refused before anything is written, a NaN stops training before it reaches a checkpoint,
run folders are protected, resume keeps what shapes a run, bad files give one line.

The env's own faults (NaN actions, dead and hung workers, orphans) are in test_env.py.
"""
import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

import multiamp
from pointmass import PointMassEnv, motion_sampler
from test_multiamp import small_config

ROOT = Path(__file__).resolve().parents[1]


def train(tmp_path, *args, timeout=240):
    """`multiamp.py train --preset smoke` into tmp_path, as a user runs it. -> CompletedProcess"""
    return subprocess.run([sys.executable, str(ROOT / "multiamp.py"), "train", "--preset", "smoke",
                           "--runs-dir", str(tmp_path), *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout)


def error_lines(stderr: str) -> list:
    return [line for line in stderr.splitlines() if line.startswith("multiamp:") and "error" in line]


# ---- inputs: refused with one line, exit status 2, before runs/<name>/ exists ----
@pytest.mark.parametrize("args, message", [
    (["--set", "ppo.learning_rate=abc"], "ppo.learning_rate='abc': expected a float"),
    (["--set", "task_weights=[1,"], "task_weights='[1,': expected a JSON list like [1.0, 1.0, 5.0]"),   # malformed JSON
    (["--set", "ppo.num_minibatches=0"], "ppo.num_minibatches=0: must be >= 1"),
    (["--set", "ppo.num_steps=0"], "ppo.num_steps=0: must be >= 1"),
    (["--set", "ppo.learning_rate=-1"], "ppo.learning_rate=-1.0: must be > 0"),
    (["--set", "ppo.gamma=2"], "ppo.gamma=2.0: must be in (0, 1]"),
    (["--set", "ppo.lam=1.5"], "ppo.lam=1.5: must be in [0, 1]"),
    (["--set", "disc.batch_size=0"], "disc.batch_size=0: must be >= 1"),
    (["--set", "disc.reward=bce"], "disc.reward='bce'"),
    (["--set", "env.no_such=1"], "'env.no_such' names no setting"),
    (["--set", "env.sim.num_workers=9"], "num_workers must be in [0, num_envs]"),
    (["--device", "tpu"], "device='tpu': use cpu or cuda"),
    (["--eval-robots", "0"], "--eval-robots 0"),
    (["--num-envs", "100000"], "num_envs=100000: would take about"),
    (["--run-name", "../escape"], "--run-name '../escape'"),
    (["--run-name", "/tmp/abs"], "--run-name '/tmp/abs'"),
    (["--run-name", ""], "--run-name ''"),
    (["--run-name", "a/b"], "--run-name 'a/b'"),
])
def test_a_bad_setting_is_one_line_before_anything_is_written(tmp_path, capsys, args, message):
    runs = tmp_path / "runs"
    argv = ["train", "--preset", "smoke", "--runs-dir", str(runs), *args]
    if "--run-name" not in args:
        argv += ["--run-name", "x"]
    assert multiamp.main(argv) == 2
    lines = error_lines(capsys.readouterr().err)
    assert len(lines) == 1 and message in lines[0], lines
    assert not runs.exists() and not list(tmp_path.iterdir())


def test_a_folder_holding_any_run_file_is_refused_and_overwrite_clears_it(tmp_path):
    run = tmp_path / "s"
    run.mkdir()
    (run / "eval.json").write_text("{}")
    proc = train(tmp_path, "--run-name", "s", "--no-eval")
    assert proc.returncode == 2 and "holds a run (eval.json)" in proc.stderr
    for name in ("play.gif", "policy.pt", "curves.png"):
        (run / name).write_text("old")
    (run / "tb").mkdir()
    (run / "tb" / "events.out.tfevents.old").write_text("old")
    (run / "notes.txt").write_text("mine")           # not a run file: it stays
    proc = train(tmp_path, "--run-name", "s", "--no-eval", "--overwrite")
    assert proc.returncode == 0, proc.stderr[-2000:]
    left = sorted(p.name for p in run.iterdir())
    assert left == ["checkpoint.pt", "config.json", "metrics.csv", "notes.txt", "tb"], left
    assert not (run / "tb" / "events.out.tfevents.old").exists()


# ---- resume ----
@pytest.mark.slow
def test_resume_keeps_the_saved_settings_and_refuses_what_cannot_change(tmp_path):
    assert train(tmp_path, "--run-name", "r", "--no-eval").returncode == 0
    config = (tmp_path / "r" / "config.json").read_text()
    for args, message in ((["--iterations", "2"], "has done 3 iterations; --iterations 2 must be more"),
                          (["--iterations", "3"], "--iterations 3 must be more"),
                          (["--iterations", "5", "--set", "ppo.actor_hidden=[64,64]"],
                           "ppo.actor_hidden is [32, 32]"),
                          (["--iterations", "5", "--seed", "2"], "seed is 1")):
        proc = train(tmp_path, "--run-name", "r", "--resume", "--no-eval", *args)
        assert proc.returncode == 2 and message in proc.stderr, (args, proc.stderr[-600:])
        assert (tmp_path / "r" / "config.json").read_text() == config      # untouched
    # without --preset: the saved run's preset, not `paper`
    proc = subprocess.run([sys.executable, str(ROOT / "multiamp.py"), "train", "--runs-dir", str(tmp_path),
                           "--run-name", "r", "--resume", "--iterations", "4", "--no-eval"], cwd=ROOT,
                          capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert json.loads((tmp_path / "r" / "config.json").read_text())["preset"] == "smoke"


@pytest.mark.slow
def test_tensorboard_has_each_step_once_after_a_kill_and_resume(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    # checkpoints every 2 iterations; killed after the 3rd: iteration 3 is done twice
    proc = subprocess.Popen([sys.executable, str(ROOT / "multiamp.py"), "train", "--preset", "smoke",
                             "--iterations", "1000", "--runs-dir", str(tmp_path), "--run-name", "k",
                             "--no-eval"], cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    metrics = tmp_path / "k" / "metrics.csv"
    deadline = time.time() + 120
    while time.time() < deadline and not (metrics.exists() and metrics.read_text().count("\n") >= 4):
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    done = torch.load(tmp_path / "k" / "checkpoint.pt", weights_only=True)["iteration"]
    assert train(tmp_path, "--run-name", "k", "--resume", "--iterations", str(done + 2),
                 "--no-eval").returncode == 0
    events = EventAccumulator(str(tmp_path / "k" / "tb"))
    events.Reload()
    steps = [e.step for e in events.Scalars("train/reward")]
    assert steps == list(range(1, done + 3)), (done, steps)
    with open(metrics) as f:
        assert [int(float(r["iteration"])) for r in csv.DictReader(f)] == list(range(1, done + 3))


# ---- NaN: training stops, the last good checkpoint stays ----
def nan_at(monkeypatch, call: int, what: str):
    """Make the call-th PPO.act of the run return a NaN action (what="action") or poison a
    policy weight in the update after it (what="weight")."""
    calls = {"n": 0}
    act, update = multiamp.PPO.act, multiamp.PPO.update

    def bad_act(self, obs):
        out = act(self, obs)
        calls["n"] += 1
        if what == "action" and calls["n"] == call:
            out.actions[3, 1] = float("nan")                         # robot 3, one action
        return out

    def bad_update(self):
        out = update(self)
        if what == "weight" and calls["n"] >= call:
            with torch.no_grad():
                next(self.actor_critic.actor.parameters())[0, 0] = float("inf")
        return out
    monkeypatch.setattr(multiamp.PPO, "act", bad_act)
    monkeypatch.setattr(multiamp.PPO, "update", bad_update)


@pytest.mark.parametrize("what, message", [("action", "iteration 4: actions is not finite for robots [3]"),
                                           ("weight", "iteration 4: policy/value weights actor.0.weight")])
def test_a_nan_stops_training_and_the_checkpoint_on_disk_is_the_last_finite_one(tmp_path, monkeypatch,
                                                                                 what, message):
    torch.set_num_threads(1)
    cfg = small_config(iterations=8)                 # checkpoints every 2 iterations
    nan_at(monkeypatch, call=3 * cfg.ppo.num_steps + 5, what=what)  # inside iteration 4
    with pytest.raises(multiamp.NonFiniteError) as err:
        multiamp.learn(PointMassEnv(8), [motion_sampler(0), motion_sampler(1)], cfg, tmp_path, progress=False)
    assert message in str(err.value) and "checkpoint.pt keeps iteration 2" in str(err.value), str(err.value)
    state = torch.load(tmp_path / "checkpoint.pt", weights_only=True)
    assert state["iteration"] == 2
    assert all(torch.isfinite(v).all() for v in state["ppo"]["actor_critic"].values())
    with open(tmp_path / "metrics.csv") as f:                # iteration 4 logged nothing
        assert [float(r["iteration"]) for r in csv.DictReader(f)] == [1, 2, 3]


# ---- files: one line naming the file ----
@pytest.mark.parametrize("content", [b"", b"\x00garbage" * 50, None])
def test_a_broken_checkpoint_is_named_in_one_line(tmp_path, content):
    run = tmp_path / "b"
    run.mkdir()
    good = tmp_path / "good.pt"
    torch.save({"iteration": 1}, good)
    if content is None:                               # a real file cut in half
        data = good.read_bytes()
        content = data[: len(data) // 2]
    (run / "checkpoint.pt").write_bytes(content)
    proc = train(tmp_path, "--run-name", "b", "--resume", "--no-eval")
    assert proc.returncode == 2 and "checkpoint.pt: not a readable checkpoint" in proc.stderr
    assert "Traceback" not in proc.stderr
    for path in (run / "checkpoint.pt", tmp_path):              # a file, a directory
        proc = subprocess.run([sys.executable, str(ROOT / "evaluate.py"), "eval", "--checkpoint", str(path)],
                              cwd=ROOT, capture_output=True, text=True, timeout=120)
        assert proc.returncode == 2 and str(path) in proc.stderr and "Traceback" not in proc.stderr


def test_a_truncated_standup_clip_is_named_before_the_robots_are_built(tmp_path):
    bad = tmp_path / "standup.json"
    bad.write_text((ROOT / "data" / "standup.json").read_text()[:500])
    with pytest.raises(multiamp.ConfigError, match="standup.json"):
        multiamp.standing_frames(bad)


@pytest.mark.slow
def test_a_killed_worker_stops_the_trainer_with_one_line_naming_it(tmp_path):
    proc = subprocess.Popen([sys.executable, str(ROOT / "multiamp.py"), "train", "--preset", "smoke",
                             "--iterations", "1000", "--runs-dir", str(tmp_path), "--run-name", "w",
                             "--no-eval"], cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    metrics = tmp_path / "w" / "metrics.csv"
    deadline = time.time() + 120
    while time.time() < deadline and not (metrics.exists() and metrics.read_text().count("\n") >= 3):
        time.sleep(0.05)
    children = Path(f"/proc/{proc.pid}/task/{proc.pid}/children").read_text().split()
    assert children, "the smoke preset runs one worker process"
    os.kill(int(children[0]), signal.SIGKILL)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 1, err[-2000:]
    lines = [line for line in err.splitlines() if line.startswith("multiamp: env_aow worker")]
    assert len(lines) == 1 and f"pid {children[0]}" in lines[0] and "SIGKILL" in lines[0], err[-1500:]
    assert "checkpoint.pt keeps iteration" in lines[0] and "Traceback" not in err
