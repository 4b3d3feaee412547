"""Settings that cannot run are refused in one line before anything is written (in-process,
through multiamp.main as the command line calls it)."""
import pytest

import multiamp

# (command-line arguments after `train --preset smoke`, the one line printed)
REFUSED = [
    (["--set", "env.control.kp=-5"], "env.control.kp=-5.0: must be a number > 0"),
    (["--set", "env.control.kd=-1"], "env.control.kd=-1.0: must be a number >= 0"),
    (["--set", "env.control.action_scale=-1"], "env.control.action_scale=-1.0: must be a number > 0"),
    (["--set", "env.control.leg_torque_limit=-80"], "env.control.leg_torque_limit=-80.0: must be a number > 0"),
    (["--set", "env.sim.wheel_friction=-1"], "env.sim.wheel_friction=-1.0: must be a number > 0"),
    (["--set", "env.sim.solver_iterations=0"], "env.sim.solver_iterations=0: must be an integer >= 1"),
    (["--set", "env.commands.cmd_resample_s=0"], "env.commands.cmd_resample_s=0.0: must be a number > 0"),
    (["--set", "env.commands.cmd_vx=[0]"], "env.commands.cmd_vx=[0]: must be two numbers, low to high"),
    (["--set", "env.commands.cmd_vx=[1,-1]"], "env.commands.cmd_vx=[1, -1]: must be two numbers, low to high"),
    (["--set", "env.tasks.sit_time_s=[7,5]"], "env.tasks.sit_time_s=[7, 5]: must be two numbers >= 0, low to high"),
    (["--set", "env.disturb.friction_range=[1.25,0.5]"],
     "env.disturb.friction_range=[1.25, 0.5]: must be two numbers > 0, low to high"),
    (["--set", "env.sim.robots_per_world=0"], "env.sim.robots_per_world=0: must be an integer >= 1"),
    (["--set", "ppo.learning_rate=Infinity"], "ppo.learning_rate=inf: must be a finite number"),
    (["--set", "ppo.lr_min=0.1"], "ppo.lr_min=0.1 is above ppo.lr_max=0.01: low to high"),
    (["--set", "disc.batch_size=100000000"], "disc.batch_size=100000000: would take about"),
    (["--seed", "-1"], "seed=-1: must be in [0, 2^32 - 1] (numpy's seeds)"),
    (["--seed", str(2**40)], f"seed={2**40}: must be in [0, 2^32 - 1] (numpy's seeds)"),
    (["--device", "mps"], "device='mps': use cpu or cuda (the networks' device)"),
    (["--set", "schedule={\"5\": {\"env.control.kp\": 1.0}}"], "schedule 5: env.control.kp cannot change mid-run"),
    (["--set", "schedule={\"x\": {\"env.tasks.sit_buffer_s\": 1.0}}"], "schedule: iteration 'x' must be an int >= 0"),
]


@pytest.mark.parametrize("args, message", REFUSED, ids=[" ".join(a) for a, _ in REFUSED])
def test_a_setting_that_cannot_run_is_refused_in_one_line_before_anything_is_written(tmp_path, capsys, args,
                                                                                    message):
    rc = multiamp.main(["train", "--preset", "smoke", "--runs-dir", str(tmp_path), "--run-name", "r",
                        "--no-eval", *args])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1, err
    assert err[0].startswith(f"multiamp: configuration error: {message}"), err[0]
    assert not (tmp_path / "r").exists()                                 # nothing written


