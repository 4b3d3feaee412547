"""Tests of env_aow.py: the batched wheeled-ANYmal world, phi, rewards, terminations.

Hand-computed values carry their arithmetic; independent references are motion_data's own
phi_of_frames (quaternion code written apart from env_aow.rot_matrix) and the URDF
geometry worked out by hand. Few robots, in-process worlds (num_workers=0) where possible.
"""
import math
import re
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import env_aow  # noqa: E402
from env_aow import AowEnv, EnvConfig, Q0  # noqa: E402
from motion_data import PHI_SLICES, phi_of_frames  # noqa: E402
import robustness  # noqa: E402

torch.set_num_threads(1)


def make(n=3, weights=(1.0, 1.0, 1.0), workers=0, **kw):
    return AowEnv(env_aow.env_config(num_envs=n, num_workers=workers, task_weights=weights, **kw))


def zeros(env):
    return torch.zeros(env.num_envs, env.num_actions)


def set_state(env, i, base_pos=None, base_quat=None, lin_vel=None, ang_vel=None, joint_pos=None,
              joint_vel=None):
    """Hand-set robot i of an in-process env (one world: local index = i) through Bullet, then
    let the world re-read it (World._read). base_pos is relative to the robot's origin."""
    (w,) = env.worlds
    p, b = w.p, w.bodies[i]
    pos, quat = p.getBasePositionAndOrientation(b)
    lin, ang = p.getBaseVelocity(b)
    p.resetBasePositionAndOrientation(b, pos if base_pos is None else w.origin[i] + base_pos,
                                      quat if base_quat is None else base_quat)
    p.resetBaseVelocity(b, lin if lin_vel is None else lin_vel, ang if ang_vel is None else ang_vel)
    q = w.q[i] if joint_pos is None else joint_pos
    qd = w.qd[i] if joint_vel is None else joint_vel
    p.resetJointStatesMultiDof(b, list(range(16)), [[v] for v in q], [[v] for v in qd])
    w._read([i], contacts=False)
    w.qd_prev[i] = w.qd[i]


def test_shapes_dtypes_and_reward_bookkeeping():
    env = make(n=3)
    obs = env.reset()
    assert obs.shape == (3, env.num_obs) == (3, 63) and obs.dtype == torch.float32
    assert (env.num_actions, env.num_styles, env.phi_dim, env.dt) == (16, 4, 50, 0.02)
    gen = torch.Generator().manual_seed(0)
    for _ in range(5):
        obs, rew, done, ex = env.step(0.3 * torch.randn(3, 16, generator=gen))
    assert obs.shape == (3, 63) and rew.shape == (3,) and done.dtype == torch.bool
    assert ex["phi"].shape == ex["phi_next"].shape == (3, 50) and ex["phi"].dtype == torch.float32
    assert ex["style"].dtype == torch.long and ex["time_outs"].dtype == torch.bool
    assert ex["task"].tolist() == [0, 1, 2]                        # weights 1:1:1 over 3 robots
    assert ex["style"].tolist() == [0, 1, 2]                       # walk, duck, stand
    # the weighted terms sum to the reward; a term is 0 wherever its mask is False
    total = torch.stack(list(ex["rew_terms"].values())).sum(0)
    torch.testing.assert_close(total, rew, atol=1e-6, rtol=1e-5)
    for name, value in ex["rew_terms"].items():
        assert (value[~ex["rew_masks"][name]] == 0).all(), name
    assert ex["rew_masks"]["lin_vel"].tolist() == [True, False, False]
    assert ex["rew_masks"]["duck"].tolist() == [False, True, False]
    assert ex["rew_masks"]["alpha"].tolist() == [False, False, True]
    # stand-up terms against Table II on the reported state: w * value * dt
    s = ex["state"]
    alpha, h = s["alpha"][2].item(), s["base_height"][2].item()
    assert ex["rew_terms"]["alpha"][2].item() == pytest.approx(2 * 0.02 * (math.pi / 2 - alpha) / (math.pi / 2), abs=1e-6)
    assert ex["rew_terms"]["height"][2].item() == pytest.approx(3 * 0.02 * h, rel=1e-5)
    assert ex["rew_terms"]["duck"][1].item() == pytest.approx(2 * 0.02 * math.exp(-0.8 * abs(s["goal_dx"][1].item())), rel=1e-5)
    assert all(torch.isfinite(v.float()).all() for v in s.values())
    env.close()


def test_named_tasks_styles_and_phases_match_the_names():
    assert [AowEnv.TASK_NAMES[i] for i in (env_aow.TASK_WALK, env_aow.TASK_DUCK, env_aow.TASK_STANDUP)] \
        == ["walk", "duck", "standup"] and env_aow.NUM_TASKS == len(AowEnv.TASK_NAMES)
    styles = (env_aow.STYLE_WALK, env_aow.STYLE_DUCK, env_aow.STYLE_STAND, env_aow.STYLE_SIT)
    assert [AowEnv.STYLE_NAMES[i] for i in styles] == ["walk", "duck", "stand", "sit"]
    assert env_aow.NUM_STYLES == len(AowEnv.STYLE_NAMES) == env_aow.STYLE_ONE_HOT.shape[1]
    # each task's own style carries the task's name, the stand-up's before the sit command
    assert [AowEnv.STYLE_NAMES[c] for c in env_aow.TASK_STYLE] == ["walk", "duck", "stand"]
    assert (env_aow.PHASE_WALK_PREFIX, env_aow.PHASE_BEFORE_STAND, env_aow.PHASE_STOOD,
            env_aow.PHASE_SIT) == (-1, 0, 1, 2)                       # the module doc's values


def test_world_step_runs_its_stages_in_legged_gyms_order():
    env = make(n=1, weights=(1, 0, 0))
    env.reset()
    (w,) = env.worlds
    calls = []
    for name in ("_apply_actions", "_pushes", "_physics", "_read", "_check_blowups", "_check_termination",
                 "_compute_reward", "_update_counters", "_outputs", "_reset_ended"):
        method = getattr(w, name)
        setattr(w, name, lambda *a, _m=method, _n=name: calls.append(_n) or _m(*a))
    env.step(zeros(env))
    assert calls == ["_apply_actions", "_pushes", "_physics", "_read", "_check_blowups", "_check_termination",
                     "_compute_reward", "_update_counters", "_outputs", "_reset_ended"]
    assert w.timing()["busy_s"] >= w.timing()["pd_s"] >= w.timing()["sim_s"] > 0    # nested timers
    env.close()


def test_phi_of_a_robot_held_still():
    env = make(n=1, weights=(1, 0, 0))
    env.reset()
    # nominal pose, wheels on the ground: base at 0.5396 + 0.1 (see robot/README.md)
    set_state(env, 0, base_pos=[0, 0, 0.6396], base_quat=[0, 0, 0, 1], lin_vel=[0, 0, 0],
              ang_vel=[0, 0, 0], joint_pos=Q0, joint_vel=np.zeros(16))
    p = env.step(zeros(env))[3]["phi"][0].numpy()                  # phi(s_t) of the set state
    S = PHI_SLICES
    np.testing.assert_allclose(p[S["lin_vel_b"]], 0, atol=1e-6)
    np.testing.assert_allclose(p[S["ang_vel_b"]], 0, atol=1e-6)
    np.testing.assert_allclose(p[S["gravity_b"]], [0, 0, -1], atol=1e-6)
    assert p[S["height"]][0] == pytest.approx(0.6396, abs=1e-6)
    np.testing.assert_allclose(p[S["leg_pos"]], env_aow.Q0_LEG, atol=1e-6)
    np.testing.assert_allclose(p[S["joint_vel"]], 0, atol=1e-6)
    # LF wheel by hand: HAA (0.3, 0.104, 0) + HFE offset (0.06, 0.084, 0)
    # + thigh R_y(0.4) (0, 0.1, -0.285) = (-0.285 sin .4, 0.1, -0.285 cos .4) = (-0.11098, 0.1, -0.26251)
    # + shank R_y(0.4 - 0.8) (0.088, 0.013, -0.338):
    #   x = 0.088 cos(-.4) - 0.338 sin(-.4) = 0.08105 + 0.13162 = 0.21267
    #   z = -0.088 sin(-.4) - 0.338 cos(-.4) = 0.03427 - 0.31132 = -0.27705
    # = (0.46169, 0.301, -0.53956); RF mirrors y, the hind legs mirror x
    lf = np.array([0.46169, 0.301, -0.53956])
    expected = np.concatenate([lf * [1, 1, 1], lf * [1, -1, 1], lf * [-1, 1, 1], lf * [-1, -1, 1]])
    np.testing.assert_allclose(p[S["wheel_pos_b"]], expected, atol=2e-4)
    env.close()


