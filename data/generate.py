"""The motion data of the three skills, made in our own simulator: `make data`.

Paper: Vollenweider et al., "Advanced Skills through Multiple Adversarial Motion Priors in
Reinforcement Learning" (arXiv:2203.14912). Sec. III names one source per prior; each one
is followed here with what this project has, so the clips fit the robot that learns from them:
  - walk (Sec. III: "another RL controller"): the walk teacher (preset walk_teacher: the walk
    task alone, no style data), driven in env_aow.py at a grid of commands that includes
    turning and recorded by its mean action at 50 Hz, one file per command, clips off their
    command left out;
  - duck (Sec. III: "trajectory optimisation, tracked by MPC"): knots of the base height and
    the wheel placements optimised on a kinematic leg model (numpy, finite-difference
    gradients, Adam), then tracked in env_aow.py by joint PD + static gravity feed-forward +
    wheel feedback, and recorded;
  - stand-up / sit-down (Sec. III-B: the reversed stand-up recording of a data-free policy):
    the stand-up teacher (preset standup_teacher: data-free, no reference-state init)
    recorded from rest until it has stood, refused if it falls or kneels;
    sitdown = motion_data.reverse(standup).
The teachers live in data/policies/<name>/ (TorchScript actor, policy.json): `make teachers`
trains them, `generate.py ship` copies them there from runs/ and `generate.py score` (the last
step of `make data`) evaluates them, their style rows against the clips just recorded.
Each clip also gets a strip of five frames rendered headless (data/strips/).

Shell: python data/generate.py [all|walk|duck|standup|strips|score|ship [--teacher NAME]]

Left out: an MPC (the duck's tracking law is a fixed-gain controller), uneven ground (the
env's ground is a plane).
Imports: numpy, pybullet, matplotlib (PNG writing), the standard library and the project's
motion_data, env_aow (which brings torch), ppo (the teachers' policies) and, lazily, evaluate
(the teachers' env settings, export and score).

Dimensions: F frames, C = 57 frame columns, J = 16 joints, L = 12 leg joints, n robots,
K optimisation knots, M dense time samples of the optimisation.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
import motion_data as md  # noqa: E402  (the project root is on the path only from here on)
import env_aow  # noqa: E402
from env_aow import Q0, WHEEL_RADIUS, duck_table, rot_matrix  # noqa: E402  (q0, r: the env's own)
from ppo import CheckpointError, load_policy  # noqa: E402  (the teachers' policies)

DATA, STRIPS, URDF = ROOT / "data", ROOT / "data" / "strips", ROOT / "robot" / "aow.urdf"
TEACHERS = DATA / "policies"                 # walk_teacher/, standup_teacher/: policy.pt, policy.json
TEACHER_NAMES = ("walk_teacher", "standup_teacher")
LEGS = md.LEGS
TRUNK_HALF = np.array([0.265, 0.135, 0.12])   # robot/aow.urdf, base box 0.53 x 0.27 x 0.24 / 2


@dataclass
class GenSettings:
    """How the clips are made; each default names its source."""
    dt: float = 0.02
    """recording step (s): one policy step of env_aow.py (legged_gym 0.005 x 4)."""
    walk_settle_s: float = 2.5
    """s driven before recording, from rest: the start-up transient (chosen)."""
    walk_record_s: float = 4.0
    """s recorded per walk clip (chosen: a few seconds each)."""
    teacher_walk_commands: tuple = tuple((vx, yaw) for vx in (-0.8, -0.4, 0.0, 0.4, 0.8, 1.0)
                                         for yaw in (-0.8, -0.4, 0.0, 0.4, 0.8))
    """(vx m/s, yaw rad/s) recorded from the walk teacher: forward, backward and standing
    still crossed with turning both ways, inside the env's command ranges (chosen)."""
    walk_tol_vx: float = 0.1
    """m/s, largest |mean base vx - command| of a kept teacher clip (chosen: half the walk
    target's 0.2)."""
    walk_tol_yaw: float = 0.1
    """rad/s, largest |mean yaw rate - command| of a kept teacher clip (chosen, as walk_tol_vx)."""
    walk_support: int = 2
    """wheels on the ground (centre within 5 mm of one radius) in every frame of a kept walk
    clip: a gait, not a hop (chosen; the teacher's transient at vx 0.4, yaw -0.4 had none)."""
    leg_ki: float = 1.0
    """1/s, integral gain on leg-joint errors, added to the targets: removes the residual
    sag the static feed-forward misses (chosen low: 4 /s without the damping terms below
    let the sway grow into a fall, measured here)."""
    leg_damp: float = 0.04
    """s, -leg_damp * qd added to the leg targets: joint damping 2 + 80 * 0.04 = 5.2 Nms/rad
    instead of legged_gym's kd 2, which leaves the trunk's fore-aft sway barely damped (chosen)."""
    wheel_kx: float = 5.0
    """1/s, wheel speed per metre of wheel-placement error in the base frame: it drives the
    wheels back under the hips and so damps the fore-aft sway (measured here: sway std
    0.39 m/s without it, 0.05 m/s with it)."""
    # duck: the table of env_aow.EnvConfig (defaults read from there at run time)
    duck_table_dist: float = 1.2
    """m from the base to the table front at reset (inside env_aow's range 1.0-1.5)."""
    duck_speed: float = 0.5
    """m/s cruise speed through the table (chosen: slow enough for the legs to fold)."""
    duck_travel: float = 3.2
    """m driven from the start; the goal is table back + 0.6 = 2.6 m (env_aow goal_behind)."""
    duck_knots: int = 16
    """knots of each optimised trajectory (chosen: about two per second of motion)."""
    duck_margin: float = 0.05
    """m kept between the trunk top and the table's underside (chosen)."""
    duck_x_margin: float = 0.15
    """m before and after the table where the trunk must already be low (chosen)."""
    duck_iters: int = 300
    """Adam iterations (measured here: the cost falls from 5.9e4 to its best, 5.5, at
    iteration 23, which `optimise` keeps; the later iterates overshoot and stay at 7.3-7.7.
    Each takes 2 x 36 + 1 cost evaluations, about 50 ms on one core)."""
    standup_hold_s: float = 0.4
    """s the stand-up teacher must have stood on its hind wheels when the recording ends (chosen)."""
    standup_max_s: float = 10.0
    """s the stand-up teacher is given to stand (chosen)."""
    standup_hop_m: float = 0.05
    """m both hind wheels may leave the ground in a stand-up recording: a roll onto them, not a
    hop, whose reversal no sit-down can follow (README D23)."""
    leg_vel_limit: float = 7.5
    """rad/s, velocity limit of the leg joints in robot/aow.urdf: a teacher recording faster
    than that is refused (Bullet holds it only where env.leg_speed_cap says so: D22)."""