def test_an_empty_or_unknown_preset_and_a_runs_dir_that_is_a_file_are_refused(tmp_path, capsys):
    for preset in ("", "papr"):
        assert multiamp.main(["train", "--preset", preset, "--runs-dir", str(tmp_path), "--no-eval"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert err == [f"multiamp: configuration error: unknown preset {preset!r}; choose one of "
                       f"{sorted(multiamp.PRESETS)}"]
    (tmp_path / "afile").write_text("")
    assert multiamp.main(["train", "--preset", "smoke", "--runs-dir", str(tmp_path / "afile"), "--no-eval"]) == 2
    assert capsys.readouterr().err.strip() == (f"multiamp: configuration error: --runs-dir {tmp_path / 'afile'}: "
                                               f"is a file, not a folder")
    assert list(tmp_path.iterdir()) == [tmp_path / "afile"]


def test_every_env_setting_declares_its_range():
    import dataclasses
    import aow_config
    for group, kind in aow_config.GROUPS.items():
        assert {f.name for f in dataclasses.fields(kind)} == set(aow_config.RULES[group]), group
    aow_config.check_config(aow_config.env_config())                   # the defaults keep them
    for preset in multiamp.PRESETS:                                      # and every preset
        cfg = multiamp.build_config(preset)[0]
        aow_config.check_config(aow_config.env_config(**cfg.env))


# ---- one writer per run, checkpoints that fit, the record after a crash, disk faults, signals
def train(tmp_path, *args):
    return multiamp.main(["train", "--preset", "smoke", "--runs-dir", str(tmp_path), "--run-name", "r",
                          "--no-eval", *args])


@pytest.mark.slow
def test_a_live_lock_refuses_a_second_trainer_and_overwrite_a_stale_one_is_taken_over(tmp_path, capsys):
    import os
    import socket
    import subprocess
    import sys
    run = tmp_path / "r"
    run.mkdir()
    live = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])     # a trainer's pid
    try:
        (run / "lock").write_text(f"{live.pid} {socket.gethostname()}\n")
        for args in ((), ("--overwrite",)):
            assert train(tmp_path, *args) == 2
            assert capsys.readouterr().err.strip() == (f"multiamp: configuration error: {run} is being trained "
                                                       f"by pid {live.pid} on {socket.gethostname()}: wait for it or stop it")
        assert sorted(p.name for p in run.iterdir()) == ["lock"]                     # nothing written
    finally:
        live.kill()
        live.wait()
    # the pid has gone: the lock is stale, the run trains and frees it at its end
    assert train(tmp_path) == 0
    assert not (run / "lock").exists() and (run / "checkpoint.pt").exists()
    assert os.getpid() != live.pid


@pytest.mark.slow
def test_a_checkpoint_of_another_run_is_refused_on_resume(tmp_path, capsys):
    import shutil
    assert train(tmp_path) == 0
    other = tmp_path / "other"
    assert multiamp.main(["train", "--preset", "smoke", "--runs-dir", str(tmp_path), "--run-name", "other",
                          "--no-eval", "--seed", "2"]) == 0
    shutil.copy(other / "checkpoint.pt", tmp_path / "r" / "checkpoint.pt")           # seed 2 into seed 1's run
    before = (tmp_path / "r" / "metrics.csv").read_text()
    capsys.readouterr()
    assert train(tmp_path, "--resume", "--iterations", "5") == 2
    assert capsys.readouterr().err.strip() == (f"multiamp: configuration error: --resume: {tmp_path / 'r'} / "
                                               f"checkpoint.pt is of another run: its seed is 2, config.json's 1"
                                               ).replace(" / ", "/")
    assert (tmp_path / "r" / "metrics.csv").read_text() == before                    # nothing lost


