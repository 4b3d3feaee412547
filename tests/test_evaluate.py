"""evaluate.py: the skills table and robustness rows from hand-made records, clear errors;
style_fidelity.py: the style score by hand and against what it must and must not see.

The end-to-end use (eval and play of a trained smoke run) is in test_multiamp.py, where
the run is trained once.
"""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import evaluate
import figures
import style_fidelity
import viewer

ROOT = Path(__file__).resolve().parents[1]


# ---- hand-made records of run_episodes: (state key -> (T, N) arrays, alive (T, N), fell (N,), dt)
def standup_records():
    """3 robots, 10 steps of 0.1 s: stand-up success 1/3, stand rate 2/3, sit-down 1/2."""
    T, N, dt = 10, 3, 0.1
    f = lambda v=0.0: np.full((T, N), v)                                   # noqa: E731
    s = {"phase": f(0).astype(int), "standing": f(0).astype(bool), "front_contact": f(1).astype(bool),
         "alpha": f(1.5), "nav_error": f(0.2), "base_vz": f(0.1), "knee_torque": np.full((T, N, 4), 5.0),
         "front_force": f(100.0), "hind_knee_q": f(-1.0), "too_fast": f(0).astype(bool)}
    alive = f(1).astype(bool)
    # robot 0: stands at t = 2..5, drives (phase 1) from t = 3, sit command at t = 6, front
    # wheels down again at t = 7 with a vertical speed of 0.8 m/s and a knee torque of 30 Nm
    s["phase"][3:6, 0], s["phase"][6:, 0] = 1, 2
    s["standing"][2:6, 0] = True
    s["front_contact"][2:7, 0] = False
    s["base_vz"][7, 0], s["knee_torque"][8, 0, 2], s["front_force"][8, 0] = -0.8, 30.0, 650.0
    # robot 1: never stands, falls at t = 4;  robot 2: stands at t = 3 only, falls at t = 5
    alive[5:, 1] = False
    s["standing"][3, 2], s["phase"][3:, 2], s["front_contact"][3, 2] = True, 1, False
    alive[6:, 2] = False
    return s, alive, np.array([False, True, True]), dt


def walk_records(errors=(0.1, 0.3)):
    """2 robots, 2 s of 0.02 s steps: robot r's velocity error errors[r] after the first second
    (9 m/s before it, which the table skips); robot 0 forwards, robot 1 backwards and falls."""
    T, N, dt = 100, 2, 0.02
    s = {"lin_vel_error": np.zeros((T, N)), "ang_vel_error": np.full((T, N), 0.3),
         "command": np.zeros((T, N, 3)), "base_height": np.full((T, N), 0.6), "too_fast": np.zeros((T, N), bool)}
    s["too_fast"][60, 1] = True                       # robot 1's fall: the joint-velocity limits
    s["lin_vel_error"][:50] = 9.0                     # ignored: inside the first second
    s["lin_vel_error"][50:] = errors
    s["command"][:, 0, 0], s["command"][:, 1, 0] = 0.5, -0.5
    return s, np.ones((T, N), bool), np.array([False, True]), dt


def duck_records():
    """3 robots, 4 steps: all pass the goal at the end; robot 1 touched the table, robot 2
    fell, robot 0 crouched to 0.3 m: success 1/3."""
    T, N = 4, 3
    s = {"table_contact": np.zeros((T, N), bool), "goal_dx": np.full((T, N), 1.0),
         "base_height": np.full((T, N), 0.5)}
    s["goal_dx"][3, :] = -0.1
    s["table_contact"][1, 1] = True
    s["base_height"][2, 0] = 0.3
    return s, np.ones((T, N), bool), np.array([False, False, True]), 0.02


def test_standup_metrics_on_hand_made_records():
    stand, sit = evaluate.standup_metrics(*standup_records())
    assert stand["stand_rate"] == pytest.approx(2 / 3)          # robots 0 and 2 stood
    assert stand["success_rate"] == pytest.approx(1 / 3)        # robot 2 fell before "sit"
    assert stand["stand_duration_s"] == pytest.approx((4 + 0 + 1) / 3 * 0.1)
    assert stand["two_wheel_tracking_error_m_s"] == pytest.approx(0.2)
    assert sit["success_rate"] == pytest.approx(1 / 2)          # robot 0 of the two that stood
    assert sit["peak_vertical_speed_m_s"] == pytest.approx(0.8)  # max |vz| over t = 2..12
    assert sit["peak_knee_torque_Nm"] == pytest.approx(30.0)
    assert sit["peak_front_wheel_force_N"] == pytest.approx(650.0)
    assert sit["ended_by_joint_limit"] == 0.0


def test_sit_downs_ended_by_the_joint_limits_count_after_the_sit_command_only():
    # robot 0 (stood, sit command at t = 6) now ends by the limits at t = 8, after the
    # command; robot 2 (stood) by the limits at t = 5, before it: 1 of the 2 that stood
    s, alive, fell, dt = standup_records()
    s["too_fast"][8, 0], s["too_fast"][5, 2] = True, True
    alive[9:, 0], fell[0] = False, True
    _, sit = evaluate.standup_metrics(s, alive, fell, dt)
    assert sit["ended_by_joint_limit"] == pytest.approx(1 / 2)
    assert sit["success_rate"] == 0.0                           # robot 0 fell