S = GenSettings()


# =========================================================================================
# Leg kinematics from the URDF (the duck optimisation uses this, not pybullet)
# =========================================================================================
def parse_urdf(path: Path = URDF) -> dict:
    """Joint name -> (origin xyz (3,), lower, upper); limits None for continuous joints."""
    joints = {}
    for j in ET.parse(path).getroot().findall("joint"):
        lim = j.find("limit")
        lo = lim.get("lower") if lim is not None else None
        hi = lim.get("upper") if lim is not None else None
        joints[j.get("name")] = (np.array([float(v) for v in j.find("origin").get("xyz").split()]),
                                 None if lo is None else float(lo), None if hi is None else float(hi))
    return joints


JOINTS = parse_urdf()


def _rx(a):
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([o, z, z], -1), np.stack([z, c, -s], -1), np.stack([z, s, c], -1)], -2)


def _ry(a):
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([c, z, s], -1), np.stack([z, o, z], -1), np.stack([-s, z, c], -1)], -2)


def leg_origins(leg: str):
    """Origins of HAA, HFE, KFE, WHEEL of a leg, each in its parent's frame. 4 x (3,)"""
    return [JOINTS[f"{leg}_{n}"][0] for n in ("HAA", "HFE", "KFE", "WHEEL")]


def wheel_positions_b(q: np.ndarray) -> np.ndarray:
    """Wheel centres in the base frame: p = o_HAA + Rx(q1) (o_HFE + Ry(q2) (o_KFE + Ry(q3) o_W)).

    q (..., J) joint positions -> (..., 12) LF RF LH RH xyz (the frame's wheel_pos_b columns).
    """
    out = []
    for l, leg in enumerate(LEGS):
        o1, o2, o3, o4 = leg_origins(leg)
        haa, hfe, kfe = q[..., 4 * l], q[..., 4 * l + 1], q[..., 4 * l + 2]
        p = o3 + np.einsum("...ij,j->...i", _ry(kfe), o4)
        p = o2 + np.einsum("...ij,...j->...i", _ry(hfe), p)
        out.append(o1 + np.einsum("...ij,...j->...i", _rx(haa), p))
    return np.concatenate(out, -1)


def hip_position_b(leg: str) -> np.ndarray:
    """The HFE joint in the base frame at HAA = 0. (3,)"""
    o1, o2, _, _ = leg_origins(leg)
    return o1 + o2


def leg_ik(leg: str, x_rel, z_rel):
    """HFE, KFE putting the wheel centre at (x_rel, z_rel) from the HFE joint, HAA = 0.

    The leg is planar: thigh t = (0, t_z), shank s = (s_x, s_z) in the x-z plane. The knee
    angle b fixes the reach d: d^2 = |t|^2 + |s|^2 + 2 t_z (-s_x sin b + s_z cos b), i.e.
    cos(b + beta) = (d^2 - |t|^2 - |s|^2) / (2 t_z |s|) with beta = atan2(s_x, s_z); the branch
    is the one of the default pose (front knees negative, hind positive). Then the hip angle a
    turns the vector t + Ry(b) s onto the target: a = ang(target) - ang(t + Ry(b) s), with
    ang(v) = atan2(v_x, v_z) (Ry(a) adds a to ang). Returns hfe, kfe and the reach error
    (m, > 0 where the target is out of reach and was clamped onto the boundary)."""
    _, _, o3, o4 = leg_origins(leg)
    tz, sx, sz = o3[2], o4[0], o4[2]
    ls = math.hypot(sx, sz)
    lo, hi = abs(abs(tz) - ls) + 1e-3, abs(tz) + ls - 1e-3          # reach of the folded/straight leg
    d = np.hypot(x_rel, z_rel)
    excess = np.maximum(d - hi, 0) + np.maximum(lo - d, 0)
    d = np.clip(d, lo, hi)
    beta = math.atan2(sx, sz)
    c = np.clip((d**2 - tz**2 - ls**2) / (2 * tz * ls), -1, 1)
    sign = 1.0 if leg[1] == "F" else -1.0
    b = sign * np.arccos(c) - beta
    b = (b + np.pi) % (2 * np.pi) - np.pi
    vx, vz = sx * np.cos(b) + sz * np.sin(b), tz - sx * np.sin(b) + sz * np.cos(b)
    a = np.arctan2(x_rel, z_rel) - np.arctan2(vx, vz)
    a = (a + np.pi) % (2 * np.pi) - np.pi
    return a, b, excess