@pytest.mark.slow
def test_a_cut_last_metrics_row_is_dropped_on_resume_with_one_line(tmp_path, capsys):
    assert train(tmp_path) == 0                                                      # 3 iterations
    path = tmp_path / "r" / "metrics.csv"
    lines = path.read_text().splitlines(keepends=True)
    path.write_text("".join(lines) + lines[-1][:len(lines[-1]) // 3])               # a 4th row, cut
    capsys.readouterr()
    assert train(tmp_path, "--resume", "--iterations", "4") == 0
    assert f"multiamp: {path}: its last row was cut or garbled; dropped, the 3 before it kept" in \
        capsys.readouterr().err
    import csv
    assert [float(r["iteration"]) for r in csv.DictReader(open(path))] == [1, 2, 3, 4]


@pytest.mark.slow
def test_a_read_only_run_folder_is_one_line_and_loses_nothing(tmp_path, capsys):
    import os
    assert train(tmp_path) == 0
    run = tmp_path / "r"
    before = {p.name: p.read_bytes() for p in run.iterdir() if p.is_file()}
    os.chmod(run, 0o555)
    try:
        if os.access(run, os.W_OK):
            pytest.skip("this user writes into read-only folders (root)")
        capsys.readouterr()
        assert train(tmp_path, "--resume", "--iterations", "4") == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert err == [f"multiamp: configuration error: {run}: cannot write here (Permission denied)"]
    finally:
        os.chmod(run, 0o755)
    assert {p.name: p.read_bytes() for p in run.iterdir() if p.is_file()} == before


@pytest.mark.slow
def test_a_run_stopped_by_sigterm_checkpoints_and_exits_143(tmp_path):
    import signal
    import subprocess
    import sys
    import time
    proc = subprocess.Popen([sys.executable, "multiamp.py", "train", "--preset", "smoke", "--runs-dir",
                             str(tmp_path), "--run-name", "r", "--no-eval", "--iterations", "100000"],
                            cwd=multiamp.ROOT, stderr=subprocess.PIPE, text=True)
    metrics = tmp_path / "r" / "metrics.csv"
    deadline = time.monotonic() + 120
    while not (metrics.exists() and len(metrics.read_text().splitlines()) > 2) and time.monotonic() < deadline:
        time.sleep(0.2)
    proc.send_signal(signal.SIGTERM)
    err = proc.communicate(timeout=120)[1]
    assert proc.returncode == 143, err[-2000:]
    assert "interrupted by SIGTERM: checkpoint at iteration" in err and "Traceback" not in err
    assert (tmp_path / "r" / "checkpoint.pt").exists() and not (tmp_path / "r" / "lock").exists()


@pytest.mark.slow
def test_a_full_disk_is_one_line_the_last_checkpoint_stays_and_no_tmp_is_left(tmp_path, capsys, monkeypatch):
    import torch
    assert train(tmp_path) == 0                                                      # checkpoint of 3
    run = tmp_path / "r"
    config = (run / "config.json").read_text()

    def full_disk(obj, f):
        open(f, "wb").write(b"half a checkpoint")
        raise OSError(28, "No space left on device")
    monkeypatch.setattr(multiamp.torch, "save", full_disk)
    capsys.readouterr()
    assert train(tmp_path, "--resume", "--iterations", "6", "--set", "save_every=1") == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1] == (f"multiamp: {run / 'checkpoint.pt'}: cannot write it ([Errno 28] No space left on "
                       f"device); stopped in iteration 4; {run / 'checkpoint.pt'} keeps iteration 3"), err
    assert not any("Traceback" in line for line in err)
    monkeypatch.undo()
    assert torch.load(run / "checkpoint.pt", weights_only=True)["iteration"] == 3
    assert not list(run.glob("*.tmp")) and not (run / "lock").exists()
    assert (run / "config.json").read_text() != "" and config.startswith("{")


def test_evaluate_refuses_a_run_name_outside_runs_an_export_onto_a_file_and_a_dead_display(tmp_path, capsys,
                                                                                           monkeypatch):
    import time
    import evaluate
    runs = tmp_path / "runs"
    assert evaluate.main(["eval", "--run-name", "../x", "--runs-dir", str(runs)]) == 2
    assert capsys.readouterr().err.strip() == (f"evaluate: --run-name '../x': one folder name under {runs} "
                                               f"(letters, digits, '.', '_', '-'; not starting with '.' or '-')")
    assert not tmp_path.joinpath("x").exists() and not runs.exists()
    # export onto a file where its folder should go: one line naming it
    (tmp_path / "afile").write_text("")
    checkpoint = tmp_path / "r" / "checkpoint.pt"
    assert multiamp.main(["train", "--preset", "smoke", "--runs-dir", str(tmp_path), "--run-name", "r",
                          "--no-eval", "--iterations", "1"]) == 0
    capsys.readouterr()
    assert evaluate.main(["export", "--checkpoint", str(checkpoint), "--out", str(tmp_path / "afile")]) == 1
    assert capsys.readouterr().err.strip() == f"evaluate: {tmp_path / 'afile'}: File exists"
    # a DISPLAY with no X server behind it: one line within seconds, not a hang
    monkeypatch.setenv("DISPLAY", ":97")
    t0 = time.monotonic()
    assert evaluate.main(["play", "--gui", "--checkpoint", str(checkpoint)]) == 2
    assert time.monotonic() - t0 < 10
    assert capsys.readouterr().err.strip() == ("evaluate: --gui: no X server answers at DISPLAY=:97 within 3 s; "
                                               "`make play` renders the GIF instead")
