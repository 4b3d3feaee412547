"""The training program: Algorithm 1 end to end on a cheap world, checkpoints, presets.

The learning test trains the point masses of tests/pointmass.py with NO task reward: two
styles whose motion data differ only in how the velocity turns between s and s'. If the
policy, switched by the selector, circles under one style and drives straight under the
other, the discriminators, the routing into B^i, the style reward and PPO work together.
"""
import csv
import io
import json
import os
import re
import shutil
from pathlib import Path

import pytest
import torch

import multiamp
from pointmass import TURN_RATE, PointMassEnv, motion_sampler, signed_curvature


def small_config(iterations: int, seed: int = 0) -> multiamp.TrainConfig:
    cfg = multiamp.TrainConfig(preset="test", run_name="test", seed=seed, iterations=iterations,
                               save_every=2)
    cfg.ppo.num_steps, cfg.ppo.num_minibatches, cfg.ppo.num_epochs = 16, 4, 5
    cfg.ppo.actor_hidden = cfg.ppo.critic_hidden = (64, 64)
    # Action noise of std 0.3 m/s^2 moves v by 0.03 m/s a step, well below the 0.5 rad turn
    # a step that marks the "circle" style, so exploration does not drown the style.
    cfg.ppo.init_std, cfg.ppo.entropy_coef = 0.3, 0.0
    # The style reward judges single transitions, so a short horizon suffices here and
    # speeds the test up (the robot uses gamma 0.99).
    cfg.ppo.gamma, cfg.ppo.schedule, cfg.ppo.learning_rate = 0.5, "fixed", 3e-3
    cfg.disc.hidden, cfg.disc.batch_size, cfg.disc.n_updates = (64, 64), 256, 10
    # The two styles differ by 0.5 rad of turn between s and s'; with w_gp = 10 a smooth
    # D can score them only ~+-0.2 apart (D ~ L^2 / (L^2 + w_gp) for sources L apart), too
    # flat a reward to learn from in a short test.
    cfg.disc.w_gp, cfg.disc.weight_decay, cfg.disc.head_weight_decay = 0.1, 0.0, 0.0
    return cfg


def style_turn_rate(agent, style: int, steps: int = 30, seed: int = 5) -> float:
    """Mean signed curvature (rad/s) the deterministic policy drives under one style."""
    env = PointMassEnv(num_envs=64, episode_steps=10_000, seed=seed)
    obs = env.reset()
    env.set_style(style)
    obs = env._obs()
    rates = []
    for t in range(steps):
        v = env.v.clone()
        obs, _, _, _ = env.step(agent.act_inference(obs))
        if t >= 10:                      # let it settle into its motion first
            rates.append(signed_curvature(v, env.v))
    return torch.stack(rates).mean().item()


@pytest.mark.slow
def test_selector_switches_between_learned_styles(tmp_path):
    torch.set_num_threads(1)
    env = PointMassEnv(num_envs=64, episode_steps=50, seed=0, switch_every=25)
    samplers = [motion_sampler(0), motion_sampler(1)]
    cfg = small_config(iterations=100)
    agent, _, metrics = multiamp.learn(env, samplers, cfg, tmp_path, progress=False)

    untrained = multiamp.PPO(env.num_obs, 2, 64, cfg.ppo)
    # Before training both selectors drive (nearly) straight: the mean action is ~0.
    assert abs(style_turn_rate(untrained, 0)) < 0.3
    # After training: "circle" turns left towards TURN_RATE = 5 rad/s (3.7 measured after
    # 100 iterations), "straight" does not turn (0.05 measured).
    circle, straight = style_turn_rate(agent, 0), style_turn_rate(agent, 1)
    assert circle > 0.5 * TURN_RATE, (circle, straight)
    assert abs(straight) < 0.2 * TURN_RATE, (circle, straight)
    assert metrics["iteration"] == 100


def test_same_seed_gives_same_metrics(tmp_path):
    torch.set_num_threads(1)
    runs = []
    for name in ("a", "b"):
        env = PointMassEnv(num_envs=16, seed=3)
        cfg = small_config(iterations=2, seed=3)
        multiamp.learn(env, [motion_sampler(0), None], cfg, tmp_path / name, progress=False)
        with open(tmp_path / name / "metrics.csv") as f:
            rows = list(csv.DictReader(f))
        runs.append([{k: v for k, v in r.items() if not k.startswith("time/")} for r in rows])
    assert runs[0] == runs[1]
    assert len(runs[0]) == 2