# =========================================================================================
# The tracking controller (the duck): actions for env_aow.py from frames and references
# =========================================================================================
def robot_mass() -> float:
    """Total mass of robot/aow.urdf (kg)."""
    return sum(float(l.find("inertial/mass").get("value"))
               for l in ET.parse(URDF).getroot().findall("link") if l.find("inertial") is not None)


def gravity_torques(q: np.ndarray, mass: float) -> np.ndarray:
    """Static leg torques holding a quarter of the weight on each wheel. q (n, J) -> (n, L)

    A vertical ground force F_z under the wheel loads a pitch joint with tau = dx F_z, dx the
    wheel's x ahead of the joint (base level, HAA carries nothing)."""
    fz, tau = mass * 9.81 / 4, np.zeros((len(q), 12))
    w = wheel_positions_b(q).reshape(len(q), 4, 3)
    for l, leg in enumerate(LEGS):
        hip = hip_position_b(leg)
        knee_x = hip[0] + JOINTS[f"{leg}_KFE"][0][2] * np.sin(q[:, 4 * l + 1])   # Ry(hfe) (0, tz)
        tau[:, 3 * l + 1] = (w[:, l, 0] - hip[0]) * fz
        tau[:, 3 * l + 2] = (w[:, l, 0] - knee_x) * fz
    return tau


class Tracker:
    """Joint PD targets + gravity feed-forward + integral, wheel speed feed-forward + feedback.

    Legs:   q_target = q_ref + tau_g(q_ref) / kp + I - c qd,    I' = k_i (q_ref - q)
    Wheels: w = (v_ref -+ yaw_ref * half_track + k_x (x_ref,b - x_b) + xdot_ref,b) / r
                - (pitch rate + qd_HFE + qd_KFE)   (the shank's own spin, so the wheel turns
                at the ground speed in the world)
    Holds the integral I: the one piece of state a fixed-gain controller needs."""

    def __init__(self, n: int, env_cfg, s: GenSettings = S):
        self.cfg, self.s, self.mass = env_cfg, s, robot_mass()
        self.integral = np.zeros((n, 12))
        self.half_track = float(JOINTS["LF_HAA"][0][1] + JOINTS["LF_HFE"][0][1]
                                + JOINTS["LF_KFE"][0][1] + JOINTS["LF_WHEEL"][0][1])

    def actions(self, f, q_ref, v_ref, yaw_ref=0.0, xdot_ref_b=None):
        """f (n, C) frames; q_ref (n, J) joints (wheels ignored); v_ref, yaw_ref (n,);
        xdot_ref_b (n, 4) planned wheel x velocity in the base frame. -> actions (n, A)"""
        s, cfg, sl, L = self.s, self.cfg, md.FRAME_SLICES, md.LEG_JOINTS
        q, qd = f[:, sl["joint_pos"]], f[:, sl["joint_vel"]]
        self.integral += s.leg_ki * (q_ref[:, L] - q[:, L]) * s.dt
        target = q_ref[:, L] + gravity_torques(q_ref, self.mass) / cfg.kp + self.integral - s.leg_damp * qd[:, L]
        a = np.zeros((len(f), 16))
        a[:, L] = (target - Q0[L]) / cfg.action_scale                      # q_t = q0 + 0.5 a
        x_ref = wheel_positions_b(q_ref).reshape(-1, 4, 3)[..., 0]          # (n, 4)
        x_now = f[:, sl["wheel_pos_b"]].reshape(-1, 4, 3)[..., 0]
        side = np.array([1.0, -1.0, 1.0, -1.0])                             # left +y, right -y
        ground = (np.asarray(v_ref)[:, None] - side * np.asarray(yaw_ref)[:, None] * self.half_track
                  + s.wheel_kx * (x_ref - x_now) + (0 if xdot_ref_b is None else xdot_ref_b))
        shank = f[:, sl["ang_vel_b"]][:, 1:2] + qd[:, [1, 5, 9, 13]] + qd[:, [2, 6, 10, 14]]
        a[:, md.WHEEL_JOINTS] = (ground / WHEEL_RADIUS - shank) / cfg.wheel_vel_scale
        return a


