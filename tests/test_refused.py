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
    (["--set", "schedule={\"5\": {\"env.control.kp\": 1.0}}"], "schedule: iteration '5' must be an int >= 0"),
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