def test_phi_of_a_moving_yawed_robot():
    env = make(n=1, weights=(1, 0, 0))
    env.reset()
    # yaw 90 deg: base x = world y, base y = world -x. World v = (0.5, -0.2, 0.1) reads in the
    # base frame as (v . x_b, v . y_b, v . z_b) = (-0.2, -0.5, 0.1); w = (0, 0, 0.7) stays.
    c, s = math.cos(math.pi / 4), math.sin(math.pi / 4)            # quaternion of yaw 90 deg
    qd = np.zeros(16)
    qd[5] = 1.5                                                     # RF_HFE
    set_state(env, 0, base_pos=[0, 0, 0.7], base_quat=[0, 0, s, c], lin_vel=[0.5, -0.2, 0.1],
              ang_vel=[0, 0, 0.7], joint_vel=qd)
    p = env.step(zeros(env))[3]["phi"][0].numpy()
    S = PHI_SLICES
    np.testing.assert_allclose(p[S["lin_vel_b"]], [-0.2, -0.5, 0.1], atol=1e-5)
    np.testing.assert_allclose(p[S["ang_vel_b"]], [0, 0, 0.7], atol=1e-5)
    np.testing.assert_allclose(p[S["gravity_b"]], [0, 0, -1], atol=1e-6)
    assert p[S["joint_vel"]][5] == pytest.approx(1.5, abs=1e-5) and abs(p[S["joint_vel"]]).sum() == pytest.approx(1.5, abs=1e-4)
    env.close()


def test_geometry_alpha_and_gravity_of_a_pitched_base():
    # pitch +30 deg about y: x_b = (cos, 0, -sin) -> alpha = acos(-sin 30) = 120 deg (nose down),
    # gravity in the base frame R^T (0, 0, -1) = (sin 30, 0, -cos 30) = (0.5, 0, -0.866)
    th = math.radians(30)
    quat = np.array([[0, math.sin(th / 2), 0, math.cos(th / 2)]])
    rot = env_aow.rot_matrix(quat)
    assert env_aow.alpha_angle(rot)[0] == pytest.approx(math.radians(120))
    np.testing.assert_allclose(-rot[0, 2, :], [0.5, 0, -math.sqrt(3) / 2], atol=1e-12)
    # standing nose up (pitch -90 deg): alpha = 0
    quat = np.array([[0, -math.sin(math.pi / 4), 0, math.cos(math.pi / 4)]])
    assert env_aow.alpha_angle(env_aow.rot_matrix(quat))[0] == pytest.approx(0, abs=1e-6)


def term_values(**inputs):
    """Every REWARD_TERMS value (unweighted) of hand-made reward inputs: 1 robot unless given."""
    from types import SimpleNamespace
    x = SimpleNamespace(**{"tau": np.zeros((1, 16)), "q": Q0[None].copy(), "qd": np.zeros((1, 16)),
                           "qd_prev": np.zeros((1, 16)), "dt": 0.02, "cmd": np.zeros((1, 3)),
                           "lin_b": np.zeros((1, 3)), "ang_b": np.zeros((1, 3)), "ang_w": np.zeros((1, 3)),
                           "alpha": np.array([0.0]),
                           "height": np.array([0.5]), "front": np.array([0.0]), "standing": np.array([0.0]),
                           "table_c": np.array([False]), "goal_dx": np.array([0.0]), "sit_joints": slice(None),
                           **inputs})
    return {name: value(x) for name, (_, _, value) in env_aow.REWARD_TERMS.items()}


def test_reward_terms_against_the_tables():
    one = np.ones((2, 16))
    # command (1, 0, 0.5), base velocity (0.5, 0, 0), no yaw rate, goal 1.25 m ahead / behind
    p = term_values(tau=2 * one, qd=one, qd_prev=0 * one, cmd=np.array([[1.0, 0, 0.5]] * 2),
                    lin_b=np.array([[0.5, 0, 0]] * 2), ang_b=np.zeros((2, 3)), goal_dx=np.array([1.25, -1.25]),
                    q=np.tile(Q0, (2, 1)), alpha=np.zeros(2), height=np.zeros(2), front=np.zeros(2),
                    standing=np.zeros(2), table_c=np.zeros(2, bool))
    # Table I: ||tau||^2 = 16 * 2^2 = 64; ||qd||^2 = 16; qdd = (1 - 0) / 0.02 = 50 -> 16 * 2500
    assert (p["torque"][0], p["dof_vel"][0], p["dof_acc"][0]) == pytest.approx((64, 16, 40000))
    # |(1, 0) - (0.5, 0)|^2 / 0.25 = 1 -> e^-1; (0.5 - 0)^2 / 0.25 = 1 -> e^-1
    assert (p["lin_vel"][0], p["ang_vel"][0]) == pytest.approx((math.exp(-1), math.exp(-1)))
    # exp(-0.8 * 1.25) = e^-1, decaying with distance on both sides of the goal
    assert p["duck"] == pytest.approx([math.exp(-1)] * 2)
    # Table II at alpha = pi/4, height 0.5, f = 1, s = 0, q = q0 except LF_HAA = 0.3
    q = Q0[None].copy()
    q[0, 0] = 0.3
    qd = np.zeros((1, 16))
    qd[0, 3], qd[0, 7] = 2.0, 1.0                                   # front wheels
    st = term_values(alpha=np.array([math.pi / 4]), front=np.array([1.0]), q=q, qd=qd,
                     cmd=np.array([[0.5, 0, 0.2]]))
    assert st["alpha"][0] == pytest.approx(0.5)                     # (pi/2 - pi/4) / (pi/2)
    assert st["height"][0] == 0.5 and st["feet"][0] == 1.0
    assert st["wheels"][0] == 0.0                                   # (4 + 1) * (1 - f) = 0
    assert st["shoulder"][0] == pytest.approx(0.09)                 # 0.3^2
    assert st["stand_pose"][0] == pytest.approx(1.0)                # hind legs at q0
    assert term_values(ang_w=np.array([[0.3, 0.2, 1.5]]))["yaw_rate"][0] == pytest.approx(2.25)   # 1.5^2
    assert st["track_lin"][0] == 0.0 and st["track_ang"][0] == 0.0  # gated by s = 0
    st = term_values(standing=np.array([1.0]), q=q, qd=qd, cmd=np.array([[0.5, 0, 0.2]]),
                     lin_b=np.array([[0, 0, -0.25]]), ang_b=np.array([[0.1, 0, 0]]))
    assert st["wheels"][0] == pytest.approx(5.0)                    # 2^2 + 1^2, front wheels up
    # exp(-4 (0.5 - 0.25)^2) = exp(-0.25); exp(-4 (0.2 - 0.1)^2) = exp(-0.04)
    assert (st["track_lin"][0], st["track_ang"][0]) == pytest.approx((math.exp(-0.25), math.exp(-0.04)))
    sd = term_values(alpha=np.array([math.pi / 4]), front=np.array([1.0]), qd=np.ones((1, 16)))
    assert sd["un_stand"][0] == pytest.approx(1.5)                  # max(0.5 * 3, 0)
    assert sd["sit_down"][0] == pytest.approx(0.5)                  # (pi/4) / (pi/2)
    assert sd["sit_dof_vel"][0] == pytest.approx(16)
    assert sd["sit_dof_pos"][0] == pytest.approx(0.5)               # exp(0) * 0.5
    # the legs-only form of r_dof_vel: 12 of the 16 unit speeds
    assert term_values(qd=np.ones((1, 16)), sit_joints=env_aow.LEG_JOINTS)["sit_dof_vel"][0] == 12