def make_env(task: int, n: int, **overrides):
    """An in-process env_aow world of n robots of one task (env_aow.TASK_*), without reset noise."""
    weights = tuple(1.0 if i == task else 0.0 for i in range(env_aow.NUM_TASKS))
    cfg = env_aow.EnvConfig(num_envs=n, num_workers=0, task_weights=weights, episode_s=60.0,
                            reset_joint_noise=0.0, reset_vel_noise=0.0, **overrides)
    return env_aow.AowEnv(cfg)


def step_env(env, a):
    import torch
    _, _, dones, extras = env.step(torch.as_tensor(a, dtype=torch.float32))
    return dones.numpy(), extras


# =========================================================================================
# The teachers: trained policies (data/policies/<name>/policy.pt) driven in the simulator
# =========================================================================================
class RecordError(RuntimeError):
    """A teacher that is missing, falls, kneels or cannot do what a clip asks."""


def load_teacher(name: str):
    """(act: raw obs -> mean action, the teacher run's settings) of data/policies/<name>/;
    every teacher is recorded by its mean action, deterministically."""
    act, config, _ = load_policy(teacher_policy(name), env_aow.NUM_OBS, env_aow.NUM_ACTIONS)
    return act, config


def teacher_policy(name: str) -> Path:
    """data/policies/<name>/policy.pt, or a RecordError naming it."""
    path = TEACHERS / name / "policy.pt"
    if not path.is_file():
        raise RecordError(f"{path}: no such teacher; `make teachers` trains and ships it")
    return path


def teacher_env(config: dict, task: int, **overrides):
    """One robot of `task` in-process, with the teacher's own settings and nothing random:
    no reset noise, pushes or randomised dynamics, one seed."""
    import evaluate
    weights = tuple(float(i == task) for i in range(env_aow.NUM_TASKS))
    return evaluate.env_for(config, num_envs=1, num_workers=0, seed=0, task_weights=weights,
                            reset_joint_noise=0.0, reset_vel_noise=0.0, randomize_friction=False,
                            randomize_payload=False, timed_pushes=False, **overrides)


def drive(act, env, steps: int, keep_from: int = 0):
    """steps policy steps; -> frames of the states from keep_from on (F, C), per-step state
    records (dict of (steps,) arrays), the step at which the robot fell (None: it did not)."""
    obs, frames, records = env.reset(), [], {}
    for k in range(steps):
        if k >= keep_from:
            frames.append(env.frames()[0])
        obs, _, dones, extras = env.step(act(obs))
        for key in ("standing", "leg_contact"):
            records.setdefault(key, []).append(bool(extras["state"][key][0]))
        if bool(dones[0]) and not bool(extras["time_outs"][0]):
            return np.array(frames), records, k
    return np.array(frames), records, None


# =========================================================================================
# Walk: the walk teacher at each commanded velocity, recorded after the transient
# =========================================================================================
def walk_name(vx: float, yaw: float) -> str:
    return f"walk_vx{vx:+.1f}_yaw{yaw:+.1f}.json"


def too_fast(frames: np.ndarray, s: GenSettings = S):
    """The first leg joint above s.leg_vel_limit: (frame, joint name, rad/s), or None."""
    qd = np.abs(frames[:, md.FRAME_SLICES["joint_vel"]][:, md.LEG_JOINTS])          # (F, L)
    if qd.max() <= s.leg_vel_limit:
        return None
    k, j = np.argwhere(qd > s.leg_vel_limit)[0]
    return int(k), md.JOINT_NAMES[md.LEG_JOINTS[j]], float(qd[k, j])


def record_walk_teacher(act, config, s: GenSettings = S):
    """One recording per (vx, yaw) of s.teacher_walk_commands after s.walk_settle_s of driving.
    -> kept [(Clip, (vx, yaw))], left out [((vx, yaw), why)]"""
    settle, record = int(round(s.walk_settle_s / s.dt)), int(round(s.walk_record_s / s.dt))
    kept, left_out = [], []
    for vx, yaw in s.teacher_walk_commands:
        env = teacher_env(config, env_aow.TASK_WALK, cmd_vx=(vx, vx), cmd_vy=(0.0, 0.0), cmd_yaw=(yaw, yaw),
                          episode_s=s.walk_settle_s + s.walk_record_s + 1.0)
        try:
            frames, _, fell = drive(act, env, settle + record, keep_from=settle)
        finally:
            env.close()
        if fell is not None:
            left_out.append(((vx, yaw), f"fell at {fell * s.dt:.2f} s"))
            continue
        got = (frames[:, 23].mean(), frames[:, 28].mean())             # base vx, yaw rate (base frame)
        if abs(got[0] - vx) > s.walk_tol_vx or abs(got[1] - yaw) > s.walk_tol_yaw:
            left_out.append(((vx, yaw), f"drove vx {got[0]:+.2f} m/s, yaw {got[1]:+.2f} rad/s"))
            continue
        if fast := too_fast(frames, s):
            left_out.append(((vx, yaw), f"{fast[1]} at {fast[2]:.1f} rad/s > {s.leg_vel_limit}"))
            continue
        down = (np.abs(wheel_heights(frames) - WHEEL_RADIUS) < 0.005).sum(1)     # (F,)
        if down.min() < s.walk_support:
            left_out.append(((vx, yaw), f"{down.min()} wheels on the ground at {np.argmin(down) * s.dt:.2f} s "
                                        f"of the recording (fewer than {s.walk_support})"))
            continue
        kept.append((md.Clip(walk_name(vx, yaw), frames, s.dt, "Clamp"), (vx, yaw)))
    return kept, left_out