def test_knee_first_order_of_the_sit_down_on_hand_made_records():
    """2 robots stand at t = 1..4, sit command at t = 5, front wheels down at t = 10 (0.1 s
    steps; values exact in binary). Robot 0 bends its hind knees first: flexion change 0, .25,
    .5, .75, 1, 1 over t = 5..10 passes half of 1 at t = 7; the trunk tilts 0, 0, .25, .5, 1,
    1.5 and passes half of 1.5 at t = 9: the knees lead by 2 steps = 0.2 s. Robot 1 tilts first: half its
    tilt at t = 6, half its knee change at t = 9: -3 steps = -0.3 s. Mean (0.2 - 0.3) / 2."""
    T, N, dt = 12, 2, 0.1
    f = lambda v=0.0: np.full((T, N), v)                                   # noqa: E731
    s = {"phase": f(0).astype(int), "standing": f(0).astype(bool), "front_contact": f(1).astype(bool),
         "alpha": f(0.0), "nav_error": f(0.0), "base_vz": f(0.0), "knee_torque": np.zeros((T, N, 4)),
         "front_force": f(0.0), "hind_knee_q": f(-1.0), "too_fast": f(0).astype(bool)}
    s["standing"][1:5], s["phase"][5:], s["front_contact"][1:10] = True, 2, False
    s["alpha"][5:11, 0] = 0, 0, .25, .5, 1, 1.5
    s["alpha"][5:11, 1] = 0, 1, 1.25, 1.5, 1.5, 1.5
    s["hind_knee_q"][5:11, 0] = -1.0, -1.25, -1.5, -1.75, -2.0, -2.0     # flexes by 1
    s["hind_knee_q"][5:11, 1] = -1.0, -1.0, -1.0, -1.25, -2.0, -2.0
    s["alpha"][11], s["hind_knee_q"][11] = 1.5, -2.0
    _, sit = evaluate.standup_metrics(s, f(1).astype(bool), np.zeros(N, bool), dt)
    assert sit["knee_first_rate"] == pytest.approx(0.5)
    assert sit["knee_lead_s"] == pytest.approx(-0.05)


def test_walk_metrics_skip_the_first_second_and_split_by_direction():
    m = evaluate.walk_metrics(*walk_records())
    assert m["lin_vel_error_m_s"] == pytest.approx((0.1 + 0.3) / 2)
    assert m["lin_vel_error_forward_m_s"] == pytest.approx(0.1)
    assert m["lin_vel_error_backward_m_s"] == pytest.approx(0.3)
    assert m["fall_rate"] == 0.5 and m["ang_vel_error_rad_s"] == pytest.approx(0.3)
    assert m["fall_rate_joint_limit"] == 0.5          # 1 of 2 robots, the one that fell
    # no yaw commanded: no turning steps, and both robots count as straight (1 of 2 fell)
    assert np.isnan(m["ang_vel_error_turning_rad_s"]) and np.isnan(m["fall_rate_turning"])
    assert m["fall_rate_straight"] == 0.5


def test_walk_metrics_split_the_yaw_error_and_falls_by_turning():
    T, N, dt = 100, 3, 0.02
    s = {"lin_vel_error": np.zeros((T, N)), "ang_vel_error": np.zeros((T, N)),
         "command": np.zeros((T, N, 3)), "base_height": np.full((T, N), 0.6), "too_fast": np.zeros((T, N), bool)}
    s["command"][:, :, 2] = 0.8, -0.5, 0.1            # robots 0, 1 turn (|yaw| >= 0.3), 2 not
    s["ang_vel_error"][:, 0], s["ang_vel_error"][:, 1] = 0.8, 0.4    # 0 does not turn at all
    s["ang_vel_error"][:, 2] = 0.05
    alive, fell = np.ones((T, N), bool), np.array([True, False, False])
    m = evaluate.walk_metrics(s, alive, fell, dt)
    assert m["ang_vel_error_turning_rad_s"] == pytest.approx((0.8 + 0.4) / 2)   # 0.6
    assert m["commanded_yaw_turning_rad_s"] == pytest.approx((0.8 + 0.5) / 2)   # 0.65
    assert m["fall_rate_turning"] == 0.5 and m["fall_rate_straight"] == 0.0
    assert m["ang_vel_error_rad_s"] == pytest.approx((0.8 + 0.4 + 0.05) / 3)


def test_duck_success_needs_the_goal_without_touch_or_fall():
    m = evaluate.duck_metrics(*duck_records())
    assert m["success_rate"] == pytest.approx(1 / 3)  # robot 2 fell
    assert m["touched_table"] == pytest.approx(1 / 3)
    assert m["lowest_base_m"] == pytest.approx((0.3 + 0.5 + 0.5) / 3)


@pytest.mark.parametrize("command", [["eval", "--checkpoint", "nowhere/checkpoint.pt"],
                                     ["play", "--run-name", "no_such_run"]])