def test_joint_velocity_termination():
    for on in (True, False):
        env = make(n=2, weights=(1, 0, 0), joint_vel_termination=on, leg_vel_limit=5.0)
        env.reset()
        qd = np.zeros(16)
        qd[2] = 40.0                                                # LF_KFE far beyond 5 rad/s
        set_state(env, 0, joint_vel=qd)
        _, _, done, ex = env.step(zeros(env))
        assert done.tolist() == [on, False] and not ex["time_outs"].any()
        # logged as episode/too_fast: robot 0's episode alone ends, by the limit when it is on
        assert ex["episode"].get("too_fast", np.zeros(0)).tolist() == ([1.0] if on else [])
        env.close()


def test_joint_velocity_termination_after_steps_in_a_row():
    # vel_limit_steps 2: one step beyond the limit is forgiven, a step back under it starts the
    # count again, two steps in a row end the episode (robot 1 stays at rest throughout)
    env = make(n=2, weights=(1, 0, 0), leg_vel_limit=5.0, vel_limit_steps=2)
    env.reset()
    fast, still = np.zeros(16), np.zeros(16)
    fast[2] = 40.0                                                  # LF_KFE far beyond 5 rad/s
    for qd, ends in ((fast, False), (still, False), (fast, False), (fast, True)):
        # the still step from rest at the default pose (base at rest too), where the PD holds it
        rest = dict(joint_pos=Q0, lin_vel=[0, 0, 0], ang_vel=[0, 0, 0]) if qd is still else {}
        set_state(env, 0, joint_vel=qd, **rest)
        _, _, done, ex = env.step(zeros(env))
        assert done.tolist() == [ends, False]
    assert ex["episode"]["too_fast"].tolist() == [1.0]
    env.close()
    with pytest.raises(ValueError, match="vel_limit_steps"):
        make(n=1, weights=(1, 0, 0), vel_limit_steps=0)


def test_hop_termination_ends_a_stand_up_whose_hind_wheels_both_leave_the_ground():
    # robot 0 (stand-up) lifted 0.2 m: one step later (a fall of g dt^2 / 2 = 9.81 * 0.02^2 / 2
    # = 2 mm, the unloaded legs sagging a little) its wheels hang 0.15-0.2 m above the plane,
    # > 0.05 -> a hop; robot 1 (stand-up) rests on its wheels (gap ~0); with hop_limit_m 0
    # (off) the lifted robot goes on
    for limit, ends in ((0.05, True), (0.0, False)):
        env = make(n=2, weights=(0, 0, 1), hop_limit_m=limit)
        env.reset()
        for _ in range(10):                                         # settle on the wheels
            env.step(zeros(env))
        (w,) = env.worlds
        assert abs(w.hind_lift()[1]) < 0.01
        set_state(env, 0, base_pos=np.array([0.0, 0.0, 0.2]) + w.pos[0] - w.origin[0])
        _, _, done, _ = env.step(zeros(env))
        assert done.tolist() == [ends, False]
        if not ends:                                                # (an ended robot is reset)
            assert 0.15 < w.hind_lift()[0] < 0.2
        env.close()


def test_duck_table_is_hit_by_a_robot_driving_upright():
    for clearance, hits in ((0.62, True), (1.5, False)):
        env = make(n=1, weights=(0, 1, 0), table_clearance=clearance)
        env.reset()
        a = zeros(env)
        a[:, env_aow.WHEEL_JOINTS] = 1.0                            # 10 rad/s: 1 m/s forward
        touched, goal0 = False, None
        for _ in range(150):                                        # 3 s: 3 m, past the table
            _, _, done, ex = env.step(a)
            goal0 = ex["state"]["goal_dx"][0].item() if goal0 is None else goal0
            if ex["state"]["table_contact"][0]:
                touched = True
                assert done[0] and not ex["time_outs"][0]           # touching ends the episode
                break
        assert goal0 > 2.0                                          # the goal lies behind the table
        assert touched == hits
        env.close()


def test_table_contact_term_without_termination():
    # table_terminates off: the upright robot keeps touching; the `table` term is w * 1 * dt then
    env = AowEnv(env_aow.env_config(num_envs=1, num_workers=0, task_weights=(0, 1, 0), table_terminates=False,
                           rewards={"table": -3.0}))
    env.reset()
    a = zeros(env)
    a[:, env_aow.WHEEL_JOINTS] = 1.0                                # 1 m/s into the table
    touching, terms = [], []
    for _ in range(80):          # 1.6 s: at the table edge from ~1 s on; later it is pushed over
        _, _, done, ex = env.step(a)
        assert not done[0]
        touching.append(bool(ex["state"]["table_contact"][0]))
        terms.append(ex["rew_terms"]["table"][0].item())
    assert sum(touching) > 20 and not touching[0]                   # pressed against the edge
    # -3 * 0.02 = -0.06 on every touching step, 0 on the others
    assert terms == pytest.approx([-0.06 if c else 0.0 for c in touching], abs=1e-7)
    env.close()


def test_standing_means_on_the_hind_wheels_only():
    env = make(n=1, weights=(0, 0, 1))
    env.reset()
    (w,) = env.worlds
    # base x axis straight up: a -90 deg turn about y, quaternion (0, -sin 45, 0, cos 45)
    w.quat[0] = [0.0, -math.sqrt(0.5), 0.0, math.sqrt(0.5)]
    # ground columns: 0 base, 1 + joint index for that joint's child link
    lh_wheel, rh_wheel, lh_thigh, lf_wheel = 1 + 11, 1 + 15, 1 + 9, 1 + 3
    for touching, standing in (([lh_wheel, rh_wheel], True),               # on the hind wheels
                               ([lh_wheel, rh_wheel, lh_thigh], False),    # kneeling on a thigh
                               ([lh_wheel, rh_wheel, lf_wheel], False)):   # a front wheel down (f)
        w.ground[0] = False
        w.ground[0, touching] = True
        w._derive_state()
        assert w.alpha[0] == pytest.approx(0.0, abs=1e-6)
        assert bool(w.standing[0]) == standing, touching
    env.close()


def test_sit_buffer_gives_zero_task_reward_and_switches_the_style():
    env = make(n=1, weights=(0, 0, 1), sit_time_s=(0.2, 0.2), sit_buffer_s=0.3, episode_s=2.0)
    env.reset()
    log = [env.step(zeros(env))[1:] for _ in range(30)]
    style = [ex["style"][0].item() for _, _, ex in log]
    switched = [ex["style_switched"][0].item() for _, _, ex in log]
    rew = [r[0].item() for r, _, _ in log]
    # sit command at step 0.2 / 0.02 = 10: transition k = 10 is the first under the sit
    # selector, from a state reached standing: the switch step
    assert style[:10] == [2] * 10 and style[10:] == [3] * 20
    assert switched == [False] * 10 + [True] + [False] * 19
    assert all(r != 0 for r in rew[:10])
    assert rew[10:25] == [0.0] * 15                                 # 0.3 s / 0.02 s = 15 steps
    assert all(not m.any() for _, _, ex in log[10:25] for m in ex["rew_masks"].values())
    assert rew[25] != 0 and log[25][2]["rew_masks"]["sit_down"][0]
    assert [ex["state"]["phase"][0].item() for _, _, ex in log][10:] == [2] * 20
    assert not any(d[0] for _, d, _ in log)
    env.close()


def test_sit_buffer_set_between_iterations_and_settings_that_cannot_change():
    env = make(n=1, weights=(0, 0, 1), sit_time_s=(0.2, 0.2), sit_buffer_s=0.3, episode_s=2.0)
    # the sit command at step 10; zero task reward for 0.3 / 0.02 = 15 steps, then (a
    # schedule's change, from the next reset on) for 0.1 / 0.02 = 5
    for buffer_s, zero_steps in ((0.3, 15), (0.1, 5)):
        env.configure({"tasks.sit_buffer_s": buffer_s})
        env.reset()
        rew = [env.step(zeros(env))[1][0].item() for _ in range(30)]
        assert rew[10:10 + zero_steps] == [0.0] * zero_steps and rew[10 + zero_steps] != 0, buffer_s
    with pytest.raises(ValueError, match="buffer >= episode_s"):              # 0.2 + 1.9 >= 2.0
        env.configure({"tasks.sit_buffer_s": 1.9})
    with pytest.raises(ValueError, match=r"\['control.kp'\] cannot change mid-run"):
        env.configure({"control.kp": 10.0})
    assert env.cfg.tasks.sit_buffer_s == 0.1 and env.cfg.control.kp == 80.0                 # refused: nothing changed
    env.close()
    with pytest.raises(ValueError, match=re.escape("env.tasks.sit_buffer_s=-0.5: must be a number >= 0")):
        make(n=1, weights=(0, 0, 1), sit_buffer_s=-0.5)