def make_walk(s: GenSettings = S) -> list:
    """Record the walk teacher of data/policies/ and write data/walk_*.json (earlier walk files
    are removed first; clips off their command are left out and said)."""
    recorded, left_out = record_walk_teacher(*load_teacher("walk_teacher"), s)
    if not recorded:
        raise RecordError(f"walk: no command was followed within +-{s.walk_tol_vx} m/s, "
                          f"+-{s.walk_tol_yaw} rad/s: {left_out}")
    for old in DATA.glob("walk_*.json"):
        old.unlink()
    paths = []
    for clip, (vx, yaw) in recorded:
        paths.append(md.save_clip(clip, DATA / clip.name))
        f = clip.frames
        print(f"walk  vx {vx:+.1f} yaw {yaw:+.1f}: {clip.num_frames} frames, base vx "
              f"{f[:, 23].mean():+.3f} +- {f[:, 23].std():.3f} m/s, yaw rate {f[:, 28].mean():+.3f} rad/s, "
              f"height {f[:, 2].mean():.3f} m")
    for (vx, yaw), why in left_out:
        print(f"walk  vx {vx:+.1f} yaw {yaw:+.1f}: left out, {why}")
    return paths


# =========================================================================================
# Duck: trajectory optimisation on the kinematic model, then tracking in the simulator
# =========================================================================================
def bspline_basis(M: int, K: int) -> np.ndarray:
    """Uniform cubic B-spline basis over M samples and K knots, ends pinned. (M, K - 4)

    b(x) = 2/3 - x^2 + |x|^3 / 2 for |x| < 1, (2 - |x|)^3 / 6 for 1 <= |x| < 2. The two knots
    at either end are left out, so every curve is 0, with zero slope and curvature, at t = 0
    and t = T: the motion starts and ends at rest in the default pose."""
    u = np.linspace(0, K - 1, M)[:, None] - np.arange(K)[None, :]        # (M, K)
    a = np.abs(u)
    b = np.where(a < 1, 2 / 3 - a**2 + a**3 / 2, np.where(a < 2, (2 - a) ** 3 / 6, 0.0))
    return b[:, 2:K - 2]


def duck_plan_x(s: GenSettings = S):
    """The base's forward motion: min-jerk ramps of 1 s to duck_speed and back to rest.
    -> t (M,), x (M,), v (M,)"""
    ramp = 1.0
    T = s.duck_travel / s.duck_speed + ramp                          # each ramp covers v ramp / 2
    t = np.arange(int(round(T / s.dt)) + 1) * s.dt
    smooth = lambda u: np.clip(u, 0, 1) ** 3 * (10 - 15 * np.clip(u, 0, 1) + 6 * np.clip(u, 0, 1) ** 2)
    v = s.duck_speed * (smooth(t / ramp) - smooth((t - T + ramp) / ramp))
    x = np.concatenate([[0.0], np.cumsum((v[1:] + v[:-1]) / 2) * s.dt])  # trapezoid rule
    return t, x, v