def test_checkpoint_resume_continues_with_identical_state(tmp_path):
    torch.set_num_threads(1)
    samplers = [motion_sampler(0), motion_sampler(1)]
    cfg = small_config(iterations=2)
    agent, discs, _ = multiamp.learn(PointMassEnv(16), samplers, cfg, tmp_path, progress=False)
    ckpt = torch.load(tmp_path / "checkpoint.pt", weights_only=False)
    assert ckpt["iteration"] == 2

    # A fresh agent restored from the checkpoint equals the trained one, tensor by tensor.
    fresh = multiamp.PPO(agent.num_obs, agent.num_actions, 16, cfg.ppo)
    fresh_d = multiamp.MultiStyleDiscriminators(["circle", "straight"], samplers, 2, cfg.disc)
    assert multiamp.load_checkpoint(tmp_path / "checkpoint.pt", fresh, fresh_d) == 2
    obs = torch.randn(8, agent.num_obs)
    assert torch.equal(fresh.act_inference(obs), agent.act_inference(obs))
    phi, phi2 = torch.randn(8, 2), torch.randn(8, 2)
    style, switched = torch.zeros(8, dtype=torch.long), torch.zeros(8, dtype=torch.bool)
    assert torch.equal(fresh_d.reward(phi, phi2, style, switched),
                       discs.reward(phi, phi2, style, switched))

    # --resume continues at iteration 3 and the metrics file keeps one row per iteration.
    cfg.iterations = 4
    multiamp.learn(PointMassEnv(16), samplers, cfg, tmp_path, resume=True, progress=False)
    with open(tmp_path / "metrics.csv") as f:
        iterations = [float(r["iteration"]) for r in csv.DictReader(f)]
    assert iterations == [1, 2, 3, 4]
    assert torch.load(tmp_path / "checkpoint.pt", weights_only=False)["iteration"] == 4


def test_late_checkpoints_are_kept_beside_the_latest(tmp_path):
    # iterations 4, a checkpoint every 2, kept from 2 on: the saves at 2 and 4 each leave a
    # copy, and the copy of 2 still holds iteration 2 after the save at 4 replaced the latest
    cfg = small_config(iterations=4)
    cfg.keep_from = 2
    multiamp.learn(PointMassEnv(16), [motion_sampler(0), None], cfg, tmp_path, progress=False)
    assert sorted(p.name for p in (tmp_path / "kept").iterdir()) == ["2", "4"]
    for it in (2, 4):
        assert torch.load(tmp_path / "kept" / str(it) / "checkpoint.pt", weights_only=False)["iteration"] == it
    assert torch.load(tmp_path / "checkpoint.pt", weights_only=False)["iteration"] == 4
    cfg.keep_from = 3                                      # from 3 on: only the save at 4
    multiamp.learn(PointMassEnv(16), [motion_sampler(0), None], cfg, tmp_path / "late", progress=False)
    assert [p.name for p in (tmp_path / "late" / "kept").iterdir()] == ["4"]
    cfg.keep_from = 0                                      # the default: no copies
    multiamp.learn(PointMassEnv(16), [motion_sampler(0), None], cfg, tmp_path / "none", progress=False)
    assert not (tmp_path / "none" / "kept").exists()
    with pytest.raises(multiamp.ConfigError, match="keep_from=-1: must be >= 0"):
        multiamp.build_config("smoke", sets=["keep_from=-1"])