def test_a_missing_checkpoint_is_one_clear_line(command):
    proc = subprocess.run([sys.executable, str(ROOT / "evaluate.py"), *command], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    lines = [line for line in proc.stderr.splitlines() if line.startswith("evaluate:")]
    assert len(lines) == 1 and "checkpoint.pt" in lines[0] and "Traceback" not in proc.stderr


def test_paper_without_a_checkpoint_falls_back_to_the_shipped_policy(tmp_path, monkeypatch):
    shipped = tmp_path / "policies" / "paper" / "policy.pt"
    shipped.parent.mkdir(parents=True)
    shipped.write_bytes(b"")
    monkeypatch.setattr(evaluate, "SHIPPED", shipped)
    assert evaluate.policy_of(tmp_path / "runs" / "paper", None) == shipped
    (tmp_path / "runs" / "paper").mkdir(parents=True)
    (tmp_path / "runs" / "paper" / "checkpoint.pt").write_bytes(b"")     # your own run wins
    assert evaluate.policy_of(tmp_path / "runs" / "paper", None).name == "checkpoint.pt"
    assert evaluate.policy_of(tmp_path / "runs" / "mine", None) == tmp_path / "runs" / "mine" / "checkpoint.pt"


@pytest.mark.parametrize("preset", ["paper", "paper_calm"])
def test_the_shipped_policy_is_the_preset_of_this_code(preset):
    """policies/<preset> was trained with today's settings of that preset (`paper`: `make
    train`): a change to the preset must ship a freshly trained policy with it."""
    import json
    import torch
    import multiamp
    about = json.loads((ROOT / "policies" / preset / "policy.json").read_text())
    shipped = multiamp.config_from_dict(about["config"])
    # a setting added since is at its default there: new fields default to the old behaviour
    shipped.env = multiamp.full_env(shipped.env)
    today = multiamp.build_config(preset)[0]
    today.env = multiamp.full_env(today.env)
    # where its files go and which checkpoints it keeps do not shape a policy
    differ = [k for k, v in multiamp.all_settings(today).items() if k not in ("run_name", "env.sim.num_workers", "keep_from")
              and json.dumps(v) != json.dumps(multiamp.all_settings(shipped).get(k))]
    assert not differ, f"the {preset} preset changed in {differ}: retrain and ship policies/{preset} again"
    actor = torch.jit.load(str(ROOT / "policies" / preset / "policy.pt"))
    assert actor(torch.zeros(3, 63)).shape == (3, 16) and about["iteration"] == today.iterations


def test_auc_by_hand():
    assert style_fidelity.auc(np.array([1.0, 2.0, 3.0]), np.array([0.0, 0.5])) == 1.0   # every pair ordered
    assert style_fidelity.auc(np.array([0.0]), np.array([1.0])) == 0.0
    assert style_fidelity.auc(np.array([1.0, 1.0]), np.array([1.0, 1.0])) == 0.5          # all ties: half
    # positives {1, 3}, negatives {2}: pairs (1 < 2), (3 > 2) -> 1 of 2
    assert style_fidelity.auc(np.array([1.0, 3.0]), np.array([2.0])) == 0.5


def test_style_score_tells_apart_only_what_differs_above_the_floors():
    rng = np.random.default_rng(0)
    floors = style_fidelity.phi_floors()                                    # (100,)
    same = [rng.normal(size=(2000, 100)) for _ in range(2)]           # one distribution, twice
    s = style_fidelity.two_sample_score(*same, floors=np.full(100, 1e-9))
    assert abs(s["auc"] - 0.5) < 0.05, s
    shifted = same[1].copy()
    shifted[:, :5] += 2.0                                             # five columns moved by 2 std
    s = style_fidelity.two_sample_score(same[0], shifted, floors=np.full(100, 1e-9))
    assert s["auc"] > 0.95 and {name for name, _ in s["largest_gaps"]} <= set(style_fidelity.phi_names()[:5]), s
    # data constant in every column, the policy jittering at a fifth of each floor: no floor
    # separates them perfectly, the floors hide it
    still, jitter = np.zeros((2000, 100)), rng.normal(size=(2000, 100)) * 0.2 * floors
    assert style_fidelity.two_sample_score(jitter, still, floors=np.full(100, 1e-9))["auc"] > 0.95
    assert style_fidelity.two_sample_score(jitter, still, floors=floors)["auc"] < 0.6


def test_nn_interval_by_hand():
    # every robot at 0.8: every draw averages 0.8
    assert style_fidelity.nn_interval([[r, 0.8, 10] for r in range(5)]) == pytest.approx((0.8, 0.8))
    # robot A at 1.0 over 3 transitions, B at 3.0 over 1; a draw of two robots is AA (p 1/4):
    # 1.0, AB (1/2): (3 * 1 + 3) / 4 = 1.5, BB (1/4): 3.0 -> the 2.5 / 97.5 percentiles 1 and 3
    assert style_fidelity.nn_interval([[0, 1.0, 3], [1, 3.0, 1]]) == pytest.approx((1.0, 3.0))


def test_nn_interval_is_as_wide_as_the_normal_theory_says():
    # 32 robots of 50 transitions, robot means ~ N(1, 0.1^2): the mean's 95 % interval is about
    # +-1.96 s / sqrt(32) (s the robots' spread, population form as the bootstrap draws it)
    m = np.random.default_rng(1).normal(1.0, 0.1, 32)
    lo, hi = style_fidelity.nn_interval([[r, v, 50] for r, v in enumerate(m)])
    half = 1.96 * m.std() / np.sqrt(32)
    assert lo < m.mean() < hi and abs((hi - lo) / (2 * half) - 1) < 0.1, (lo, hi, half)


def test_style_score_per_robot_adds_up_to_the_distance():
    rng = np.random.default_rng(0)
    floors = np.full(100, 1e-9)
    data = rng.normal(size=(2000, 100))
    policy = rng.normal(size=(2000, 100))
    robots = np.repeat(np.arange(4), 500)                             # robots 0-3, 500 each
    policy[robots >= 2] += 1.0                                        # robots 2 and 3 moved off the data
    s = style_fidelity.two_sample_score(policy, data, floors=floors, robots=robots)
    who, m, c = np.array(s["nn_by_robot"]).T
    assert c.sum() == s["transitions"] and (m * c).sum() / c.sum() == pytest.approx(s["nn_distance"])
    assert who.tolist() == [0, 1, 2, 3] and max(m[:2]) < min(m[2:]) and s["nn_ci"][0] <= s["nn_distance"] <= s["nn_ci"][1]
    assert "nn_ci" not in style_fidelity.two_sample_score(policy, data, floors=floors)
    # style_robots: robot 1's steps under style 2 while alive, robot 0's under style 0
    T, N, P = 3, 2, style_fidelity.md.PHI_DIM
    records = {"style": np.array([[0, 2], [0, 2], [2, 2]]), "phi": np.zeros((T, N, P)), "phi_next": np.zeros((T, N, P))}
    alive = np.array([[True, True], [True, False], [True, False]])
    x, who = style_fidelity.style_transitions(records, alive, 2), style_fidelity.style_robots(records, alive, 2)
    assert x.shape == (2, 2 * P) and who.tolist() == [1, 0]          # (t0, robot 1), (t2, robot 0)


def test_evaluation_is_calm_and_each_robustness_condition_changes_one_thing():
    import json
    config = json.loads((ROOT / "policies" / "paper" / "policy.json").read_text())["config"]
    env = json.loads(json.dumps(config["env"]))                      # grouped, as a run saves it
    env["disturb"].update(pushes=True, randomize_friction=True)
    env["terrain"]["on"], env["tasks"]["walk_prefix_prob"] = True, [1.0, 0.75]
    trained = {**config, "env": env}
    calm = evaluate.env_config(trained, num_envs=2)
    assert not (calm.disturb.pushes or calm.disturb.timed_pushes or calm.disturb.randomize_friction or calm.disturb.randomize_payload or calm.terrain.on)
    assert calm.tasks.walk_prefix_prob == 1.0           # walk -> stand: every robot walks its 2 s first
    # the duck row's robots, all ducks
    evaluate.env_aow.check_config(evaluate.env_config(trained, num_envs=2, task_weights=(0.0, 1.0, 0.0)))
    changed = {}
    drive = {"actuator_model": True, "actuator_saturation_nm": 120.0}     # what the run's robot lacks of it
    by_name = evaluate.env_aow.by_name
    drive = {k: v for k, v in drive.items() if by_name(calm)[k] != v}
    for name, overrides in evaluate.ROBUSTNESS.items():
        cfg = by_name(evaluate.env_config(trained, num_envs=2, **overrides))
        changed[name] = {k: v for k, v in cfg.items() if v != by_name(calm)[k]}
    assert changed == {"nominal": {}, "random_pushes": {"pushes": True, "push_interval_s": 5.0},
                       "timed_pushes": {"timed_pushes": True, "timed_push_prob": 1.0},
                       "timed_pushes_forward": {"timed_pushes": True, "timed_push_prob": 1.0,
                                                "timed_push_vel": -0.5},
                       "actuator_model": {k: v for k, v in drive.items() if k == "actuator_model"},
                       "torque_speed": drive,
                       "friction_0.5": {"wheel_friction": 0.5}, "friction_1.25": {"wheel_friction": 1.25},
                       "payload_-5kg": {"payload_kg": -5.0}, "payload_+5kg": {"payload_kg": 5.0},
                       **{f"terrain_level_{k}": {"on": True, "curriculum": False, "start_level": k}
                          for k in (0, 3, 6, 9)}}


def canned_policy(monkeypatch, task_weights=(1.0, 1.0, 1.0), iteration=1400):
    """evaluate's policy and episodes replaced by hand-made ones: each task's records above,
    the walk's error 0.1 m/s higher per kg of payload. -> the (task, overrides, env) of each
    episode batch the code asked for"""
    seen = []

    def episodes(act, config, task, episodes, seed, **overrides):
        seen.append((task, overrides, {**config["env"], **config.get("robot", {})}))
        if task == "walk":
            extra = 0.1 * overrides.get("payload_kg", 0.0)
            return walk_records((0.1 + extra, 0.3 + extra))
        return duck_records() if task == "duck" else standup_records()
    config = {"preset": "mine", "task_weights": list(task_weights), "env": {}}
    monkeypatch.setattr(evaluate, "load_policy", lambda path: (None, config, iteration))
    monkeypatch.setattr(evaluate, "skill_episodes", episodes)
    return seen


def test_robustness_rows_of_hand_made_records_join_the_skills_table_of_the_same_policy(tmp_path, monkeypatch):
    seen = canned_policy(monkeypatch)
    R = evaluate.ROBUSTNESS
    monkeypatch.setattr(evaluate, "ROBUSTNESS", {k: R[k] for k in ("nominal", "payload_+5kg", "timed_pushes",
                                                                   "terrain_level_3")})
    policy = tmp_path / "policy.pt"
    (tmp_path / "eval.json").write_text(json.dumps({"checkpoint": str(policy), "iteration": 1400,
                                                    "walk": {"fall_rate": 0.5}}))
    rows = evaluate.robustness(policy, episodes=2, out_dir=tmp_path)
    # walk: (0.1 + 0.3) / 2 = 0.2 m/s, 1 of 2 fell; duck 1/3; stand-up 1/3, sit-down 1/2
    every = {"walk_error_m_s": 0.2, "walk_falls": 0.5, "duck": 1 / 3, "standup": 1 / 3, "sitdown": 0.5}
    assert rows == {"robots": 2, "nominal": pytest.approx(every),
                    # +5 kg: 0.1 x 5 = 0.5 m/s more on each robot, (0.6 + 0.8) / 2 = 0.7
                    "payload_+5kg": pytest.approx({**every, "walk_error_m_s": 0.7}),
                    # the timed push kicks the stand-up alone, terrain holds the walk alone
                    "timed_pushes": pytest.approx({"standup": 1 / 3, "sitdown": 0.5}),
                    "terrain_level_3": pytest.approx({"walk_error_m_s": 0.2, "walk_falls": 0.5})}
    # as the skills table's rows: duck and stand-up without walking first, the sit command at 5 s
    pushed = [(task, o) for task, o, _ in seen if o.get("timed_pushes")]
    assert pushed == [("standup", {"walk_prefix_s": (0.0, 0.0), "sit_time_s": (5.0, 5.0), **R["timed_pushes"]})]
    table = json.loads((tmp_path / "eval.json").read_text())
    assert table["walk"] == {"fall_rate": 0.5} and table["robustness"] == json.loads(json.dumps(rows))
    lines = {line.split()[0]: line.split()[1:] for line in evaluate.format_robustness(rows).splitlines()[2:]}
    assert lines["payload_+5kg"] == ["0.700", "0.500", "0.333", "0.333", "0.500"]
    assert lines["timed_pushes"] == ["-", "-", "-", "0.333", "0.500"]
    # a new skills table of the same policy keeps it; of another iteration it does not; an
    # unreadable file is replaced, with a note
    (tmp_path / "broken.json").write_text("{not json")
    evaluate.write_eval(tmp_path / "broken.json", {"checkpoint": "x", "iteration": 1})
    assert json.loads((tmp_path / "broken.json").read_text()) == {"checkpoint": "x", "iteration": 1}
    evaluate.write_eval(tmp_path / "eval.json", {"checkpoint": str(policy), "iteration": 1400, "walk": {}})
    assert "robustness" in json.loads((tmp_path / "eval.json").read_text())
    # ... nor of the same file named through a link to its folder (another checkout of runs/)
    (tmp_path / "link").symlink_to(tmp_path)
    evaluate.write_eval(tmp_path / "eval.json", {"checkpoint": str(tmp_path / "link" / "policy.pt"), "iteration": 1400})
    assert "robustness" in json.loads((tmp_path / "eval.json").read_text())
    evaluate.write_eval(tmp_path / "eval.json", {"checkpoint": str(policy), "iteration": 1500, "walk": {}})
    assert "robustness" not in json.loads((tmp_path / "eval.json").read_text())


def test_robustness_on_another_runs_robot(tmp_path, monkeypatch):
    # a run's config.json: paper's drive with Isaac Lab's curve (120 Nm), ending an episode
    # past 1.5 x 7.5 = 11.25 rad/s at a leg for 2 steps; the shipped paper_calm's policy.json:
    # ideal drives, no limit, and EnvConfig's defaults for the settings it predates (no curve)
    config = tmp_path / "config.json"
    config.write_text(json.dumps({"preset": "paper", "env": {
        "actuator_model": True, "actuator_saturation_nm": 120.0, "joint_vel_termination": True,
        "leg_vel_limit": 11.25, "vel_limit_steps": 2}}))
    name, drive = evaluate.robot_of(config)
    assert name == "paper" and set(drive) == set(evaluate.ROBOT_KEYS)
    assert drive["actuator_model"] and drive["actuator_saturation_nm"] == 120.0 and drive["leg_vel_limit"] == 11.25
    name, calm = evaluate.robot_of(ROOT / "policies" / "paper_calm" / "policy.json")
    assert name == "paper_calm" and not (calm["actuator_model"] or calm["joint_vel_termination"])
    assert calm["actuator_saturation_nm"] == 0.0
    (tmp_path / "bad.json").write_text(json.dumps({"preset": "x"}))          # no env
    for bad in (tmp_path / "missing.json", tmp_path / "bad.json"):
        with pytest.raises(evaluate.EvalError, match=f"--robot-of {bad}: not a run's config.json"):
            evaluate.robot_of(bad)
    # a policy that trained the walk and the stand-up, no duck, put on paper's robot
    seen = canned_policy(monkeypatch, task_weights=(1.0, 0.0, 2.0))
    monkeypatch.setattr(evaluate, "ROBUSTNESS", {"nominal": {}})
    policy = tmp_path / "policy.pt"
    (tmp_path / "eval.json").write_text(json.dumps({"checkpoint": str(policy), "iteration": 1400,
                                                    "robustness": {"robots": 3}}))
    rows = evaluate.robustness(policy, episodes=1, out_dir=tmp_path, robot=config)
    assert [task for task, _, _ in seen] == ["walk", "standup"] and all(env == drive for _, _, env in seen)
    assert rows == {"robots": 1, "robot_of": "paper", "robot_file": str(config), "nominal": pytest.approx(
        {"walk_error_m_s": 0.2, "walk_falls": 0.5, "standup": 1 / 3, "sitdown": 0.5})}
    table = json.loads((tmp_path / "eval.json").read_text())
    assert table["robustness"] == {"robots": 3}                        # its own robot's table stays
    assert table["robustness_on_paper"] == json.loads(json.dumps(rows))
    assert "on paper's robot" in evaluate.format_robustness(rows)


def test_viewer_keys_switch_the_skill_and_step_the_command_within_its_range():
    import pybullet as pb
    import env_aow
    cfg = {"cmd_vx": (-1.0, 1.0), "cmd_yaw": (-1.0, 1.0), "nav_vx": (-0.5, 0.5), "nav_yaw": (-0.5, 0.5),
           "duck_cmd_vx": 0.5}
    state = {"style": env_aow.STYLE_WALK, "vx": 0.0, "yaw": 0.0}
    for _ in range(3):
        state = viewer.view_key(state, pb.B3G_UP_ARROW, cfg)
    state = viewer.view_key(state, pb.B3G_RIGHT_ARROW, cfg)
    assert state == {"style": env_aow.STYLE_WALK, "vx": pytest.approx(0.3), "yaw": pytest.approx(-0.1)}
    for _ in range(15):                                                   # 1.8 m/s: held at the range
        state = viewer.view_key(state, pb.B3G_UP_ARROW, cfg)
    assert state["vx"] == 1.0
    state = viewer.view_key(state, ord("3"), cfg)                        # stand up: two-wheel range
    assert state == {"style": env_aow.STYLE_STAND, "vx": 0.5, "yaw": pytest.approx(-0.1)}
    assert viewer.view_key(state, ord("x"), cfg) == state               # not a key of the viewer
    assert viewer.view_key(state, ord(" "), cfg)["vx"] == 0.0
    assert [viewer.view_key(state, ord(k), cfg)["style"] for k in "1243"] == [0, 1, 3, 2]
    # the policy sees the selector and the command in its observation columns, scaled
    obs = viewer.steer(torch_zeros(2), {"style": env_aow.STYLE_STAND, "vx": 0.5, "yaw": -0.4}, cfg)
    # vx 0.5 x 2, yaw -0.4 x 0.25 (env_aow.OBS_SCALES)
    np.testing.assert_allclose(obs[:, 9:12].numpy(), [[1.0, 0.0, -0.1]] * 2, rtol=1e-6)
    assert obs[:, 56:60].tolist() == [[0, 0, 1, 0]] * 2
    sit = viewer.steer(torch_zeros(1), {"style": env_aow.STYLE_SIT, "vx": 0.5, "yaw": -0.4}, cfg)
    assert sit[0, 9:12].tolist() == [0.0, 0.0, 0.0]                       # sitting: no command


def torch_zeros(n):
    import torch
    return torch.zeros(n, 63)


def test_viewer_on_a_headless_machine_is_one_clear_line(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    with pytest.raises(evaluate.EvalError, match=r"needs a display .*make play"):
        viewer.view(ROOT / "policies" / "paper" / "policy.pt", seconds=0.1)


def test_gif_frames_name_the_skill_selector_command_and_time():
    import env_aow
    assert [viewer.skill_label(s, ph) for s, ph in ((0, 0), (1, 0), (2, 0), (2, 1), (3, 2))] == \
        ["walk", "duck", "stand up", "drive on two wheels", "sit down"]
    blank = np.full((60, 200, 3), 255, np.uint8)
    extras = {"style": np.array([env_aow.STYLE_SIT]),
              "state": {"phase": np.array([2]), "command": np.array([[0.0, 0.0, 0.0]])}}
    out = viewer.labelled(blank, extras, 0, 5.2)
    assert out.shape == blank.shape and (out[:28] < 128).any() and (out[30:] == 255).all()   # text on top


def test_export_writes_torchscript_onnx_and_a_contract_that_agree(tmp_path):
    """A fresh PPO agent saved as a checkpoint, exported: ONNX (the onnx package's reference
    evaluator) and TorchScript give the same actions on random observations."""
    import json
    import onnx
    import torch
    from onnx.reference import ReferenceEvaluator
    import multiamp
    from ppo import PPO
    cfg = multiamp.build_config("smoke")[0]
    cfg.env = multiamp.full_env(cfg.env)
    agent = PPO(63, 16, 1, cfg.ppo)
    agent.actor_critic.normalizer.update(torch.randn(64, 63) * 3 + 1)   # a normaliser that does something
    from dataclasses import asdict
    torch.save({"iteration": 7, "ppo": agent.state_dict(), "config": asdict(cfg)}, tmp_path / "checkpoint.pt")
    assert evaluate.main(["export", "--checkpoint", str(tmp_path / "checkpoint.pt"), "--out", str(tmp_path / "x")]) == 0
    script = torch.jit.load(str(tmp_path / "x" / "policy.pt"))
    obs = torch.randn(5, 63) * 2
    actions = script(obs)
    assert not actions.requires_grad                                     # inference: plain tensors
    onnx_actions = ReferenceEvaluator(onnx.load(str(tmp_path / "x" / "policy.onnx"))).run(None, {"obs": obs.numpy()})[0]
    np.testing.assert_allclose(onnx_actions, actions.numpy(), rtol=1e-4, atol=1e-5)
    about = json.loads((tmp_path / "x" / "policy.json").read_text())
    assert about["iteration"] == 7 and about["rate_hz"] == 50 and about["physics_hz"] == 200
    assert about["pd"] == {"kp": 80.0, "kd": 2.0, "leg_torque_limit_Nm": 80.0, "wheel_torque_limit_Nm": 40.0}
    assert set(about["robot"]) == set(evaluate.ROBOT_KEYS) and not about["robot"]["actuator_model"]   # smoke: ideal
    assert about["joint_order"][:4] == ["LF_HAA", "LF_HFE", "LF_KFE", "LF_WHEEL"] and len(about["leg_joints"]) == 12
    columns = [c for entry in about["observation"] for c in range(*entry["columns"])]
    assert columns == list(range(63))                                    # every column described once
    scales = {tuple(e["columns"]): e["scale"] for e in about["observation"]}
    assert scales[(9, 12)] == [2.0, 2.0, 0.25] and scales[(24, 40)] == [0.05] * 16
    assert about["action"]["action_scale"] == 0.5 and about["action"]["wheel_vel_scale"] == 10.0


@pytest.mark.slow
@pytest.mark.skipif(not __import__("shutil").which("xvfb-run"), reason="no virtual display (xvfb-run) here")
def test_viewer_opens_a_window_on_a_virtual_display_and_closes():
    proc = subprocess.run(["xvfb-run", "-a", sys.executable, "evaluate.py", "play", "--gui", "--seconds", "0.2",
                           "--checkpoint", str(ROOT / "policies" / "paper" / "policy.pt")],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0 and "viewer closed after 0.2 s" in proc.stdout, proc.stderr[-1500:]


def fake_run(folder: Path, columns: dict) -> Path:
    """A run folder with metrics.csv: iterations 1..40, the given columns."""
    folder.mkdir(parents=True)
    keys = ["iteration", *columns]
    lines = [",".join(keys)] + [",".join([str(i)] + [f(i) for f in columns.values()]) for i in range(1, 41)]
    (folder / "metrics.csv").write_text("\n".join(lines) + "\n")
    return folder


def test_curves_of_a_data_free_run_draw_without_a_warning(tmp_path):
    import warnings
    # no disc/* column (a data-free run); rew/duck logged from iteration 21 on (empty before)
    run = fake_run(tmp_path / "free", {"train/reward": lambda i: "0.05", "episode/length_s": lambda i: "10",
                                       "rew/duck": lambda i: "0.8" if i > 20 else ""})
    pts = figures.curve_points(figures.read_metrics(run), "rew/duck")
    assert pts.shape == (20, 2) and pts[0].tolist() == [21.0, 0.8]          # iterations 21..40
    with warnings.catch_warnings():
        warnings.simplefilter("error")                 # matplotlib's "No artists with labels" would raise here
        out = figures.plot_curves(run)
    assert out == run / "curves.png" and out.stat().st_size > 0
    with pytest.raises(figures.FigureError, match=r"^\S*nowhere/metrics.csv not found$"):
        figures.read_metrics(tmp_path / "nowhere")


def test_disc_accuracy_is_the_mean_of_the_last_500_iterations_up_to_the_checkpoint(tmp_path):
    # iterations 1-700: walk's D at 1.0 up to 100, then 0.5; the sit D logs every other row
    rows = ["iteration,disc/walk/accuracy,disc/sit/accuracy,disc/walk/loss"]
    rows += [f"{it},{1.0 if it <= 100 else 0.5},{0.8 if it % 2 else ''},0.1" for it in range(1, 701)]
    (tmp_path / "metrics.csv").write_text("\n".join(rows) + "\n")
    # at 600: iterations 101-600, all 0.5; sit: the odd ones, 0.8
    assert evaluate.disc_accuracy(tmp_path / "checkpoint.pt", 600) == {"walk": 0.5, "sit": pytest.approx(0.8)}
    # at 300: 1-300, (100 x 1.0 + 200 x 0.5) / 300 = 2/3; a kept checkpoint finds it two up
    kept = tmp_path / "kept" / "300" / "checkpoint.pt"
    assert evaluate.disc_accuracy(kept, 300)["walk"] == pytest.approx(2 / 3)
    assert evaluate.disc_accuracy(tmp_path / "elsewhere" / "policy.pt", 300) == {}


def test_reach_iteration_by_hand():
    # r = min(it / 200, 1) over 400 iterations: final (last 100) 1.0; the 10-iteration trailing
    # mean at it >= 10 is (it - 4.5) / 200, >= 0.9 from it = 184.5 on: 185
    it = np.arange(1, 401, dtype=float)
    assert figures.reach_iteration(np.stack([it, np.minimum(it / 200, 1)], 1)) == 185
    # one lucky early iteration at 5.0: its 10-iteration mean (5 + 0.675) / 10 = 0.57, not reached there
    curve = np.stack([it, np.minimum(it / 200, 1)], 1)
    curve[19, 1] = 5.0                                   # iteration 20
    assert figures.reach_iteration(curve) == 185
    with pytest.raises(figures.FigureError, match="needs 100"):
        figures.reach_iteration(curve[:50])


def test_fig6_draws_a_line_per_preset_and_prints_each_runs_reach(tmp_path):
    stand = {k: (lambda i: "0.02") for k in figures.STAND_TERMS}          # the 7 stand-up terms at 0.02
    stand["rew/alpha"] = lambda i: str(min(i / 20, 1.0))                  # rises until 20, then flat
    cols = {**stand, "rew/track_ang": lambda i: "0.5", "episode/stand_duration_max_s": lambda i: "4.0"}
    runs = []
    for name, preset, seed in (("a1", "standup_only", 1), ("a2", "standup_only", 2), ("p1", "paper", 1)):
        run = tmp_path / name
        run.mkdir()
        its = range(1, 201)
        keys = list(cols)
        (run / "metrics.csv").write_text("\n".join([",".join(["iteration", *keys])] + [
            ",".join([str(i)] + [cols[k](i) for k in keys]) for i in its]) + "\n")
        (run / "config.json").write_text(json.dumps({"preset": preset, "seed": seed}))
        runs.append(run)
    text = figures.fig6(runs, tmp_path / "fig6.png")
    # r_stand = 6 x 0.02 + min(i / 20, 1): final 1.12; 90 % = 1.008, so alpha's trailing mean
    # (i - 4.5) / 20 >= 0.888 from i = 22.3 on: 23
    assert [line.split()[-1] for line in text.splitlines()[1:4]] == ["23"] * 3
    assert (tmp_path / "fig6.png").stat().st_size > 0
    (runs[0] / "config.json").unlink()
    with pytest.raises(figures.FigureError, match="a1/config.json not found"):
        figures.fig6(runs, tmp_path / "fig6.png")


# ---- Fig. 5's view: the projection of the base's path, and its drawing
def test_pixels_put_the_target_at_the_centre_and_a_point_above_it_higher():
    """Side camera (yaw 0, pitch 0) 2.4 m from the target, 60 degrees vertical view, 320 x 240:
    a point 0.1 m above the target lies at ndc y = (0.1 / 2.4) / tan(30 deg) = 0.07217, pixel
    y = (1 - 0.07217) / 2 x 240 = 111.34; 0.1 m along +x at ndc x = 0.07217 / (320 / 240),
    pixel x = (1 + 0.05413) / 2 x 320 = 168.66."""
    import env_aow
    camera = {"target": [1.0, 2.0, 0.45], "distance": 2.4, "yaw": 0.0, "pitch": 0.0}
    px = env_aow.pixels(np.array([[1.0, 2.0, 0.45], [1.0, 2.0, 0.55], [1.1, 2.0, 0.45]]), camera, 320, 240)
    assert px[0] == pytest.approx([160.0, 120.0], abs=1e-4)      # Bullet: float32 matrices
    assert px[1] == pytest.approx([160.0, 111.34], abs=0.01)
    assert px[2] == pytest.approx([168.66, 120.0], abs=0.01)


def test_fig5_draws_the_path_up_to_each_frames_time(tmp_path):
    """2 policies x 2 black 20 x 10 frames at +0.0 and +0.2 s; a path along y = 7 from x = 1
    to 18 at 10 steps per s: at +0.0 s only its first point (a dot at x = 1), at +0.2 s the
    line to its third point, x = 18; the second row's second frame has the same line."""
    frames = [np.zeros((10, 20, 3), np.uint8)] * 2
    path = np.array([[1.0, 7.0], [9.0, 7.0], [18.0, 7.0]])
    out = figures.fig5([("a", frames, path, 10.0), ("b", frames, path, 10.0)], (0.0, 0.2), tmp_path / "f.png")
    from PIL import Image
    image = np.asarray(Image.open(out))
    assert image.shape == (20, 40, 3)                       # 2 rows of 2 frames
    assert tuple(image[7, 20 + 12]) == figures.RED          # frame 2, on the line at x = 12
    assert tuple(image[7, 12]) == (0, 0, 0)                 # frame 1: no line yet at x = 12
    assert tuple(image[10 + 7, 20 + 12]) == figures.RED     # row 2, frame 2


def test_sit_strip_of_the_shipped_policy_follows_its_base_down():
    """A short real run: the shipped policy's robot sits down at 5 s. Six frames; the path
    covers 1.5 s of 0.02 s steps (76 points); the camera is held on the base at the command,
    so the first point lies at the image's middle column (x = 160 of 320); the base ends
    lower than it began, so further down the image (larger y)."""
    strip = viewer.sit_strip(evaluate.SHIPPED, robots=1)
    assert strip is not None, "the shipped policy's robot 0 fell before sitting down"
    frames, px, rate, robot = strip
    assert len(frames) == 6 and frames[0].shape == (240, 320, 3) and robot == 0
    assert px.shape == (76, 2) and rate == pytest.approx(50.0)
    assert px[0, 0] == pytest.approx(160.0, abs=1e-3)
    assert px[-1, 1] > px[0, 1] + 20


def test_seeds_table_by_hand():
    """Two runs: walk errors 0.1 and 0.3 m/s (mean 0.2, worst the larger, 0.3, missed: *);
    duck 1.0 and 0.5 (mean 75 %, worst 50*); a force of 1234.4 N prints whole; run b has no
    sit-down: its cell is blank and the mean is a's. Targets met: a 2 (walk, duck), b 0."""
    a = {"walk": {"lin_vel_error_m_s": 0.1}, "duck": {"success_rate": 1.0},
         "sitdown": {"peak_front_wheel_force_N": 1234.4}}
    b = {"walk": {"lin_vel_error_m_s": 0.3}, "duck": {"success_rate": 0.5}}
    rows = {line.split(" | ")[0].lstrip("| "): line.strip("| ").split(" | ")[1:]
            for line in figures.seeds_table({"a": a, "b": b}).splitlines()[2:]}
    assert rows["walk: velocity error m/s (< 0.2)"] == ["0.1", "0.3*", "0.2", "0.3*"]
    assert rows["duck % (>= 90)"] == ["100", "50*", "75", "50*"]
    assert rows["sit-down front-wheel force N"] == ["1234", "", "1234", "1234"]
    assert rows["skill targets met"] == ["2 of 8", "0 of 8", "1", "0 of 8"]
    assert "stand-up % (>= 90)" not in rows                    # neither run has it


def test_seeds_names_a_run_without_an_eval_json(tmp_path, capsys):
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "eval.json").write_text(json.dumps({"walk": {"lin_vel_error_m_s": 0.1}}))
    assert evaluate.main(["seeds", "a", "--runs-dir", str(tmp_path)]) == 0
    assert "| 0.1 |" in capsys.readouterr().out
    assert evaluate.main(["seeds", "a", "b", "--runs-dir", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert str(tmp_path / "b" / "eval.json") in err and len(err.strip().splitlines()) == 1


def test_fig5_draws_a_sit_down_the_limits_end_past_them_and_says_so(tmp_path, monkeypatch):
    # every episode ends by the joint limits (sit_strip None); drawn again with them off
    import viewer as v
    calls, rows = [], []
    strip = ([np.zeros((10, 20, 3), np.uint8)] * len(v.STRIP_S), np.zeros((2, 2)), 50.0, 3)
    monkeypatch.setattr(v, "sit_strip", lambda path, past_limits=False: calls.append(past_limits) or
                        (strip if past_limits else None))
    monkeypatch.setattr(figures, "fig5", lambda r, times, out: rows.extend(r) or out)
    policy = tmp_path / "policy.pt"
    policy.write_bytes(b"")
    assert evaluate.main(["fig5", str(policy), "--out", str(tmp_path / "f.png")]) == 0
    assert calls == [False, True]
    assert rows[0][0] == f"{policy} (robot 3, past the joint-speed limits)"