def test_time_outs_and_phi_next_before_the_reset():
    env = make(n=2, weights=(1, 0, 0), episode_s=0.2)              # 10 steps
    env.reset()
    for t in range(10):
        _, _, done, ex = env.step(zeros(env))
        assert done.tolist() == [t == 9] * 2 and ex["time_outs"].tolist() == [t == 9] * 2
    assert ex["episode"]["length_s"].tolist() == pytest.approx([0.2, 0.2])
    assert ex["episode"]["fell"].tolist() == [0.0, 0.0]
    # phi_next is the last state of the old episode (state is taken before the reset too) ...
    np.testing.assert_allclose(ex["phi_next"][:, 6].numpy(), ex["state"]["base_height"].numpy(), atol=1e-6)
    last = ex["phi_next"].clone()
    # ... and differs from phi of the first state of the new episode
    first = env.step(zeros(env))[3]["phi"]
    assert (last - first).abs().max() > 1e-3
    env.close()


def test_blowup_is_reset_and_counted():
    env = make(n=2, weights=(1, 0, 0))
    env.reset()
    for bad in ([1e5, 0, 0], [np.nan, 0, 0]):                      # absurd, then not a number
        set_state(env, 0, lin_vel=bad)
        obs, rew, done, ex = env.step(zeros(env))
        assert ex["blowups"] == 1 and done.tolist() == [True, False] and not ex["time_outs"][0]
        assert torch.isfinite(obs).all() and torch.isfinite(rew).all() and torch.isfinite(ex["phi_next"]).all()
        obs, rew, done, ex = env.step(zeros(env))                   # and the world goes on
        # a fresh start: 0.64 m nominal, +-0.06 from the +-0.1 rad joint noise of the reset
        assert ex["blowups"] == 0 and not done.any() and ex["phi"][0, 6] == pytest.approx(0.64, abs=0.06)
    env.close()


def outputs_finite(obs, rew, ex):
    arrays = [obs, rew, ex["phi"], ex["phi_next"], *ex["state"].values(), *ex["rew_terms"].values()]
    return all(torch.isfinite(x.float()).all() for x in arrays)


@pytest.mark.parametrize("inject", ["action", "base_velocity"])
def test_a_nan_is_one_blowup_and_leaves_no_trace(inject):
    # a NaN in Bullet stays in a wheel's velocity motor through resets (its torque reads NaN,
    # the wheel no longer tracks): the robot must come back in a new body
    env = make(n=3, actuator_model=True)                           # robot 0 walks; drive state too
    env.reset()
    (w,) = env.worlds
    first = zeros(env)
    if inject == "action":
        first[0, [2, 3]] = torch.tensor([math.nan, math.inf])      # LF knee, LF wheel
    else:
        w.p.resetBaseVelocity(w.bodies[0], [math.nan, 0, 0], [0, 0, 0])
    drive = zeros(env)
    drive[:, env_aow.WHEEL_JOINTS] = 1.0                           # 10 rad/s
    blowups, nonfinite = [], []
    for t in range(50):
        obs, rew, done, ex = env.step(first if t == 0 else drive if t >= 30 else zeros(env))
        assert outputs_finite(obs, rew, ex), t
        blowups.append(ex["blowups"])
        nonfinite.append(ex["nonfinite_actions"])
        if t == 0:
            assert done.tolist() == [True, False, False] and not ex["time_outs"][0]
            assert rew[0] == 0 and ex["style_switched"][0]
    assert blowups == [1] + [0] * 49
    assert nonfinite == [int(inject == "action")] + [0] * 49
    # back to normal: robot 0's wheels track 10 rad/s like the others', nothing NaN inside
    np.testing.assert_allclose(w.qd[:, env_aow.WHEEL_JOINTS], 10.0, atol=0.5)
    for name in ("tau", "drive_tau", "drive_hist", "last_a", "qd_prev", "q", "lin_w", "phi"):
        assert np.isfinite(getattr(w, name)).all(), name
    env.close()


def test_full_wheel_speed_is_no_blowup():
    # action 10 = clip_actions: 10 x wheel_vel_scale 10 = 100 rad/s, Bullet's joint speed cap
    env = make(n=3, joint_vel_termination=False)
    env.reset()
    (w,) = env.worlds
    a = zeros(env)
    a[:, env_aow.WHEEL_JOINTS] = 10.0
    fastest = 0.0
    for _ in range(50):
        obs, rew, done, ex = env.step(a)
        assert ex["blowups"] == 0 and outputs_finite(obs, rew, ex)
        fastest = max(fastest, np.abs(w.qd[:, env_aow.WHEEL_JOINTS]).max())
    assert 95 < fastest <= 100.5                                    # at the cap, which is legal
    env.close()


def test_frames_match_phi_through_motion_data():
    env = make(n=3)
    env.reset()
    for _ in range(5):
        env.step(0.2 * torch.ones(3, 16))
    f = env.frames()
    assert f.shape == (3, 57)
    phi_next_step = env.step(zeros(env))[3]["phi"].numpy()          # phi(s_t) of the same state
    np.testing.assert_allclose(phi_of_frames(f), phi_next_step, atol=1e-5)
    env.close()


def test_reference_state_init_and_render():
    env = make(n=2, weights=(0, 0, 1))
    frame = np.zeros(57)
    frame[2], frame[6] = 0.7, 1.0                                   # z, quaternion w
    frame[7:23] = Q0
    frame[7 + 9], frame[7 + 13] = -0.9, -0.9                        # hind HFE bent further
    env.set_init_frames(2, frame[None], prob=1.0)
    env.reset()
    np.testing.assert_allclose(env.frames()[:, 7:23], np.tile(Q0 + np.eye(16)[9] * -0.5 + np.eye(16)[13] * -0.5, (2, 1)), atol=1e-6)
    images = env.render([1, 0], width=64, height=48)
    assert len(images) == 2 and images[0].shape == (48, 64, 3) and images[0].dtype == np.uint8
    assert images[0].std() > 1.0                                    # not a blank frame
    with pytest.raises(ValueError):
        env.set_init_frames(2, np.zeros((3, 50)), 0.5)
    env.close()


def test_determinism_and_worker_independence():
    def run(workers, seed):
        env = make(n=4, workers=workers, seed=seed, robots_per_world=2)
        env.reset()
        gen = torch.Generator().manual_seed(1)
        for _ in range(15):
            obs = env.step(0.5 * torch.randn(4, 16, generator=gen))[0]
        env.close()
        return obs
    a, b = run(1, 3), run(1, 3)
    assert torch.equal(a, b)
    assert torch.equal(a, run(0, 3))                                # worlds seed themselves
    assert not torch.equal(a, run(1, 4))


def test_worker_results_are_joined_back_in_robot_order():
    # 7 robots, <= 2 per world: 4 worlds, robot i in world i % 4; 2 workers hold worlds {0, 2}
    # and {1, 3} and send one joined result each. In-process and in workers: the same arrays.
    def run(workers):
        env = make(n=7, workers=workers, robots_per_world=2, episode_s=0.1,    # 5-step episodes
                   sit_time_s=(0.04, 0.04), sit_buffer_s=0.02)
        out = [env.reset()]
        gen = torch.Generator().manual_seed(1)
        for _ in range(8):
            obs, rew, done, ex = env.step(0.5 * torch.randn(7, 16, generator=gen))
            out += [obs, rew, done, ex["phi_next"], ex["rew_terms"]["torque"], ex["task"],
                    torch.sort(ex["episode"].get("length_s", torch.zeros(0))).values, torch.tensor(ex["blowups"])]
        frames = env.frames()
        env.close()
        return out, frames
    (a, fa), (b, fb) = run(0), run(2)
    assert len(a) == len(b) and all(torch.equal(x, y) for x, y in zip(a, b))
    np.testing.assert_array_equal(fa, fb)
    assert a[6].tolist() == np.repeat([0, 1, 2], env_aow.task_counts(7, (1, 1, 1))).tolist()
    assert sum(len(x) for x in a[7::8]) >= 7                         # every robot ended an episode