def test_checkpoint_is_written_atomically(tmp_path, monkeypatch):
    # a save that dies midway (a full disk, a kill) leaves the previous checkpoint whole
    samplers = [motion_sampler(0), None]
    cfg = small_config(iterations=1)
    agent, discs, _ = multiamp.learn(PointMassEnv(16), samplers, cfg, tmp_path, progress=False)
    path = tmp_path / "checkpoint.pt"
    multiamp.save_checkpoint(path, agent, discs, cfg, 7)
    assert not list(tmp_path.glob("*.tmp"))
    before = path.read_bytes()
    real_save = torch.save

    def dying_save(obj, f):
        # writes the first half of the real bytes to the file it is given, then fails
        blob = io.BytesIO()
        real_save(obj, blob)
        Path(f).write_bytes(blob.getvalue()[:len(blob.getvalue()) // 2])
        raise OSError("No space left on device")
    monkeypatch.setattr(multiamp.torch, "save", dying_save)
    with pytest.raises(OSError, match="cannot write it .No space left on device.") as err:
        multiamp.save_checkpoint(path, agent, discs, cfg, 8)
    assert err.value.filename == str(path)                          # the one line names the file
    # a save straight to the path would have cut it in half
    assert path.read_bytes() == before
    assert torch.load(path, weights_only=False)["iteration"] == 7
    assert not list(tmp_path.glob("*.tmp"))                          # the half-written file is gone
    monkeypatch.undo()
    multiamp.save_checkpoint(path, agent, discs, cfg, 9)            # the next save replaces both
    assert not list(tmp_path.glob("*.tmp"))
    assert torch.load(path, weights_only=False)["iteration"] == 9


# ---- configurations that cannot work stop with a clear error before any training ----
TASKS, STYLES = ("walk", "duck", "standup"), ("walk", "duck", "stand", "sit")


def write_clip(path, columns=57, frames=5):
    import json
    row = [0.0] * columns
    row[2], row[6] = 0.5, 1.0                     # height 0.5 m, identity quaternion
    path.write_text(json.dumps({"LoopMode": "Wrap", "FrameDuration": 0.02,
                                "MotionWeight": 1.0, "Frames": [row] * frames}))
    return str(path)


def test_task_weight_vector_of_wrong_length_is_refused():
    cfg = multiamp.TrainConfig(task_weights=(1.0, 1.0))
    with pytest.raises(multiamp.ConfigError, match="task_weights has 2 entries"):
        multiamp.check_tasks(cfg, TASKS, STYLES)


def test_style_with_data_but_no_task_is_refused():
    cfg = multiamp.build_config("walk_only")[0]
    cfg.clips["duck"] = ("data/duck.json",)        # duck data, but the duck task has weight 0
    with pytest.raises(multiamp.ConfigError, match="style 'duck' has motion data but no task"):
        multiamp.check_tasks(cfg, TASKS, STYLES)


def test_clip_whose_phi_width_differs_from_the_env_is_refused(tmp_path):
    cfg = multiamp.TrainConfig(clips={"walk": (write_clip(tmp_path / "w.json"),)})
    with pytest.raises(multiamp.ConfigError, match="has 50 columns, the environment's phi has 48"):
        multiamp.load_style_data(cfg, STYLES, dt=0.02, phi_dim=48)


def test_malformed_clip_is_named_in_the_error(tmp_path):
    bad = write_clip(tmp_path / "bad.json", columns=56)
    cfg = multiamp.TrainConfig(clips={"walk": (bad,)})
    with pytest.raises(multiamp.ConfigError, match="bad.json"):
        multiamp.load_style_data(cfg, STYLES, dt=0.02, phi_dim=50)


def test_missing_clip_files_are_named(tmp_path):
    cfg = multiamp.TrainConfig(clips={"sit": (str(tmp_path / "nowhere_*.json"),)})
    with pytest.raises(multiamp.ConfigError, match="no motion file matches"):
        multiamp.load_style_data(cfg, STYLES, dt=0.02, phi_dim=50)


def test_every_experiment_preset_uses_only_styles_of_its_tasks():
    for name in ("standup_only", "duck_only", "walk_only", "walk_standup", "walk_duck", "all"):
        cfg = multiamp.build_config(name)[0]
        multiamp.check_tasks(cfg, TASKS, STYLES)   # raises if a style with data has no task
    assert set(multiamp.build_config("standup_only")[0].clips) == {"sit"}
    assert set(multiamp.build_config("all")[0].clips) == {"walk", "duck", "sit"}


def test_set_overrides_nested_fields_and_names_unknown_keys():
    cfg = multiamp.build_config("duck_only")[0]
    for item in ("env.tasks.table_terminates=false", "disc.style_weight=0.1", "ppo.num_steps=12",
                 "task_weights=[0, 1, 2]", "run_name=abc", "env.rewards.torque=-2e-5"):
        multiamp.apply_setting(cfg, *multiamp.parse_setting(item))
    assert cfg.env["tasks"]["table_terminates"] is False and cfg.disc.style_weight == 0.1
    assert cfg.ppo.num_steps == 12 and cfg.task_weights == (0, 1, 2) and cfg.run_name == "abc"
    assert cfg.env["tasks"]["duck_cmd_vx"] == 0.5             # the preset's other env settings stay
    # one reward weight changes, the preset's others stay, the rest keep EnvConfig's
    settings = multiamp.all_settings(cfg)
    assert settings["env.rewards.torque"] == -2e-5 and settings["env.rewards.dof_acc"] == -2.5e-7
    assert settings["env.rewards.lin_vel"] == 1.5
    for bad in ("env.no_such_field=1", "ppo.nope=1", "other.iterations=3", "env.rewards.nope=1"):
        with pytest.raises(multiamp.ConfigError, match="names no setting"):
            multiamp.apply_setting(cfg, *multiamp.parse_setting(bad))
    with pytest.raises(multiamp.ConfigError, match="expected KEY=VALUE"):
        multiamp.parse_setting("iterations")


@pytest.mark.parametrize("item, message", [
    ("ppo.learning_rate=abc", "expected a float"), ("iterations=1.5", "expected a int"),
    ("env.tasks.table_terminates=1", "expected a bool"), ("ppo.actor_hidden=64", "expected a JSON list like [32, 32]"),
    ("iterations=0", ">= 1"), ("device=tpu", "use cpu or cuda")])
def test_a_setting_of_the_wrong_type_or_range_is_refused_before_training(item, message):
    with pytest.raises(multiamp.ConfigError, match=re.escape(message)):
        multiamp.build_config("smoke", sets=[item])


def test_an_int_widens_to_a_float_setting():
    cfg = multiamp.build_config("smoke", sets=["ppo.learning_rate=1"])[0]
    assert cfg.ppo.learning_rate == 1.0 and isinstance(cfg.ppo.learning_rate, float)


def test_every_preset_entry_changes_its_base_and_names_a_reason():
    # a preset that repeats a default (or its base's value) hides what it really changes
    for name, preset in multiamp.PRESETS.items():
        base = multiamp.build_config(preset["base"])[0] if "base" in preset else multiamp.TrainConfig()
        for key, (value, why) in preset["set"].items():
            assert multiamp.setting_default(base, key) != value, (name, key)
            assert why.strip(), (name, key)


def test_show_prints_every_setting_with_its_source():
    cfg, sources = multiamp.build_config("paper", flags={"seed": 4}, sets=["ppo.gamma=0.98"])
    text = multiamp.show(cfg, sources)
    lines = {line.split()[0]: line for line in text.splitlines()[2:]}
    assert "preset paper: D14" in lines["iterations"] and "1400" in lines["iterations"]
    assert "preset paper: D5" in lines["disc.input_noise"]
    assert lines["seed"].split()[1:] == ["4", "--seed"]
    assert lines["ppo.seed"].split()[1] == "4"                # PPO's seed follows seed
    assert lines["ppo.gamma"].split()[1:] == ["0.98", "--set"]
    assert lines["ppo.lam"].split()[1:] == ["0.95", "default"]
    assert lines["env.rewards.dof_acc"].split()[1] == "-2.5e-07"
    assert "env.control.kp" in lines and "env.rewards.sit_dof_pos" in lines   # EnvConfig's defaults too
    assert len(lines) == len(multiamp.all_settings(cfg))


def test_train_help_shows_the_values_paper_runs():
    import contextlib
    import io
    out = io.StringIO()
    with contextlib.redirect_stdout(out), pytest.raises(SystemExit):
        multiamp.main(["train", "-h"])
    assert "`paper`: 1400" in " ".join(out.getvalue().split())


def test_show_into_a_pipe_closed_early_ends_quietly():
    # `show | head -3`: the reader closes after one line; no traceback, exit status 0
    import subprocess
    import sys
    root = Path(__file__).resolve().parents[1]
    proc = subprocess.Popen([sys.executable, str(root / "multiamp.py"), "show"], cwd=root,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, bufsize=0)
    assert proc.stdout.read(10)
    proc.stdout.close()
    assert proc.wait(timeout=60) == 0
    assert "Traceback" not in proc.stderr.read().decode()


# ---- the program itself, on the wheeled ANYmal: smoke preset, resume, eval, play ----
def run_cli(*args, timeout=240, program="multiamp.py"):
    import subprocess
    import sys
    from pathlib import Path
    root = Path(__file__).resolve().parents[1]
    proc = subprocess.run([sys.executable, str(root / program), *args], cwd=root,
                          capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    return proc


PINNED = Path(__file__).with_name("smoke_metrics.csv")


def assert_pinned_smoke_metrics(rows):
    """`train --preset smoke` (seed 1) gives the rows of tests/smoke_metrics.csv, timing
    columns aside: a change that alters training shows here. To accept a deliberate
    change, copy the new run's metrics.csv over the file and say why in the commit."""
    with open(PINNED) as f:
        pinned = list(csv.DictReader(f))
    assert len(rows) == len(pinned)
    for row, want in zip(rows, pinned):
        keys = sorted(k for k in want if not k.startswith("time/"))
        assert sorted(k for k in row if not k.startswith("time/")) == keys
        for k in keys:
            if want[k] == "":                  # nothing to log that iteration (no episode ended)
                assert row[k] == "", (row["iteration"], k, row[k])
                continue
            assert float(row[k]) == pytest.approx(float(want[k]), rel=1e-6, abs=1e-9), \
                (row["iteration"], k, row[k], want[k])


@pytest.mark.slow
def test_a_resumed_run_starts_its_robots_afresh(tmp_path):
    # A checkpoint holds the learners, not the simulators' robots: resumed at iteration 2 the
    # robots start afresh, and iteration 3 differs from the run in one piece.
    def one_piece_and_resumed(name, *sets):
        run_cli("train", "--preset", "smoke", "--runs-dir", str(tmp_path), "--run-name", name,
                "--no-eval", "--set", "keep_from=2", *sets)
        one, resumed = tmp_path / name, tmp_path / (name + "_resumed")
        resumed.mkdir()
        shutil.copy(one / "config.json", resumed)
        shutil.copy(one / "kept" / "2" / "checkpoint.pt", resumed / "checkpoint.pt")
        lines = (one / "metrics.csv").read_text().splitlines(keepends=True)
        (resumed / "metrics.csv").write_text("".join(lines[:3]))       # header, iterations 1-2
        run_cli("train", "--runs-dir", str(tmp_path), "--run-name", resumed.name, "--resume",
                "--iterations", "3", "--no-eval")
        rows = [list(csv.DictReader(open(d / "metrics.csv"))) for d in (one, resumed)]
        assert [[float(r["iteration"]) for r in run] for run in rows] == [[1, 2, 3]] * 2
        return {k for k, v in rows[0][2].items() if not k.startswith("time/") and rows[1][2][k] != v}

    assert "train/reward" in one_piece_and_resumed("plain")


@pytest.mark.slow
def test_smoke_preset_trains_resumes_evaluates_and_plays(tmp_path):
    runs = str(tmp_path)
    run_cli("train", "--preset", "smoke", "--runs-dir", runs, "--run-name", "s", "--no-eval")
    run_dir = tmp_path / "s"
    with open(run_dir / "metrics.csv") as f:
        rows = list(csv.DictReader(f))
    assert [float(r["iteration"]) for r in rows] == [1, 2, 3]
    # (duck and sit have no policy data yet: duck episodes may walk first, sit comes after 5 s)
    for key in ("train/reward", "rew/lin_vel", "rew/alpha", "disc/walk/loss",
                "style/walk/reward", "losses/value", "policy/learning_rate"):
        assert key in rows[0], key
    assert list((run_dir / "tb").glob("events.out.tfevents.*")), "no TensorBoard events"
    assert_pinned_smoke_metrics(rows)
    # config.json records what ran: PPO's seed is the run's, every env setting is there
    ran = json.loads((run_dir / "config.json").read_text())
    assert ran["seed"] == ran["ppo"]["seed"] == 1 and ran["preset"] == "smoke"
    assert ran["env"]["sim"]["num_workers"] == 1 and ran["env"]["control"]["kp"] == 80.0
    assert ran["env"]["rewards"]["dof_acc"] == -2.5e-7
    assert torch.load(run_dir / "checkpoint.pt", weights_only=False)["iteration"] == 3

    # a second `train` on the same run refuses to overwrite it ...
    import subprocess
    import sys
    proc = subprocess.run([sys.executable, "multiamp.py", "train", "--preset", "smoke",
                           "--runs-dir", runs, "--run-name", "s"], capture_output=True,
                          text=True, cwd=Path(multiamp.__file__).parent)
    assert proc.returncode == 2 and "--resume" in proc.stderr
    # ... and --resume refuses a change of the robot count, by flag or by --set
    for change in (["--num-envs", "9"], ["--set", "num_envs=9"]):
        proc = subprocess.run([sys.executable, "multiamp.py", "train", "--preset", "smoke",
                               "--runs-dir", runs, "--run-name", "s", "--resume", *change],
                              capture_output=True, text=True, cwd=Path(multiamp.__file__).parent)
        assert proc.returncode == 2 and "num_envs is 8" in proc.stderr, (change, proc.stderr[-500:])
    # ... and --resume continues at iteration 4, with a --set change recorded in config.json
    run_cli("train", "--preset", "smoke", "--runs-dir", runs, "--run-name", "s", "--resume",
            "--iterations", "4", "--no-eval", "--set", "disc.style_weight=0.02")
    assert json.loads((run_dir / "config.json").read_text())["disc"]["style_weight"] == 0.02
    with open(run_dir / "metrics.csv") as f:
        assert [float(r["iteration"]) for r in csv.DictReader(f)] == [1, 2, 3, 4]
    # ... and a branch (the run's files copied to another folder) resumes under its own name
    (tmp_path / "b").mkdir()
    for name in ("checkpoint.pt", "config.json", "metrics.csv"):
        shutil.copy(run_dir / name, tmp_path / "b" / name)
    run_cli("train", "--preset", "smoke", "--runs-dir", runs, "--run-name", "b", "--resume",
            "--iterations", "5", "--no-eval")
    assert json.loads((tmp_path / "b" / "config.json").read_text())["run_name"] == "b"
    assert json.loads((run_dir / "config.json").read_text())["run_name"] == "s"

    out = run_cli("eval", "--checkpoint", str(run_dir / "checkpoint.pt"), "--robots", "2",
                  program="evaluate.py").stdout
    table = json.loads((run_dir / "eval.json").read_text())
    for skill in ("walk", "duck", "standup", "sitdown", "switch_walk_to_duck"):
        assert skill in table and skill in out, skill
    assert 0.0 <= table["walk"]["fall_rate"] <= 1.0
    # the forward/backward split averages back to the whole: min <= total <= max (or NaN
    # where one side had no robot-steps)
    walk = table["walk"]
    parts = [v for v in (walk["lin_vel_error_forward_m_s"], walk["lin_vel_error_backward_m_s"])
             if v is not None]
    assert parts and min(parts) - 1e-6 <= walk["lin_vel_error_m_s"] <= max(parts) + 1e-6
    # a walking robot's mean base height: above the ground, below the 2 m drop height
    assert 0.0 < walk["mean_base_height_m"] < 2.0
    # the lowest base height of a duck episode: above the ground, below the 2 m drop height
    assert 0.0 < table["duck"]["lowest_base_m"] < 2.0

    run_cli("play", "--runs-dir", runs, "--run-name", "s", program="evaluate.py")
    gif = run_dir / "play.gif"
    assert gif.exists() and gif.read_bytes()[:6] in (b"GIF89a", b"GIF87a")
    assert (run_dir / "curves.png").exists() and (run_dir / "policy.pt").exists()
    actor = torch.jit.load(str(run_dir / "policy.pt"))
    assert actor(torch.zeros(1, 63)).shape == (1, 16)
    # the exported policy (what policies/ ships) gives the checkpoint's table
    about = json.loads((run_dir / "policy.json").read_text())
    assert about["iteration"] == 4 and about["config"]["preset"] == "smoke" and "input" in about
    run_cli("eval", "--checkpoint", str(run_dir / "policy.pt"), "--robots", "2", "--runs-dir", runs,
            "--run-name", "shipped", program="evaluate.py")
    shipped = json.loads((tmp_path / "shipped" / "eval.json").read_text())
    assert {k: v for k, v in shipped.items() if k != "checkpoint"} == \
        {k: v for k, v in table.items() if k != "checkpoint"}


@pytest.mark.slow
@pytest.mark.parametrize("stop", ["SIGINT", "SIGTERM"])
def test_ctrl_c_or_sigterm_writes_a_checkpoint_and_exits_cleanly(tmp_path, stop):
    import signal
    import subprocess
    import sys
    import time
    root = Path(multiamp.__file__).parent
    # the whole process group gets the signal, as from a terminal: workers must survive it
    proc = subprocess.Popen([sys.executable, "multiamp.py", "train", "--preset", "smoke",
                             "--iterations", "1000", "--runs-dir", str(tmp_path),
                             "--run-name", "c"], cwd=root, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    metrics = tmp_path / "c" / "metrics.csv"
    deadline = time.time() + 120
    while time.time() < deadline and not (metrics.exists() and metrics.read_text().count("\n") >= 3):
        time.sleep(0.2)
    os.killpg(proc.pid, getattr(signal, stop))
    _, err = proc.communicate(timeout=60)
    # 128 + the signal: 130 for SIGINT, 143 for SIGTERM, so `make train && ...` stops
    assert proc.returncode == 128 + getattr(signal, stop).value, err[-2000:]
    assert f"interrupted by {stop}: checkpoint at iteration" in err and "Traceback" not in err
    state = torch.load(tmp_path / "c" / "checkpoint.pt", weights_only=False)
    assert 2 <= state["iteration"] < 1000


def test_prefix_ends_cut_the_returns_that_reach_ppo(tmp_path, monkeypatch):
    """extras["prefix_ends"] reaches PPO's storage as done + time-out (cut_prefix_returns),
    and nothing else sees it: the env's own dones, counted in train/done_rate, stay."""
    torch.set_num_threads(1)

    class Flagged(PointMassEnv):          # the 3rd step of every 4 ends a "prefix"
        def step(self, actions):
            out = super().step(actions)
            out[3]["prefix_ends"] = torch.full((self.num_envs,), int(self.t[0]) % 4 == 3)
            return out

    stored = []
    original = multiamp.PPO.store
    monkeypatch.setattr(multiamp.PPO, "store", lambda self, obs, act, r, d, to: (
        stored.append((d.clone(), to.clone())), original(self, obs, act, r, d, to))[1])
    for cut in (True, False):
        stored.clear()
        cfg = small_config(iterations=1)
        cfg.cut_prefix_returns = cut
        # episodes of 100 steps: no time-out within the 16 steps of the one iteration
        multiamp.learn(Flagged(8, episode_steps=100), [motion_sampler(0), motion_sampler(1)],
                       cfg, tmp_path / str(cut), progress=False)
        flags = [(d.all().item(), to.all().item(), d.any().item()) for d, to in stored]
        # steps 1..16: t = 3, 7, 11, 15 end a prefix -> indices 2, 6, 10, 14
        ends = [i for i in range(16) if (i + 1) % 4 == 3]
        assert len(stored) == 16
        assert [i for i, f in enumerate(flags) if f[2]] == (ends if cut else [])
        assert all(f[0] and f[1] for i, f in enumerate(flags) if i in ends) == cut
        with open(tmp_path / str(cut) / "metrics.csv") as f:
            assert float(next(csv.DictReader(f))["train/done_rate"]) == 0.0


def test_the_loop_applies_the_schedule_before_each_iteration_and_logs_it(tmp_path):
    torch.set_num_threads(1)
    seen = []

    class Configurable(PointMassEnv):
        def configure(self, changes):
            seen.append((dict(changes), int(self.t[0])))    # the env's step count when it is told

    cfg = small_config(iterations=4)
    # the preset's 0.5 until iteration 2, then a ramp 0 -> 3 reaching 3 at 5: 0 at 2, 1 at 3
    cfg.env["sit_buffer_s"] = 0.5
    cfg.schedule = {2: {"env.tasks.sit_buffer_s": {"ramp": [0.0, 3.0], "until": 5}}}
    multiamp.learn(Configurable(8, episode_steps=100), [motion_sampler(0), None], cfg, tmp_path,
                   progress=False)
    steps = cfg.ppo.num_steps
    # before the first reset (its episodes start under iteration 0's settings), then before
    # each roll-out
    b = "tasks.sit_buffer_s"
    assert seen == [({b: 0.5}, 0), ({b: 0.5}, 0), ({b: 0.5}, steps), ({b: 0.0}, 2 * steps), ({b: 1.0}, 3 * steps)]
    with open(tmp_path / "metrics.csv") as f:
        assert [float(r["schedule/env.tasks.sit_buffer_s"]) for r in csv.DictReader(f)] == [0.5, 0.5, 0.0, 1.0]


def test_scheduled_values_by_hand():
    from env_aow import scheduled as multiamp_scheduled
    schedule = {300: {"env.control.drive_share": {"ramp": [0.0, 1.0], "until": 600}},
                1200: {"env.tasks.sit_buffer_s": 0.5, "env.control.drive_share": 0.25}}
    assert multiamp_scheduled(schedule, 299) == {}
    # (450 - 300) / (600 - 300) = 0.5 of the way from 0 to 1; clipped at 1 past 600
    assert multiamp_scheduled(schedule, 450) == {"env.control.drive_share": 0.5}
    assert multiamp_scheduled(schedule, 900) == {"env.control.drive_share": 1.0}
    assert multiamp_scheduled(schedule, 1200) == {"env.control.drive_share": 0.25, "env.tasks.sit_buffer_s": 0.5}
    assert multiamp_scheduled({"300": schedule[300]}, 450) == {"env.control.drive_share": 0.5}   # JSON's keys


def test_a_schedule_that_cannot_run_is_refused_before_anything_is_built():
    cases = [({-1: {"env.tasks.sit_buffer_s": 0.5}}, "iteration -1 must be an int >= 0"),
             ({5: {"env.control.kp": 10.0}}, "env.control.kp cannot change mid-run"),
             ({5: {"env.tasks.sit_buffer_s": "long"}}, "env.tasks.sit_buffer_s='long': expected a float"),
             ({5: {"env.control.drive_share": {"ramp": [0.0, 1.0], "until": 5}}}, "a ramp is"),
             ({5: {"env.control.drive_share": {"ramp": [0.0], "until": 9}}}, "a ramp is")]
    for schedule, message in cases:
        cfg = multiamp.build_config("smoke")[0]
        cfg.schedule = schedule
        with pytest.raises(multiamp.ConfigError, match=re.escape(message)):
            multiamp.check_settings(cfg)
    # a value in range at its own iteration but not at the ramp's end: env_aow's check, named
    cfg = multiamp.build_config("smoke")[0]
    cfg.schedule = {2: {"env.control.drive_share": {"ramp": [0.0, 2.0], "until": 4}}}
    with pytest.raises(multiamp.ConfigError, match=re.escape("env.control.drive_share=2.0: must be a number in [0, 1]")):
        multiamp.build_aow(cfg)


def test_a_config_saved_with_curricula_loads_as_their_schedule():
    old = {"actuator_model": True, "actuator_from": 300, "actuator_iters": 600, "joint_vel_termination": True,
           "vel_limit_from": 600, "vel_limit_start": 2.5, "vel_limit_iters": 1200, "sit_buffer_from": 1200,
           "sit_buffer_late_s": 0.5, "walk_prefix_prob": [1.0, 0.75], "walk_prefix_from": 1200,
           "task_weights_from": 0, "task_weights_late": [1.0, 1.0, 5.0]}
    import env_aow
    env, schedule = env_aow.upgrade_settings(old)
    assert env == {"rewards": {}, "control": {"actuator_model": True, "drive_share": 0.0},
                   "disturb": {"joint_vel_termination": False}, "tasks": {"walk_prefix_prob": [1.0, 1.0]}}
    paper = multiamp.build_config("paper")[0].schedule
    # the same entries, and the 0.5 s sit buffer from 1200 that `paper` had then
    assert json.dumps(schedule) == json.dumps({**paper, 1200: {"env.tasks.sit_buffer_s": 0.5, **paper[1200]}})
    with pytest.raises(ValueError, match="task_weights_from .* no longer supported"):
        env_aow.upgrade_settings({"task_weights_from": 1200})
    with pytest.raises(ValueError, match=r"\['no_such'\] are no longer known"):
        env_aow.upgrade_settings({"kp": 80.0, "no_such": 1})


def test_the_walk_tracking_errors_are_averaged_over_the_walk_robots_only():
    stats = multiamp.RolloutStats(["walk"])
    zeros = torch.zeros(4)
    # robots 0 and 2 walk (task 0); the env zeroes the errors of the others
    state = {"lin_vel_error": torch.tensor([0.2, 0.0, 0.4, 0.0]),
             "ang_vel_error": torch.tensor([0.5, 0.0, 0.1, 0.0])}
    extras = {"state": state, "task": torch.tensor([0, 1, 0, 2]), "time_outs": zeros}
    stats.add(zeros, zeros, torch.zeros(4, dtype=torch.long), zeros, extras)
    state = {"lin_vel_error": torch.tensor([0.6, 0.0, 0.0, 0.0]),
             "ang_vel_error": torch.tensor([0.3, 0.0, 0.3, 0.0])}
    stats.add(zeros, zeros, torch.zeros(4, dtype=torch.long), zeros, {**extras, "state": state})
    out = stats.summary()
    # two steps of two walkers: (0.2 + 0.4 + 0.6 + 0) / 4 = 0.3, (0.5 + 0.1 + 0.3 + 0.3) / 4 = 0.3
    assert out["walk/lin_vel_error"] == pytest.approx(0.3)
    assert out["walk/ang_vel_error"] == pytest.approx(0.3)
    # no walk robot at all: no walk metric (not a 0/0)
    stats = multiamp.RolloutStats(["walk"])
    stats.add(zeros, zeros, torch.zeros(4, dtype=torch.long), zeros, {**extras, "task": torch.ones(4)})
    assert "walk/lin_vel_error" not in stats.summary()


def test_a_saved_config_with_the_retired_init_policy_loads_only_without_one():
    saved = json.loads((Path(__file__).resolve().parents[1] / "results/standup_teacher/config.json").read_text())
    assert saved["init_policy"] == "" and multiamp.config_from_dict(saved).seed == saved["seed"]
    with pytest.raises(multiamp.ConfigError, match=r"init_policy='a/policy.pt': this version has no such setting"):
        multiamp.config_from_dict({**saved, "init_policy": "a/policy.pt"})