class DuckProblem:
    """Variables z = (dh, e_F, e_H), each K - 4 B-spline weights: the base height's deviation
    from nominal and the front / hind wheels' x shift in the base frame (left = right). The
    base stays level (pitch 0); the wheels stay on the ground through the leg IK:
    wheel z in the base frame = r - h. Cost (M samples, step dt):
      J = w_c sum_over-table relu(h + h_top - (z_table - margin))^2      trunk under the table
        + w_r sum e_reach^2 + w_l sum relu(limits)^2                       legs can do it
        + w_a sum |qdd|^2 dt + w_v sum relu(|qd| - qd_max / 2)^2          smooth, slow joints
        + w_p sum |q - q0|^2 dt + w_s sum relu(0.2 - |x_wheel,b|)^2       near default, wide base
    """

    W = dict(clear=1e4, reach=1e4, limit=1e3, acc=0.02, vel=10.0, pose=1.0, support=1e3)

    def __init__(self, env_cfg, s: GenSettings = S):
        self.s = s
        self.t, self.x, self.v = duck_plan_x(s)
        self.B = bspline_basis(len(self.t), s.duck_knots)                  # (M, K - 4)
        front = s.duck_table_dist
        back = front + env_cfg.table_size[0]
        self.table = (front, back, env_cfg.table_clearance)
        reach = TRUNK_HALF[0] + s.duck_x_margin
        self.over = (self.x + reach > front) & (self.x - reach < back)      # (M,) trunk under it
        w0 = wheel_positions_b(Q0)
        self.h_nom = WHEEL_RADIUS - w0[2]                                   # base over the wheel
        self.x_nom = {leg: w0[3 * l] - hip_position_b(leg)[0] for l, leg in enumerate(LEGS)}
        self.lim = np.array([[JOINTS[n][1], JOINTS[n][2]] for n in md.JOINT_NAMES
                             if not n.endswith("WHEEL")])                   # (L, 2)

    def unpack(self, z):
        """Dense trajectories: h (M,), joint positions q (M, J), wheel reach error (M, 2)."""
        k = self.B.shape[1]
        h = self.h_nom + self.B @ z[:k]
        q, excess = np.zeros((len(h), 16)), []
        for part, legs in ((z[k:2 * k], ("LF", "RF")), (z[2 * k:], ("LH", "RH"))):
            x_rel = self.x_nom[legs[0]] + self.B @ part
            hfe, kfe, e = leg_ik(legs[0], x_rel, WHEEL_RADIUS - h)
            for leg in legs:
                l = LEGS.index(leg)
                q[:, 4 * l + 1], q[:, 4 * l + 2] = hfe, kfe
            excess.append(e)
        return h, q, np.stack(excess, 1)

    def terms(self, z) -> dict:
        dt, W, (_, _, z_table) = self.s.dt, self.W, self.table
        h, q, excess = self.unpack(z)
        ql = q[:, md.LEG_JOINTS]                                            # (M, L)
        relu = lambda v: np.maximum(v, 0.0)
        qd = np.diff(ql, axis=0) / dt
        qdd = np.diff(ql, 2, axis=0) / dt**2
        wx = wheel_positions_b(q).reshape(len(h), 4, 3)[..., 0]             # (M, 4)
        gap = h + TRUNK_HALF[2] - (z_table - self.s.duck_margin)
        return {
            "clear": W["clear"] * np.sum(relu(gap[self.over]) ** 2),
            "reach": W["reach"] * np.sum(excess**2),
            "limit": W["limit"] * np.sum(relu(ql - self.lim[:, 1] + 0.05) ** 2 + relu(self.lim[:, 0] + 0.05 - ql) ** 2),
            "acc": W["acc"] * np.sum(qdd**2) * dt,
            "vel": W["vel"] * np.sum(relu(np.abs(qd) - 7.5 / 2) ** 2),
            "pose": W["pose"] * np.sum((ql - Q0[md.LEG_JOINTS]) ** 2) * dt,
            "support": W["support"] * np.sum(relu(0.2 - np.abs(wx)) ** 2)}

    def cost(self, z) -> float:
        return float(sum(self.terms(z).values()))


def optimise(cost, z0, iters: int, lr: float = 0.01, eps: float = 1e-5, seed: int = 0):
    """Adam on central finite-difference gradients: g_i = (J(z + eps e_i) - J(z - eps e_i)) / 2 eps.
    -> best z, cost history"""
    z, m, v = z0.astype(np.float64).copy(), np.zeros_like(z0), np.zeros_like(z0)
    b1, b2, hist = 0.9, 0.999, []
    best, best_j = z.copy(), cost(z)
    for it in range(1, iters + 1):
        g = np.empty_like(z)
        for i in range(len(z)):
            e = np.zeros_like(z)
            e[i] = eps
            g[i] = (cost(z + e) - cost(z - e)) / (2 * eps)
        m = b1 * m + (1 - b1) * g
        v = b2 * v + (1 - b2) * g**2
        z -= lr * (m / (1 - b1**it)) / (np.sqrt(v / (1 - b2**it)) + 1e-8)
        j = cost(z)
        hist.append(j)
        if j < best_j:
            best, best_j = z.copy(), j
    return best, np.array(hist)


def plan_duck(env_cfg, s: GenSettings = S):
    """Solve the duck problem. -> problem, z, h (M,), q (M, J), cost history"""
    prob = DuckProblem(env_cfg, s)
    z, hist = optimise(prob.cost, np.zeros(3 * prob.B.shape[1]), s.duck_iters)
    h, q, _ = prob.unpack(z)
    return prob, z, h, q, hist


def record_duck(s: GenSettings = S):
    """Optimise, then track the plan in env_aow.py's duck task and record it. -> Clip, info"""
    env = make_env(env_aow.TASK_DUCK, 1, table_dist=(s.duck_table_dist, s.duck_table_dist))
    prob, z, h, q, hist = plan_duck(env.cfg, s)
    env.reset()
    ctl = Tracker(1, env.cfg, s)
    wx = wheel_positions_b(q).reshape(len(q), 4, 3)[..., 0]                 # (M, 4)
    wx_dot = np.gradient(wx, s.dt, axis=0)
    hold = int(round(1.0 / s.dt))                  # 1 s standing first: the drop of the reset
    frames, touched = [], False
    for k in range(-hold, len(q)):
        i = max(k, 0)
        f = env.frames()
        if k >= 0:
            frames.append(f[0])
        # base speed: plan + position feedback 2 (x_plan - x), 1/s (chosen)
        v_ref = prob.v[i] + 2.0 * (prob.x[i] - f[0, 0]) if k >= 0 else 0.0
        a = ctl.actions(f, q[i][None], np.array([v_ref]), np.zeros(1), wx_dot[i][None] * (k >= 0))
        dones, extras = step_env(env, a)
        touched |= bool(extras["state"]["table_contact"][0])
        if dones[0]:
            raise RuntimeError(f"duck: the robot fell or touched the table at step {k}")
    env.close()
    clip = md.Clip("duck.json", np.array(frames), s.dt, "Clamp")
    info = dict(cost=prob.cost(z), cost0=prob.cost(np.zeros_like(z)), terms=prob.terms(z), h_plan_min=h.min(),
                h_sim_min=clip.frames[:, 2].min(), table=prob.table, touched=touched)
    return clip, info