def test_clear_errors():
    with pytest.raises(ValueError, match="task_weights"):
        make(n=3, weights=(1, 1))
    with pytest.raises(ValueError, match="task_weights"):
        make(n=3, weights=(0, 0, 0))
    with pytest.raises(ValueError, match="num_envs"):
        make(n=2, weights=(1, 1, 1))
    with pytest.raises(FileNotFoundError, match="nowhere.urdf"):
        env_aow.check_urdf(Path("/nowhere.urdf"))


def test_malformed_urdf_is_named(tmp_path):
    bad = tmp_path / "broken.urdf"
    bad.write_text("<robot name='x'><link name='a'>")
    with pytest.raises(RuntimeError, match="broken.urdf"):
        env_aow.check_urdf(bad)


def test_task_counts_follow_the_weights():
    # 7 robots, [1, 1, 5]: 7 / 7 * (1, 1, 5) = (1, 1, 5) exactly
    assert env_aow.task_counts(7, (1, 1, 5)).tolist() == [1, 1, 5]
    # 64 robots: 64 / 7 = 9.14 -> (9.14, 9.14, 45.71) -> floors (9, 9, 45); the one robot
    # left goes to the largest remainder (0.71)
    assert env_aow.task_counts(64, (1, 1, 5)).tolist() == [9, 9, 46]
    # 3 robots, [1, 1, 10]: floors (0, 0, 2) + remainder -> (0, 0, 3), then one each: (1, 1, 1)
    assert env_aow.task_counts(3, (1, 1, 10)).tolist() == [1, 1, 1]
    assert env_aow.task_counts(5, (0, 1, 0)).tolist() == [0, 5, 0]


def test_robot_stands_at_its_nominal_height():
    env = make(n=1, weights=(1, 0, 0))
    env.reset()
    for _ in range(50):                                             # 1 s of zero actions
        _, _, done, ex = env.step(zeros(env))
    assert not done.any()
    # settled under kp 80 the base sags from 0.640 (geometry) to about 0.607 (measured)
    assert 0.58 < ex["state"]["base_height"][0].item() < 0.63
    assert ex["state"]["alpha"][0].item() == pytest.approx(math.pi / 2, abs=0.05)
    env.close()


def test_walk_prefix_switches_from_walk_to_the_task_style():
    env = make(n=1, weights=(0, 1, 0), walk_prefix_s=(0.1, 0.1))     # 0.1 / 0.02 = 5 steps
    env.reset()
    log = [env.step(zeros(env))[3] for _ in range(8)]
    assert [ex["style"][0].item() for ex in log] == [0] * 5 + [1] * 3
    assert [ex["style_switched"][0].item() for ex in log] == [False] * 5 + [True] + [False] * 2
    # the 5th step (index 4) is the prefix's last: s_t walks, s_t+1 is under the duck selector
    assert [ex["prefix_ends"][0].item() for ex in log] == [False] * 4 + [True] + [False] * 3
    assert [ex["rew_masks"]["lin_vel"][0].item() for ex in log] == [True] * 5 + [False] * 3
    assert [ex["rew_masks"]["duck"][0].item() for ex in log] == [False] * 5 + [True] * 3
    assert [ex["state"]["phase"][0].item() for ex in log] == [-1] * 5 + [0] * 3
    # walking prefix: the forward command (0.5, 0, 0), x 2 in the observation
    np.testing.assert_allclose(log[0]["state"]["command"][0].numpy(), [0.5, 0, 0])
    env.close()


def test_walk_prefix_prob_gives_the_rest_their_command_at_the_first_step():
    # prefix 0.1 s = 5 steps; at share 0 no stand-up robot walks, at 1 every one, at 0.5
    # about half of 64 (binomial sd 4: 32 +- 16 is 4 sd wide); the duck's share is its own
    walking = {}
    for prob in (0.0, 0.5, 1.0):
        env = make(n=64, weights=(0, 0, 1), walk_prefix_s=(0.1, 0.1), walk_prefix_prob=(1.0, prob))
        env.reset()
        ex = env.step(zeros(env))[3]
        walking[prob] = int((ex["state"]["phase"] == -1).sum())      # PHASE_WALK_PREFIX
        env.close()
    assert walking[0.0] == 0 and walking[1.0] == 64 and 16 <= walking[0.5] <= 48
    env = make(n=8, weights=(0, 1, 0), walk_prefix_s=(0.1, 0.1), walk_prefix_prob=(1.0, 0.0))
    env.reset()
    assert (env.step(zeros(env))[3]["style"] == 0).all()            # every duck robot walks first
    env.close()
    env = make(n=8, weights=(0, 1, 1), walk_prefix_s=(0.1, 0.1), walk_prefix_prob=0.0)   # one number: both
    env.reset()
    assert (env.step(zeros(env))[3]["state"]["phase"] != -1).all()
    env.close()
    for bad in ((1.5, 1.0), (1.0, 1.0, 1.0), "half"):
        with pytest.raises(ValueError, match="walk_prefix_prob"):
            make(n=3, walk_prefix_prob=bad)


def test_walk_prefix_share_set_between_iterations_takes_effect_at_the_next_reset():
    # all 8 stand-up robots walk the 5-step prefix at share 1; once a schedule sets the
    # stand-up's share to 0, none of the episodes that start after it does
    env = make(n=8, weights=(0, 0, 1), walk_prefix_s=(0.1, 0.1))
    for shares, walking in (((1.0, 1.0), 8), ((1.0, 0.0), 0)):
        env.configure({"tasks.walk_prefix_prob": shares})
        env.reset()
        assert int((env.step(zeros(env))[3]["state"]["phase"] == -1).sum()) == walking, shares
    env.close()


def test_duck_command_until_the_goal_and_its_tracking_terms():
    for vx in (0.0, 0.5):                                   # 0: the paper's duck, no command
        env = make(n=1, weights=(0, 1, 0), duck_cmd_vx=vx)
        obs = env.reset()
        assert obs[0, 9].item() == pytest.approx(2 * vx)     # command column 9, scale 2
        ex = env.step(zeros(env))[3]
        np.testing.assert_allclose(ex["state"]["command"][0].numpy(), [vx, 0, 0])
        assert ex["rew_masks"]["lin_vel"][0].item() == (vx > 0) and ex["rew_masks"]["duck"][0].item()
        if vx > 0:       # Table I: 1.5 dt exp(-||(0.5, 0) - v_xy||^2 / 0.25), v in the base frame
            v = env.worlds[0].lin_b[0, :2]
            assert ex["rew_terms"]["lin_vel"][0].item() == pytest.approx(
                1.5 * 0.02 * math.exp(-((0.5 - v[0]) ** 2 + v[1] ** 2) / 0.25), rel=1e-5)
            # past the goal the command is 0
            goal = ex["state"]["goal_dx"][0].item()
            set_state(env, 0, base_pos=[goal + 0.5, 0, 0.65])
            ex = env.step(zeros(env))[3]
            np.testing.assert_allclose(ex["state"]["command"][0].numpy(), [0, 0, 0])
        env.close()


def knee_moves(**kw):
    """The four knees' travel (rad) 0.02 s after a 0.5 rad step command, robot 0 walking. (4,)"""
    env = make(n=1, weights=(1, 0, 0), reset_joint_noise=0.0, **kw)
    env.reset()
    a = zeros(env)
    a[0, [2, 6, 10, 14]] = 1.0                                  # knees: a 0.5 rad step
    q = env.step(a)[3]["phi_next"][0, 10:22].numpy()          # leg joints after 0.02 s
    env.close()
    return np.abs(q - env_aow.Q0_LEG)[[2, 5, 8, 11]]


