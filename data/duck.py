"""The duck clip: a trajectory optimised on a kinematic leg model, then tracked in the simulator.

Paper: Vollenweider et al., "Advanced Skills through Multiple Adversarial Motion Priors in
Reinforcement Learning" (arXiv:2203.14912). Sec. III takes the duck's motion data from
"trajectory optimisation, tracked by MPC". Here: knots of the base height and of the wheel
placements, optimised on a kinematic model of the legs read from robot/aow.urdf (numpy,
finite-difference gradients, Adam: DuckProblem, optimise), then tracked in env_aow.py's duck
task by joint PD + static gravity feed-forward + wheel feedback (Tracker) and recorded at
50 Hz (record_duck). `data/generate.py duck`, a step of `make data`, writes data/duck.json.

Left out: an MPC (the tracking law is a fixed-gain controller), uneven ground (the env's
ground is a plane).
Imports: numpy, the standard library and the project's motion_data and env_aow (which brings
torch).

Dimensions: F frames, C = 57 frame columns, J = 16 joints, L = 12 leg joints, n robots,
K optimisation knots, M dense time samples of the optimisation.
"""
from __future__ import annotations

import math
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
import motion_data as md  # noqa: E402  (the project root is on the path only from here on)
import clip_physics  # noqa: E402
import env_aow  # noqa: E402
from env_aow import Q0, WHEEL_RADIUS  # noqa: E402  (q0, r: the env's own)

DATA, URDF = ROOT / "data", ROOT / "robot" / "aow.urdf"
LEGS = md.LEGS
TRUNK_HALF = np.array([0.265, 0.135, 0.12])   # robot/aow.urdf, base box 0.53 x 0.27 x 0.24 / 2


@dataclass
class DuckSettings:
    """How the duck clip is made; each default names its source."""
    dt: float = 0.02
    """recording step (s): one policy step of env_aow.py (legged_gym 0.005 x 4)."""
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
    # the table is env_aow.Tasks' (its defaults are read from there at run time)
    table_dist: float = 1.2
    """m from the base to the table front at reset (inside env_aow's range 1.0-1.5)."""
    speed: float = 0.5
    """m/s cruise speed through the table (chosen: slow enough for the legs to fold)."""
    travel: float = 3.2
    """m driven from the start; the goal is table back + 0.6 = 2.6 m (env_aow goal_behind)."""
    knots: int = 16
    """knots of each optimised trajectory (chosen: about two per second of motion)."""
    margin: float = 0.05
    """m kept between the trunk top and the table's underside (chosen)."""
    x_margin: float = 0.15
    """m before and after the table where the trunk must already be low (chosen)."""
    iters: int = 300
    """Adam iterations (measured here: the cost falls from 5.9e4 to its best, 5.5, at
    iteration 23, which `optimise` keeps; the later iterates overshoot and stay at 7.3-7.7.
    Each takes 2 x 36 + 1 cost evaluations, about 50 ms on one core)."""


S = DuckSettings()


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

    def __init__(self, n: int, env_cfg, s: DuckSettings = S):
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
        target = q_ref[:, L] + gravity_torques(q_ref, self.mass) / cfg.control.kp + self.integral - s.leg_damp * qd[:, L]
        a = np.zeros((len(f), 16))
        a[:, L] = (target - Q0[L]) / cfg.control.action_scale                      # q_t = q0 + 0.5 a
        x_ref = wheel_positions_b(q_ref).reshape(-1, 4, 3)[..., 0]          # (n, 4)
        x_now = f[:, sl["wheel_pos_b"]].reshape(-1, 4, 3)[..., 0]
        side = np.array([1.0, -1.0, 1.0, -1.0])                             # left +y, right -y
        ground = (np.asarray(v_ref)[:, None] - side * np.asarray(yaw_ref)[:, None] * self.half_track
                  + s.wheel_kx * (x_ref - x_now) + (0 if xdot_ref_b is None else xdot_ref_b))
        shank = f[:, sl["ang_vel_b"]][:, 1:2] + qd[:, [1, 5, 9, 13]] + qd[:, [2, 6, 10, 14]]
        a[:, md.WHEEL_JOINTS] = (ground / WHEEL_RADIUS - shank) / cfg.control.wheel_vel_scale
        return a


def make_env(task: int, n: int, **overrides):
    """An in-process env_aow world of n robots of one task (env_aow.TASK_*), without reset noise."""
    weights = tuple(1.0 if i == task else 0.0 for i in range(env_aow.NUM_TASKS))
    cfg = env_aow.env_config(num_envs=n, num_workers=0, task_weights=weights, episode_s=60.0,
                            reset_joint_noise=0.0, reset_vel_noise=0.0, **overrides)
    return env_aow.AowEnv(cfg)


def step_env(env, a):
    import torch
    _, _, dones, extras = env.step(torch.as_tensor(a, dtype=torch.float32))
    return dones.numpy(), extras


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


def duck_plan_x(s: DuckSettings = S):
    """The base's forward motion: min-jerk ramps of 1 s to duck_speed and back to rest.
    -> t (M,), x (M,), v (M,)"""
    ramp = 1.0
    T = s.travel / s.speed + ramp                          # each ramp covers v ramp / 2
    t = np.arange(int(round(T / s.dt)) + 1) * s.dt
    smooth = lambda u: np.clip(u, 0, 1) ** 3 * (10 - 15 * np.clip(u, 0, 1) + 6 * np.clip(u, 0, 1) ** 2)
    v = s.speed * (smooth(t / ramp) - smooth((t - T + ramp) / ramp))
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

    def __init__(self, env_cfg, s: DuckSettings = S):
        self.s = s
        self.t, self.x, self.v = duck_plan_x(s)
        self.B = bspline_basis(len(self.t), s.knots)                  # (M, K - 4)
        front = s.table_dist
        back = front + env_cfg.tasks.table_size[0]
        self.table = (front, back, env_cfg.tasks.table_clearance)
        reach = TRUNK_HALF[0] + s.x_margin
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
        gap = h + TRUNK_HALF[2] - (z_table - self.s.margin)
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


def plan_duck(env_cfg, s: DuckSettings = S):
    """Solve the duck problem. -> problem, z, h (M,), q (M, J), cost history"""
    prob = DuckProblem(env_cfg, s)
    z, hist = optimise(prob.cost, np.zeros(3 * prob.B.shape[1]), s.iters)
    h, q, _ = prob.unpack(z)
    return prob, z, h, q, hist


def record_duck(s: DuckSettings = S):
    """Optimise, then track the plan in env_aow.py's duck task and record it. -> Clip, info"""
    env = make_env(env_aow.TASK_DUCK, 1, table_dist=(s.table_dist, s.table_dist))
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


def make_duck(s: DuckSettings = S):
    clip, info = record_duck(s)
    path = md.save_clip(clip_physics.check_physics(clip), DATA / "duck.json")   # motion the robot can make
    top = info["table"][2] - TRUNK_HALF[2]
    print(f"duck: cost {info['cost0']:.1f} -> {info['cost']:.3f} "
          + ", ".join(f"{k} {v:.3g}" for k, v in info["terms"].items()))
    print(f"duck: base height min {info['h_plan_min']:.3f} m planned, {info['h_sim_min']:.3f} m in the sim "
          f"(trunk clears the table below {top:.3f} m); table touched: {info['touched']}; {clip.num_frames} frames")
    return path