def make_duck(s: GenSettings = S):
    clip, info = record_duck(s)
    path = md.save_clip(clip, DATA / "duck.json")
    top = info["table"][2] - TRUNK_HALF[2]
    print(f"duck: cost {info['cost0']:.1f} -> {info['cost']:.3f} "
          + ", ".join(f"{k} {v:.3g}" for k, v in info["terms"].items()))
    print(f"duck: base height min {info['h_plan_min']:.3f} m planned, {info['h_sim_min']:.3f} m in the sim "
          f"(trunk clears the table below {top:.3f} m); table touched: {info['touched']}; {clip.num_frames} frames")
    return path



# =========================================================================================
# Stand-up: the stand-up teacher's recording; the sit-down is its reversal
# =========================================================================================
def record_standup(act, config, s: GenSettings = S) -> md.Clip:
    """From rest on four wheels until the robot has stood on its hind wheels for
    s.standup_hold_s, one recording; RecordError if it falls, kneels (a thigh or shank on
    the ground) or does not stand within s.standup_max_s."""
    steps = int(round(s.standup_max_s / s.dt))
    env = teacher_env(config, env_aow.TASK_STANDUP, walk_prefix_s=(0.0, 0.0), nav_vx=(0.0, 0.0),
                      nav_yaw=(0.0, 0.0), sit_time_s=(s.standup_max_s + 1.0,) * 2,
                      episode_s=s.standup_max_s + 2.0 + config["env"]["sit_buffer_s"])
    try:
        frames, rec, fell = drive(act, env, steps)
    finally:
        env.close()
    if fell is not None:
        raise RecordError(f"stand-up teacher: the robot fell at {fell * s.dt:.2f} s")
    standing, hold = np.array(rec["standing"]), int(round(s.standup_hold_s / s.dt))
    # the first step that ends `hold` standing steps in a row
    runs = np.convolve(standing, np.ones(hold), "valid") >= hold
    if not runs.any():
        raise RecordError(f"stand-up teacher: did not stand for {s.standup_hold_s} s within {s.standup_max_s} s")
    end = int(np.argmax(runs)) + hold                     # frames[k] is the state before step k
    if any(rec["leg_contact"][:end]):
        raise RecordError(f"stand-up teacher: a thigh or shank touched the ground at "
                          f"{rec['leg_contact'].index(True) * s.dt:.2f} s (kneeling)")
    if (lift := hind_lift(frames[:end + 1])).max() > s.standup_hop_m:
        raise RecordError(f"stand-up teacher: both hind wheels {lift.max():.3f} m off the ground at "
                          f"{np.argmax(lift) * s.dt:.2f} s, above {s.standup_hop_m} m (a hop)")
    if fast := too_fast(frames[:end + 1], s):
        raise RecordError(f"stand-up teacher: {fast[1]} at {fast[2]:.1f} rad/s at {fast[0] * s.dt:.2f} s, "
                          f"above the URDF's {s.leg_vel_limit} rad/s")
    return md.Clip("standup.json", frames[:end + 1], s.dt, "Clamp")


def wheel_heights(f: np.ndarray) -> np.ndarray:
    """World heights of the four wheel centres (LF, RF, LH, RH) of frames on the plane. (F, 4)"""
    return f[:, 2:3] + np.einsum("fij,fkj->fki", rot_matrix(f[:, 3:7]), f[:, 45:57].reshape(-1, 4, 3))[..., 2]


def hind_lift(f: np.ndarray) -> np.ndarray:
    """The lower hind wheel's gap to the plane per frame (m), as env_aow's hop check. (F,)"""
    return wheel_heights(f)[:, 2:].min(1) - WHEEL_RADIUS


def make_standup(s: GenSettings = S):
    """data/standup.json, recorded from the stand-up teacher, and data/sitdown.json =
    motion_data.reverse(standup)."""
    clip = record_standup(*load_teacher("standup_teacher"), s)
    md.save_clip(clip, DATA / "standup.json")
    sit = md.reverse(md.load_clip(DATA / "standup.json"))
    sit.name = "sitdown.json"
    md.save_clip(sit, DATA / "sitdown.json")
    f = clip.frames
    print(f"standup (the stand-up teacher): {clip.num_frames} frames, base height {f[0, 2]:.3f} -> "
          f"{f[-1, 2]:.3f} m, lowest front wheel centre {wheel_heights(f)[:, :2].min():.3f} m, hind wheels "
          f"at most {hind_lift(f).max():.3f} m off the ground; sitdown = its reversal")



# =========================================================================================
# Strips: five frames of each clip, rendered headless, side by side (data/strips/*.png)
# =========================================================================================
def place(cid, body, frame):
    """Put a pybullet robot into a frame's pose (root pose and the 16 joints)."""
    import pybullet as pb
    sl = md.FRAME_SLICES
    pb.resetBasePositionAndOrientation(body, frame[sl["root_pos"]].tolist(), frame[sl["root_quat"]].tolist(),
                                       physicsClientId=cid)
    for j, v in enumerate(frame[sl["joint_pos"]]):
        pb.resetJointState(body, j, float(v), physicsClientId=cid)