def test_actuator_model_slows_the_knee_response():
    ideal, drive = knee_moves(actuator_model=False), knee_moves(actuator_model=True)
    # the drive model delays the command 1 physics step and lags it (0.01 s): of a constant
    # command only 0, 1/3, 5/9, 19/27 have arrived after 1..4 steps, so the knees move less
    assert (drive < 0.8 * ideal).all(), (drive, ideal)
    assert (ideal > 0.03).all()                                     # and they do move at all


def test_drive_latency_delays_the_target_and_its_pd_uses_fresh_measurements():
    # no lag (tau 0) and a latency of 4 physics steps = one policy step: the legs' drive is then
    # the ideal PD on the previous step's target (action 0 at the first); the wheels are not
    # delayed. A delay inside the loop (of the torque, from q and qd 20 ms old) would not match
    rng = np.random.default_rng(0)
    acts = [torch.tensor(rng.uniform(-1, 1, (1, 16)), dtype=torch.float32) for _ in range(6)]
    legs = torch.from_numpy(env_aow.LEG_JOINTS)
    fed = []
    for k, a in enumerate(acts):
        previous = acts[k - 1] if k else torch.zeros(1, 16)
        ideal = a.clone()
        ideal[:, legs] = previous[:, legs]
        fed.append(ideal)
    phis = []
    for model, actions in ((True, acts), (False, fed)):
        env = make(n=1, weights=(1, 0, 0), actuator_model=model, actuator_tau_s=0.0,
                   actuator_latency_steps=4, reset_joint_noise=0.0, reset_vel_noise=0.0)
        env.reset()
        phis.append(np.stack([env.step(a)[3]["phi_next"][0].numpy() for a in actions]))
        env.close()
    np.testing.assert_allclose(phis[0], phis[1], atol=1e-6)
    assert np.abs(phis[1][-1] - phis[1][0]).max() > 0.05             # and the robot did move


def test_torque_speed_curve_by_hand_and_on_the_knees():
    # Isaac Lab's ANYdrive 3 numbers: 120 Nm saturation, 80 Nm limit, 7.5 rad/s. In the
    # direction of motion the drive has 120 (1 - qd / 7.5), from 0 to 80: at 5 rad/s 120 / 3 =
    # 40; at 2.5 rad/s 120 * 2/3 = 80, the limit; at 7.5 and beyond 0 (it does not brake).
    # The lower bound 120 (-1 - qd / 7.5), from -80 to 0, is its mirror: turning at -5 rad/s the
    # drive has 120 * (-1/3) = -40 in the direction of motion, against it the full -80 at +5 rad/s
    tau = np.array([100.0, -100.0, 80.0, 80.0, -80.0, 50.0, 50.0, -30.0, -80.0])
    qd = np.array([0.0, 0.0, 2.5, 5.0, 5.0, 7.5, 10.0, 10.0, -5.0])
    np.testing.assert_allclose(robustness.torque_speed_clip(tau, qd, 120.0, 7.5, 80.0),
                               [80.0, -80.0, 80.0, 40.0, -80.0, 0.0, 0.0, -30.0, -40.0])
    fastest = {}
    for saturation in (0.0, 120.0):             # 0: the drive stand-in without the curve
        env = make(n=1, weights=(1, 0, 0), actuator_model=True, actuator_saturation_nm=saturation,
                   reset_joint_noise=0.0)
        env.reset()
        a = zeros(env)
        a[0, [2, 6, 10, 14]] = -3.0                                 # knees: a 1.5 rad step
        env.step(a)
        (w,) = env.worlds
        fastest[saturation] = np.abs(w.qd[0, env_aow.LEG_JOINTS][[2, 5, 8, 11]]).max()
        env.close()
    # without the curve the knees reach 18.2 rad/s within 0.02 s, with it 10.5 (Bullet's 5 ms
    # steps overshoot the 7.5 rad/s where the torque runs out)
    assert fastest[0.0] > 12.0 and fastest[120.0] < 0.7 * fastest[0.0], fastest
    with pytest.raises(ValueError, match="actuator_saturation_nm"):
        make(n=1, weights=(1, 0, 0), actuator_saturation_nm=-1.0)


def test_drive_share_draws_the_drive_model_per_episode():
    ideal, drive = knee_moves(actuator_model=False), knee_moves(actuator_model=True)
    np.testing.assert_array_equal(knee_moves(actuator_model=True, drive_share=0.0), ideal)   # no episode
    np.testing.assert_array_equal(knee_moves(actuator_model=True, drive_share=1.0), drive)   # every one
    env = make(n=32, weights=(1, 0, 0), actuator_model=True, drive_share=0.0)
    env.configure({"control.drive_share": 0.5})                             # a schedule's ramp halfway
    env.reset()
    (w,) = env.worlds
    assert 0.2 < w.drive_on.mean() < 0.8, w.drive_on.mean()         # 32 draws at p = 0.5: sd 0.09
    env.close()
    with pytest.raises(ValueError, match=re.escape("env.control.drive_share=1.5: must be a number in [0, 1]")):
        make(n=1, weights=(1, 0, 0), drive_share=1.5)


def test_front_wheel_force_carries_its_share_of_the_weight():
    env = make(n=1, weights=(1, 0, 0), reset_joint_noise=0.0, reset_vel_noise=0.0)
    env.reset()
    for _ in range(50):                                      # 1 s standing still on four wheels
        ex = env.step(zeros(env))[3]
    (w,) = env.worlds
    mass = sum(w.p.getDynamicsInfo(w.bodies[0], link)[0] for link in range(-1, 16))
    force = float(ex["state"]["front_force"][0])
    # at rest the four wheels carry m g; the front pair between 30 and 70 % of it
    assert 0.3 * mass * 9.81 < force < 0.7 * mass * 9.81, (force, mass)
    env.close()


def test_skid_steering_turns_the_robot_with_its_legs_held():
    # the wheels alone can turn it: left pair -20 rad/s (2 m/s at the rim), right pair +20, the
    # legs at the default pose. Without slip that is 2 / 0.3 m half-track = 6.7 rad/s; the long
    # wheelbase makes the wheels slide sideways, and Bullet turns it at ~0.45 rad/s in place
    env = make(n=1, weights=(1, 0, 0), reset_joint_noise=0.0, reset_vel_noise=0.0)
    env.reset()
    (w,) = env.worlds
    start = w.pos[0, :2].copy()
    a = zeros(env)
    a[:, [3, 11]], a[:, [7, 15]] = -2.0, 2.0                     # LF, LH back; RF, RH forward
    yaw = []
    for _ in range(100):                                         # 2 s; the last second measured
        env.step(a)
        yaw.append(w.ang_b[0, 2])
    assert 0.3 < np.mean(yaw[50:]) < 6.7                         # counter-clockwise, slipping
    assert np.linalg.norm(w.pos[0, :2] - start) < 0.05           # in place
    env.close()


@pytest.mark.slow
def test_wheels_at_10_rad_s_roll_the_base_at_omega_r_once_the_start_up_sway_dies():
    # all four wheels at 10 rad/s (action 1 x wheel_vel_scale 10), legs held at q0: a sphere of
    # r = 0.1 m rolling without slip carries the base at 10 x 0.1 = 1.0 m/s. The start excites
    # a slow pitch sway of the legs (PD kd 2; measured ~0.4 Hz, LF HFE swinging 0.8 rad
    # peak-to-peak in the first 2 s, 0.01 rad by 12-14 s), inside which the base runs up to 20 %
    # ahead of or behind the wheels: only a window after it has died measures omega r.
    env = make(n=1, weights=(1, 0, 0), reset_joint_noise=0.0, reset_vel_noise=0.0, episode_s=20.0)
    env.reset()
    (w,) = env.worlds
    a = zeros(env)
    a[:, env_aow.WHEEL_JOINTS] = 1.0
    xy, hfe = [], []
    for _ in range(700):                                         # 14 s at 50 Hz
        env.step(a)
        xy.append(w.pos[0, :2].copy())
        hfe.append(w.q[0, 1])
    speed = np.linalg.norm(xy[-1] - xy[-101]) / (100 * env.dt)   # the last 2 s
    assert speed == pytest.approx(1.0, abs=0.02)
    assert np.ptp(hfe[:100]) > 10 * np.ptp(hfe[-100:])            # the sway was there, and died
    env.close()


def test_opposite_wheel_speeds_bend_the_held_legs_instead_of_turning_the_robot():
    # why a slow turn on the wheels is hard here (the skid above takes 20 rad/s for ~0.45 rad/s):
    # left pair -3 rad/s, right pair +3 (0.3 m/s at the rim), the legs at the default targets
    # (HFE 0.4 rad front). The wheels' sideways friction resists the turn more than the leg PD
    # (80 Nm/rad) holds the legs, so the hips give way:
    # measured, LF HFE at ~1.25 rad, the base sagging to ~0.24 m, the yaw rate ~0.1 rad/s
    env = make(n=1, weights=(1, 0, 0), reset_joint_noise=0.0, reset_vel_noise=0.0)
    env.reset()
    (w,) = env.worlds
    a = zeros(env)
    a[:, [3, 11]], a[:, [7, 15]] = -0.3, 0.3                     # LF, LH back; RF, RH forward
    yaw, lf_hfe = [], []
    for _ in range(150):                                         # 3 s; the last 2 s measured
        env.step(a)
        yaw.append(w.ang_b[0, 2])
        lf_hfe.append(w.q[0, 1])
    assert abs(np.mean(yaw[50:])) < 0.2                          # 0.3 m/s each way: 1 rad/s without slip
    assert np.mean(lf_hfe[50:]) - 0.4 > 0.3                      # the hip gives way by more than 0.3 rad
    env.close()