def render_strip(clip: md.Clip, path: Path, table: bool, n: int = 5, width: int = 200, height: int = 150):
    """n frames evenly spread over the clip, seen from the robot's left, one PNG."""
    import pybullet as pb
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    cid = pb.connect(pb.DIRECT)
    try:
        pb.createMultiBody(0, pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=cid), physicsClientId=cid)
        body = pb.loadURDF(str(URDF), physicsClientId=cid)
        if table:             # the env's duck table (EnvConfig defaults) duck_table_dist ahead
            size, clearance = env_aow.EnvConfig().table_size, env_aow.EnvConfig().table_clearance
            duck_table(cid, size, [S.duck_table_dist + size[0] / 2, 0.0, clearance + size[2] / 2],
                       rgba=[0.6, 0.5, 0.4, 1])
        images = []
        for k in np.linspace(0, clip.num_frames - 1, n).round().astype(int):
            f = clip.frames[k]
            place(cid, body, f)
            target = [f[0], f[1], 0.55]
            view = pb.computeViewMatrixFromYawPitchRoll(target, 2.7, 0.0, -8.0, 0.0, 2, physicsClientId=cid)
            proj = pb.computeProjectionMatrixFOV(50, width / height, 0.05, 20, physicsClientId=cid)
            img = pb.getCameraImage(width, height, view, proj, renderer=pb.ER_TINY_RENDERER, physicsClientId=cid)[2]
            images.append(np.asarray(img, dtype=np.uint8).reshape(height, width, 4)[..., :3])
            images.append(np.full((height, 2, 3), 255, np.uint8))           # a white seam
    finally:
        pb.disconnect(cid)
    path.parent.mkdir(parents=True, exist_ok=True)
    plt.imsave(path, np.concatenate(images[:-1], 1))
    return path


def make_strips():
    for path in sorted(DATA.glob("*.json")):
        out = render_strip(md.load_clip(path), STRIPS / (path.stem + ".png"), table=path.stem == "duck")
        print(f"strip {out.relative_to(ROOT)}: {out.stat().st_size // 1024} KB")


# =========================================================================================
# Shell
# =========================================================================================
def ship_teachers(runs: Path = ROOT / "runs", names=TEACHER_NAMES):
    """runs/<teacher>/checkpoint.pt -> data/policies/<teacher>/: policy.pt, policy.json. The
    training-end eval.json stays in runs/: its style row is scored against the clips of before
    `make data` records new ones from this teacher, so score_teachers writes the shipped one."""
    import evaluate
    for name in names:
        checkpoint = runs / name / "checkpoint.pt"
        if not checkpoint.is_file():
            raise RecordError(f"{checkpoint}: train it first (`make teachers`)")
        out = evaluate.export_policy(checkpoint, TEACHERS / name).parent
        stale = out / "eval.json"
        if stale.is_file():                  # the previous teacher's table: not this policy's
            stale.unlink()
            print(f"teacher {name}: removed {os.path.relpath(stale)} (the previous teacher's); "
                  f"`generate.py score` writes this one's")
        print(f"teacher {name}: {os.path.relpath(out)}")


def score_teachers(names=TEACHER_NAMES, robots: int = 32):
    """data/policies/<teacher>/eval.json: each teacher evaluated as the students are, its style
    row against the clips now in data/ (the floor of the style score, EXPERIMENTS teacher-floor)."""
    import evaluate
    for name in names:
        policy = teacher_policy(name)
        # named relative to where it is run from (the repository root under make), so the
        # committed table carries no machine's path
        table = evaluate.evaluate(Path(os.path.relpath(policy)), episodes=robots, out_dir=policy.parent)
        rows = ", ".join(f"{k} {v['nn_distance']:.3f} (AUC {v['auc']:.3f})" for k, v in table["style"].items())
        print(f"teacher {name}: {os.path.relpath(policy.parent / 'eval.json')}, style {rows}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="data/generate.py", description=__doc__.split("\n")[0])
    parser.add_argument("what", nargs="?", default="all",
                        choices=("all", "walk", "duck", "standup", "strips", "score", "ship"),
                        help="ship: copy the trained teachers of runs/ into data/policies/; "
                             "score: their eval.json against the clips in data/ (all ends with it)")
    parser.add_argument("--teacher", action="append", choices=TEACHER_NAMES,
                        help="ship or score only this teacher (repeatable; default: both)")
    args = parser.parse_args(argv)
    if args.teacher and args.what not in ("ship", "score"):
        parser.error("--teacher goes with ship or score only")
    t0 = time.perf_counter()
    try:
        if args.what == "ship":
            ship_teachers(names=args.teacher or TEACHER_NAMES)
        if args.what in ("all", "walk"):
            make_walk()
        if args.what in ("all", "duck"):
            make_duck()
        if args.what in ("all", "standup"):
            make_standup()
        if args.what in ("all", "strips"):
            make_strips()
        if args.what in ("all", "score"):
            score_teachers(names=args.teacher or TEACHER_NAMES)
    except (RecordError, CheckpointError) as err:
        print(f"generate: {err}", file=sys.stderr)
        return 2
    print(f"done in {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