def thrash(**settings) -> tuple:
    """One robot, every leg joint at full action flipping each 0.1 s, wheel targets 10 rad/s,
    for 0.3 s. -> (fastest leg joint over the steps, fastest wheel at the end) rad/s"""
    env = make(n=1, weights=(1, 0, 0), reset_joint_noise=0.0, joint_vel_termination=False, **settings)
    env.reset()
    speeds = []
    for k in range(15):
        a = zeros(env)
        a[0, env_aow.LEG_JOINTS] = 10.0 if (k // 5) % 2 == 0 else -10.0
        a[0, env_aow.WHEEL_JOINTS] = 1.0
        env.step(a)
        speeds.append(np.abs(env.worlds[0].qd[0, env_aow.LEG_JOINTS]).max())
    wheel = np.abs(env.worlds[0].qd[0, env_aow.WHEEL_JOINTS]).max()
    env.close()
    return max(speeds), wheel


def test_the_teachers_drive_bounds_the_legs_and_leaves_the_wheels_free():
    top, wheels = {}, {}
    for drive in (False, True):            # the teachers' robot: the drive with its torque-speed curve
        top[drive], wheels[drive] = thrash(actuator_model=drive, actuator_saturation_nm=120.0 * drive)
    # ideal drives: the thrashing legs pass 50 rad/s (measured 86); the curve, with no torque
    # left at 7.5 rad/s, holds them under 20 (measured 16.4: the other joints of the leg and
    # its swing carry a joint past the curve's end)
    assert top[False] > 50.0 and 6.0 < top[True] < 20.0, top
    assert wheels[False] > 9.0 and wheels[True] > 9.0, wheels   # the wheels reach their 10 rad/s
    # Bullet's per-body speed cap, which held the wheels too, is gone: a run that set it is refused
    with pytest.raises(ValueError, match="leg_speed_cap is no longer supported"):
        env_aow.upgrade_settings({"control": {"leg_speed_cap": 7.5}})
    assert env_aow.upgrade_settings({"control": {"leg_speed_cap": 0.0, "kp": 80.0}})[0] == {"control": {"kp": 80.0}}
    assert env_aow.upgrade_settings({"leg_speed_cap": 0.0, "kp": 80.0})[0] == {"rewards": {}, "control": {"kp": 80.0}}
    assert env_aow.upgrade_settings({"tasks": {"walk_prefix_turns": False}})[0] == {"tasks": {}}
    with pytest.raises(ValueError, match="walk_prefix_turns is no longer supported"):
        env_aow.upgrade_settings({"tasks": {"walk_prefix_turns": True}})


def test_pushes_and_randomisation_switches():
    env = make(n=2, weights=(1, 0, 0), pushes=True, push_interval_s=0.02, push_vel=1.0,
               randomize_friction=True, randomize_payload=True)
    env.reset()
    (w,) = env.worlds
    mu = [w.p.getDynamicsInfo(b, 3)[1] for b in w.bodies]             # LF wheel lateral friction
    mass = [w.p.getDynamicsInfo(b, -1)[0] for b in w.bodies]
    assert all(0.5 <= m <= 1.25 for m in mu) and mu[0] != mu[1]       # legged_gym ranges
    assert all(21.0 <= m <= 31.0 for m in mass) and mass[0] != mass[1]  # 26 kg +- 5
    speeds = []
    for _ in range(3):                                                # a kick every step
        speeds.append(np.linalg.norm(env.step(zeros(env))[3]["phi_next"][:, 0:2].numpy(), axis=1))
    assert np.max(speeds) > 0.2                                       # still robots: ~0.0
    env.close()


def kicks_of(env):
    """Record (robot, episode step, dv) of every kick of an in-process env's one world."""
    (w,) = env.worlds
    kicks, kick = [], w._kick
    w._kick = lambda robot, dv: (kicks.append((robot, int(w.ep_step[robot]), np.array(dv))), kick(robot, dv))
    return w, kicks


def test_random_pushes_fire_inside_episodes_at_the_default_interval():
    # `paper`'s 7.5 s = 375 steps: the first kick at a random step 1..375, the next
    # 375 steps later
    env = make(n=2, weights=(1, 0, 0), pushes=True, push_interval_s=7.5, joint_vel_termination=False)
    env.reset()
    w, kicks = kicks_of(env)
    first = w.next_push.copy()
    assert ((1 <= first) & (first <= 375)).all() and first[0] != first[1]    # out of phase
    for _ in range(499):
        env.step(zeros(env))
    fired = sorted((robot, step) for robot, step, _ in kicks if step < 499)
    expect = sorted((r, s) for r in range(2) for s in (first[r], first[r] + 375) if s < 499)
    assert fired == expect and len(fired) >= 2
    assert all(abs(dv[2]) == 0 and (np.abs(dv[:2]) <= 1.0).all() for _, _, dv in kicks)   # horizontal
    env.close()


def test_timed_push_kicks_backwards_once_while_rising_through_the_band():
    th = math.radians(-60)                                            # pitch -60 deg: alpha = 30
    up = [0, math.sin(th / 2), 0, math.cos(th / 2)]
    for prob, expect in ((1.0, 1), (0.0, 0)):
        env = make(n=1, weights=(0, 0, 1), timed_pushes=True, timed_push_prob=prob)
        env.reset()
        w, kicks = kicks_of(env)
        env.step(zeros(env))                                      # alpha ~90 deg, outside the band
        assert kicks == []
        # alpha 30 deg after ~90 at the last step: rising through the band (20, 45)
        set_state(env, 0, base_pos=[0, 0, 1.0], base_quat=up, lin_vel=[0, 0, 0], ang_vel=[0, 0, 0])
        for _ in range(3):
            env.step(zeros(env))
        assert len(kicks) == expect, kicks
        if expect:
            # heading = base x in the horizontal plane = +world x (pitch only): the kick is -0.5 x
            np.testing.assert_allclose(kicks[0][2], [-0.5, 0, 0], atol=1e-9)
            assert kicks[0][1] == 1 and w.pushed[0]
        env.close()
    # below the band (alpha 10 deg) nothing fires; after a kick a second rise through the band
    # is not kicked
    low = [0, math.sin(math.radians(-80) / 2), 0, math.cos(math.radians(-80) / 2)]   # alpha 10
    env = make(n=1, weights=(0, 0, 1), timed_pushes=True, timed_push_prob=1.0)
    env.reset()
    w, kicks = kicks_of(env)
    env.step(zeros(env))
    set_state(env, 0, base_pos=[0, 0, 1.0], base_quat=low, lin_vel=[0, 0, 0], ang_vel=[0, 0, 0])
    env.step(zeros(env))
    assert kicks == []
    for _ in range(2):                   # from ~90 deg to 30: the first rise kicks, the second not
        set_state(env, 0, base_pos=[0, 0, 1.0], base_quat=[0, 0, 0, 1], lin_vel=[0, 0, 0], ang_vel=[0, 0, 0])
        env.step(zeros(env))
        set_state(env, 0, base_pos=[0, 0, 1.0], base_quat=up, lin_vel=[0, 0, 0], ang_vel=[0, 0, 0])
        env.step(zeros(env))
    assert len(kicks) == 1
    env.close()
    # at step 0 nothing fires, even inside the band: an episode that starts upright is not kicked
    env = make(n=1, weights=(0, 0, 1), timed_pushes=True, timed_push_prob=1.0)
    env.reset()
    w, kicks = kicks_of(env)
    set_state(env, 0, base_pos=[0, 0, 1.0], base_quat=up, lin_vel=[0, 0, 0], ang_vel=[0, 0, 0])
    env.step(zeros(env))
    assert kicks == []
    env.close()


def test_vel_limit_scale_loosens_the_limits_and_the_termination_can_be_off():
    env = make(n=1, weights=(1, 0, 0), leg_vel_limit=2.0)
    env.reset()                       # the draws of the measurement below
    qd = np.zeros(16)
    qd[2] = 20.0                      # LF_KFE at 20 rad/s: ~6.2 rad/s after the step's PD (measured)
    # the limit 2 rad/s x scale: 4 -> 8 (not passed), 2.5 -> 5 and 1 -> 2 (passed); off: never
    for changes, ends in (({"disturb.vel_limit_scale": 4.0}, False), ({"disturb.vel_limit_scale": 2.5}, True),
                          ({"disturb.vel_limit_scale": 1.0}, True), ({"disturb.joint_vel_termination": False}, False)):
        env.configure(changes)
        env.reset()
        set_state(env, 0, joint_vel=qd)
        assert env.step(zeros(env))[2].tolist() == [ends], changes
    env.close()
    with pytest.raises(ValueError, match=re.escape("env.disturb.vel_limit_scale=0.0: must be a number > 0")):
        make(n=1, weights=(1, 0, 0), vel_limit_scale=0.0)


def test_two_workers_match_the_in_process_worlds():
    def run(workers):
        env = make(n=4, workers=workers, robots_per_world=2)
        env.reset()
        gen = torch.Generator().manual_seed(2)
        for _ in range(5):
            obs = env.step(0.5 * torch.randn(4, 16, generator=gen))[0]
        images = env.render([3, 0], width=32, height=24)
        env.close()
        return obs, images
    (a, ia), (b, ib) = run(0), run(2)
    assert torch.equal(a, b)
    assert all(np.array_equal(x, y) for x, y in zip(ia, ib)) and ia[0].shape == (24, 32, 3)


def test_sit_dof_vel_over_the_legs_only_as_table_two_writes_it():
    for legs_only, expect in ((True, 4.0), (False, 404.0)):
        env = make(n=1, weights=(0, 0, 1), sit_dof_vel_legs_only=legs_only, sit_buffer_s=0.0)
        env.reset()
        (w,) = env.worlds
        w.sit_step[:] = 0                                       # sitting, no buffer
        w.qd[:] = 0.0
        w.qd[0, env_aow.WHEEL_JOINTS], w.qd[0, 2] = 10.0, 2.0   # 4 wheels at 10, LF knee at 2 rad/s
        tr = env_aow.Transition(actions=np.zeros((1, 16)), nonfinite=np.zeros(1, bool), ep_step=np.array([5]),
                                style=np.array([3]), prefix=np.zeros(1, bool), phi=w.phi.copy())
        tr.blown = np.zeros(1, bool)
        w._compute_reward(tr)
        # legs: 2^2 = 4; all 16 joints: 4 + 4 x 10^2 = 404; the term is weight x dt x that
        assert tr.terms["sit_dof_vel"][0] == pytest.approx(-0.015 * 0.02 * expect, rel=1e-5)
        env.close()


def test_terrain_tiles_heights_and_the_base_height_above_them():
    env = make(n=2, weights=(1, 0, 1), terrain=True, terrain_levels=3, terrain_tile_m=4.0, terrain_bump_m=0.1,
               terrain_curriculum=False, terrain_start_level=2, sit_time_s=(5.0, 5.0))
    env.reset()
    (w,) = env.worlds
    assert w.heights.shape == (120, 40)                          # 3 tiles of 4 m at 0.1 m, in a row
    assert np.ptp(w.heights[:40]) == 0 and w.heights.min() >= 0  # level 0 flat; never below the plane
    assert 0.05 < np.ptp(w.heights[80:]) <= 0.2                 # level 2: bumps of +-0.1 m
    # the lookup agrees with the surface Bullet collides with: rays down at random points
    # (Bullet's two triangles a cell against bilinear: within 5 mm at bumps of +-10 cm; a
    # transposed or shifted field is off by centimetres)
    rng = np.random.default_rng(0)
    xy = np.stack([w.terrain_x0 + rng.uniform(0.1, 11.9, 300), rng.uniform(0.1, 3.9, 300)], 1)
    xy = xy[np.linalg.norm(xy - w.pos[0, :2], axis=1) > 1.2]     # clear of the robot on its tile
    hits = w.p.rayTestBatch([[x, y, 2.0] for x, y in xy], [[x, y, -1.0] for x, y in xy])
    ray = np.array([hit[3][2] for hit in hits])
    assert all(hit[0] in (w.terrain, w.plane) for hit in hits)     # level 0 lies on the plane
    np.testing.assert_allclose(w.ground_height(xy), ray, atol=5e-3)
    # bilinear by hand on a known field: heights 0, 1 / 2, 3 at the corners of the first cell
    saved, w.heights = w.heights, np.array([[0.0, 1.0], [2.0, 3.0]])
    x0 = w.terrain_x0
    # at (0.25, 0.5) of the cell: 0 x .75 x .5 + 2 x .25 x .5 + 1 x .75 x .5 + 3 x .25 x .5 = 1.0
    np.testing.assert_allclose(w.ground_height(np.array([[x0 + 0.025, 0.05], [x0 - 1.0, 0.05]])), [1.0, 0.0])
    w.heights = saved
    # the walk robot stands on its level's tile, its phi height above the ground under it;
    # the stand-up robot on the plane
    assert w.origin[0, 0] == pytest.approx(x0 + 2.5 * 4.0) and w.origin[1, 0] >= 0
    for _ in range(25):
        env.step(zeros(env))
    ground = w.ground_height(w.pos[:, :2])
    assert ground[0] > 0 and ground[1] == 0
    np.testing.assert_allclose(w.height, w.pos[:, 2] - ground)
    assert 0.4 < w.height[0] < 0.8 and not w.base_c[0]          # on its wheels, on the bumps
    assert env.curriculum_metrics() == {"env/terrain_level": 2.0}
    env.close()


def test_terrain_curriculum_moves_a_robot_up_after_a_long_walk_and_down_after_a_short_one():
    env = make(n=3, weights=(1, 0, 0), terrain=True, terrain_levels=4, terrain_tile_m=4.0,
               terrain_start_level=1)
    env.reset()
    (w,) = env.worlds
    w.level[:] = [1, 1, 3]
    w.cmd_base[:] = [1.0, 0.0, 0.0]
    w.ep_step[:] = 100                                           # 2 s at 1 m/s: 2 m asked for
    w.pos[:, :2] = w.origin[:, :2] + [[2.5, 0.0], [0.5, 0.0], [3.0, 0.0]]  # > 2 m (half a tile), < 1 m, > 2 m
    tr = env_aow.Transition(actions=None, nonfinite=None, ep_step=None, style=None, prefix=None, phi=None)
    tr.ended, tr.failed = np.arange(3), np.zeros(3, bool)
    w._update_levels(tr)
    assert w.level.tolist() == [2, 0, 3]                         # up, down, the top level held
    tr.failed[:] = True
    w.pos[:, :2] = w.origin[:, :2] + [[0.5, 0.0]] * 3
    w._update_levels(tr)
    assert w.level.tolist() == [1, 0, 2]                         # a fall: down, never below 0
    env.close()
    with pytest.raises(ValueError, match="start_level < levels"):
        make(n=1, weights=(1, 0, 0), terrain=True, terrain_levels=3, terrain_start_level=3)
