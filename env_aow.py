"""The batched PyBullet world of the wheeled ANYmal ("AoW"): robots, tasks, task rewards.

Paper: Vollenweider et al., arXiv:2203.14912. Sec. III: the 16-DOF robot, tasks walk, duck,
stand-up weighted [1, 1, 5], phi(s) in R^50 (motion_data.phi, never re-defined here). Tables I,
II: the task rewards. Sec. III-B: zero task reward for a buffer after the sit command. Sec.
II-B: one-hot style selector c_s in the observation. Sec. III-C: joint-velocity termination,
random and timed pushes, an actuator model for the legs.

rsl_rl VecEnv manner: step(actions) -> (obs, rewards, dones, extras), torch at the interface,
numpy inside, in DIRECT Bullet worlds (class World) of <= robots_per_world robots spread over
num_workers processes (0: this one). One step = one policy step at 50 Hz = 4 physics steps of
0.005 s (legged_gym). Legs: PD in TORQUE_CONTROL every physics step, tau = kp (q0 + 0.5 a - q)
- kd qd, clipped to 80 Nm. Wheels: target wheel_vel_scale * a, Bullet's implicit velocity motor.

Observation (O = 63), in this order, with its scale:
  cols  0- 2  base linear velocity, base frame   x 2      cols 12-23  leg q - q0           x 1
  cols  3- 5  base angular velocity, base frame  x 0.25   cols 24-39  16 joint velocities  x 0.05
  cols  6- 8  gravity direction, base frame      x 1      cols 40-55  last actions         x 1
  cols  9-11  command (vx, vy, yaw rate)  x (2, 2, 0.25)  cols 56-59  style selector c_s (one-hot)
  cols 60-62  duck only, else 0: x_goal - x, x_table_front - x, x_table_back - x (world x, m)

Rewards: each term is weight * value * dt (legged_gym, reward_dt_scale); extras["rew_terms"]:
the weighted terms, extras["rew_masks"]: where each applies. Choices: at table1_terms, table2_terms.
Two duck options beyond the paper, off by default: `table`, a term while the robot touches its
table (with table_terminates off), and duck_cmd_vx, a forward command with Table I's tracking.
Terminations: trunk or hip on the ground; thigh or shank on the ground (walk and duck); the
duck table touched (table_terminates); a joint faster than its limit (Sec. III-C); time-out
(flagged apart in extras["time_outs"]). extras["state"]["phase"]: -1 walking prefix, 0 before
the first stand, 1 after it, 2 from the sit command on (walk and duck robots stay at 0).
extras["prefix_ends"]: the last step of a walking prefix (the next one is under the task's
selector); the training loop may end the walk's returns there (multiamp.py, cut_prefix_returns).

Left out: rough terrain and its curriculum (a plane; see World._derive), the learned actuator
network (a first-order lag with latency stands in), GPU simulation.
Imports: numpy, torch (interface only), pybullet, the standard library, motion_data (phi).
Dimensions: N robots, n of one world, O = 63 obs, A = J = 16 actions/joints, L = 12 leg joints,
P = 50 phi columns, C = 57 motion-frame columns.
"""
from __future__ import annotations

import functools
import math
import multiprocessing as mp
import os
import signal
import sys
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pybullet as pb
import torch

from motion_data import phi, PHI_DIM, FRAME_DIM, FRAME_SLICES, JOINT_NAMES, LEG_JOINTS, WHEEL_JOINTS

URDF = Path(__file__).resolve().parent / "robot" / "aow.urdf"
NUM_OBS, NUM_ACTIONS = 63, 16
# legged_gym default pose, joint order LF RF LH RH x (HAA HFE KFE WHEEL)
Q0 = np.array([0, .4, -.8, 0, 0, .4, -.8, 0, 0, -.4, .8, 0, 0, -.4, .8, 0], dtype=np.float64)
Q0_LEG = Q0[LEG_JOINTS]                                      # (L,)
HAA = np.array([0, 4, 8, 12])                                # Table II shoulders: the HAA joints
HIND_LEG = np.array([8, 9, 10, 12, 13, 14])                  # q_hl of Table II: six hind-leg joints
FRONT_WHEELS = np.array([3, 7])
# columns of World.ground: 0 the base, 1 + i the child link of joint i
TRUNK_COLS, LEG_COLS = [0, 1, 5, 9, 13], [2, 3, 6, 7, 10, 11, 14, 15]   # base + hips; thighs, shanks
WHEEL_RADIUS = 0.1                                            # robot/aow.urdf
STAND_ALPHA = math.radians(15.0)                              # "standing": alpha < 15 deg


@dataclass
class EnvConfig:
    """Settings of the AoW environment; each default names its source."""
    num_envs: int = 64                      # paper 4096 on GPU; a CPU-sized default
    num_workers: int = field(default_factory=lambda: min(2, os.cpu_count() or 1))  # one per core
    seed: int = 0                           # same seed and settings: same trajectories
    task_weights: tuple = (1.0, 1.0, 5.0)   # paper Sec. III: walk, duck, stand-up
    episode_s: float = 10.0                 # legged_gym 20 s; shortened for CPU roll-outs
    cmd_vx: tuple = (-1.0, 1.0)             # legged_gym lin_vel_x
    cmd_vy: tuple = (0.0, 0.0)              # 0: wheels cannot roll sideways (legged_gym +-1)
    cmd_yaw: tuple = (-1.0, 1.0)            # legged_gym ang_vel_yaw
    cmd_resample_s: float = 10.0            # legged_gym resampling_time
    nav_vx: tuple = (-0.5, 0.5)             # two-wheel driving command (chosen here)
    nav_yaw: tuple = (-0.5, 0.5)            # (chosen here)
    sit_time_s: tuple = (5.0, 7.0)          # sit command time in a stand-up episode (here)
    sit_buffer_s: float = 1.0               # paper Sec. III-B "predefined time" (chosen)
    walk_prefix_s: tuple = (0.0, 0.0)       # duck/stand-up episodes may start walking (off)
    walk_prefix_vx: float = 0.5             # forward command while walking the prefix
    table_clearance: float = 0.62           # duck table underside; trunk top at rest 0.73 m, measured
    table_size: tuple = (0.8, 1.2, 0.05)    # x length, y width, thickness (m), chosen
    table_dist: tuple = (1.0, 1.5)          # base -> table front at reset (m), chosen
    goal_behind: float = 0.6                # goal x = table back + this (m), chosen
    duck_cmd_vx: float = 0.0                # > 0: duck robots see the command (this, 0, 0) until
                                            # past the goal, and get Table I's tracking terms (not
                                            # in the paper: multiamp.py CPU_ENV)
    table_terminates: bool = True           # touching the table ends the episode
    kp: float = 80.0                        # legged_gym anymal_c stiffness
    kd: float = 2.0                         # legged_gym anymal_c damping
    action_scale: float = 0.5               # legged_gym anymal_c
    clip_actions: float = 10.0              # legged_gym clips at 100; 10 is ample here
    leg_torque_limit: float = 80.0          # ANYmal C URDF effort
    wheel_vel_scale: float = 10.0           # rad/s per action unit: 1 m/s at r = 0.1 m
    wheel_torque_limit: float = 40.0        # robot/README.md
    actuator_model: bool = False            # Sec. III-C stand-in: lag + latency on leg torque
    actuator_tau_s: float = 0.01            # first-order torque lag time constant (chosen)
    actuator_latency_steps: int = 1         # physics steps of command delay (chosen)
    joint_vel_termination: bool = True      # paper Sec. III-C
    leg_vel_limit: float = 20.0             # URDF 7.5 ends 85 % of steps at random actions of std 1
    wheel_vel_limit: float = 30.0           # robot/README.md
    pushes: bool = False                    # random base-velocity kicks (Sec. III-C)
    push_interval_s: float = 15.0           # legged_gym
    push_vel: float = 1.0                   # legged_gym max_push_vel_xy
    timed_pushes: bool = False              # a kick when alpha first falls below timed_push_alpha
    timed_push_alpha_deg: float = 45.0      # the critical phase of the stand-up (chosen)
    randomize_friction: bool = False        # wheels' friction, drawn per episode
    friction_range: tuple = (0.5, 1.25)     # legged_gym
    randomize_payload: bool = False         # mass added to the base, per episode
    payload_range: tuple = (-5.0, 5.0)      # legged_gym added_mass_range (kg)
    reset_joint_noise: float = 0.1          # U(+-) rad on the leg joints around q0 (chosen)
    reset_vel_noise: float = 0.1            # U(+-) m/s, rad/s on the base velocity (chosen)
    # Table I / II, and `table` (not in the paper, 0 here): 1 while a duck robot touches its
    # table, for training with table_terminates off (multiamp.py CPU_ENV). dof_acc -1e-4
    # dominates early: -0.52 per step at random actions of std 0.3
    # against +0.03 for a perfect lin_vel (measured here; legged_gym uses -2.5e-7)
    weights: dict = field(default_factory=lambda: dict(     # in the order of TERMS
        torque=-1e-4, dof_vel=-1e-4, dof_acc=-1e-4, lin_vel=1.5, ang_vel=1.5, duck=2.0, table=0.0,
        alpha=2.0, height=3.0, feet=-2.0, wheels=-0.003, shoulder=-1.0, stand_pose=1.0,
        track_lin=2.0, track_ang=2.0, un_stand=-3.0, sit_down=2.65, sit_dof_vel=-0.015,
        sit_dof_pos=3.0))
    reward_dt_scale: bool = True            # legged_gym multiplies reward scales by dt
    solver_iterations: int = 20             # REFERENCE.md sec. 5: fewer make the robot sag
    wheel_friction: float = 1.0             # x ground 1.0; Bullet's 0.5 x 0.5 let the legs splay
    wheel_lateral_friction: float = 1.0     # x wheel_friction along the axle (Bullet's anisotropic
                                            # friction). 0.3 lets a scripted skid turn reach 0.83
                                            # rad/s (1.0: 0.18, then a fall), but walk_only did no
                                            # better with it (measured, README): 1.0, isotropic
    robots_per_world: int = 32              # Bullet's solver slows past ~32 per world: measured


OBS_SCALES = np.concatenate([[2.0] * 3, [0.25] * 3, [1.0] * 3, [2.0, 2.0, 0.25], [1.0] * 12,
                             [0.05] * 16, [1.0] * 16, [1.0] * 4, [1.0] * 3])       # (O,)
TERMS = tuple(EnvConfig().weights)                            # the reward terms, in order


def rot_matrix(quat: np.ndarray) -> np.ndarray:
    """World-from-base rotation matrices of xyzw quaternions. (n, 4) -> (n, 3, 3)"""
    x, y, z, w = quat.T
    r = np.empty((len(quat), 3, 3))
    r[:, 0, 0], r[:, 0, 1], r[:, 0, 2] = 1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)
    r[:, 1, 0], r[:, 1, 1], r[:, 1, 2] = 2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)
    r[:, 2, 0], r[:, 2, 1], r[:, 2, 2] = 2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)
    return r


def alpha_angle(rot: np.ndarray) -> np.ndarray:
    """alpha = angle(base x axis, world z axis): pi/2 on four wheels, 0 standing on the hind
    wheels; base x in world is rot[:, :, 0]. (n,)"""
    return np.arccos(np.clip(rot[:, 2, 0], -1.0, 1.0))


def table1_terms(tau, qd, qd_prev, dt, cmd, lin_b, ang_b, goal_dx):
    """Table I, unweighted. All tasks, over all 16 joints (tau: 12 leg PD + 4 wheel motor
    torques): ||tau||^2, ||qd||^2, ||qdd||^2 with qdd = (qd - qd_prev) / dt. Locomotion:
    exp(-||v_cmd,xy - v_xy||^2 / 0.25), exp(-(w_cmd - w_z)^2 / 0.25) (the table omits the minus
    signs). Ducking: exp(-0.8 |x_goal - x|) (the table's e^{+0.8|.|} grows with the distance)."""
    return {"torque": np.sum(tau**2, 1), "dof_vel": np.sum(qd**2, 1),
            "dof_acc": np.sum(((qd - qd_prev) / dt) ** 2, 1),
            "lin_vel": np.exp(-np.sum((cmd[:, :2] - lin_b[:, :2]) ** 2, 1) / 0.25),
            "ang_vel": np.exp(-(cmd[:, 2] - ang_b[:, 2]) ** 2 / 0.25),
            "duck": np.exp(-0.8 * np.abs(goal_dx))}


def table2_terms(alpha, height, f, s, q, qd, cmd, lin_b, ang_b):
    """Table II stand-up, navigation and sit-down terms, unweighted. f, s: (n,) 0/1 floats."""
    return {
        "alpha": (math.pi / 2 - alpha) / (math.pi / 2),           # (pi/2 - alpha) / (pi/2)
        "height": height,                                        # p_z
        "feet": f,                                               # f
        "wheels": np.sum(qd[:, FRONT_WHEELS] ** 2, 1) * (1 - f),  # sum qd_fw^2 (1 - f)
        "shoulder": np.sum(q[:, HAA] ** 2, 1),                    # ||q_shoulder||^2
        "stand_pose": np.exp(-0.1 * np.sum((q[:, HIND_LEG] - Q0[HIND_LEG]) ** 2, 1)),
        # exp(-4 ||xdot_des + pdot_local,z||^2) s: standing, the base z axis points backwards
        "track_lin": np.exp(-4 * (cmd[:, 0] + lin_b[:, 2]) ** 2) * s,
        # exp(-4 ||w_des - w_local,x||^2) s: standing, the base x axis is the yaw axis
        "track_ang": np.exp(-4 * (cmd[:, 2] - ang_b[:, 0]) ** 2) * s,
        "un_stand": np.maximum((math.pi / 2 - alpha) / (math.pi / 2) * 3, 0),
        "sit_down": np.minimum(alpha, math.pi / 2) / (math.pi / 2),
        "sit_dof_vel": np.sum(qd**2, 1),
        # exp(-0.5 ||q0 - q||^2) alpha / (pi/2), q without wheels
        "sit_dof_pos": np.exp(-0.5 * np.sum((Q0_LEG - q[:, LEG_JOINTS]) ** 2, 1)) * alpha / (math.pi / 2)}


def check_config(cfg: EnvConfig) -> None:
    """Refuse impossible settings with a message naming the field."""
    w = np.asarray(cfg.task_weights, dtype=float).reshape(-1)
    for bad, msg in ((w.shape != (3,), "task_weights needs 3 weights (walk, duck, standup)"),
                     ((w < 0).any() or w.sum() <= 0, "task_weights must be >= 0, not all zero"),
                     (cfg.num_envs < (w > 0).sum(), "num_envs is below the number of weighted tasks"),
                     (not 0 <= cfg.num_workers <= cfg.num_envs, "num_workers must be in [0, num_envs]"),
                     (w.shape == (3,) and w[2] > 0 and cfg.walk_prefix_s[1] + cfg.sit_time_s[1]
                      + cfg.sit_buffer_s >= cfg.episode_s, "walk prefix + sit time + buffer >= episode_s"),
                     (set(cfg.weights) != set(TERMS), f"weights must name exactly the terms {TERMS}")):
        if bad:
            raise ValueError(f"EnvConfig: {msg} (task_weights {cfg.task_weights}, num_envs {cfg.num_envs})")


def task_counts(num_envs: int, weights) -> np.ndarray:
    """Robots per task in proportion to weights (largest remainders), >= 1 per weighted task."""
    w = np.asarray(weights, dtype=float)
    exact = num_envs * w / w.sum()
    n = np.floor(exact).astype(int)
    n[np.argsort(n - exact)[: num_envs - n.sum()]] += 1
    while ((w > 0) & (n == 0)).any():                          # a weighted task gets one robot
        n[np.argmax(n)] -= 1
        n[np.flatnonzero((w > 0) & (n == 0))[0]] += 1
    return n


class Bullet:
    """pybullet's functions bound to one DIRECT physics client (no physicsClientId noise)."""

    def __init__(self):
        self.cid = pb.connect(pb.DIRECT)

    def __getattr__(self, name):                     # runs once per name, then the attribute
        setattr(self, name, functools.partial(getattr(pb, name), physicsClientId=self.cid))
        return getattr(self, name)


def check_urdf(path: Path) -> None:
    """Load the robot once; a missing or malformed file raises naming it."""
    if not Path(path).is_file():
        raise FileNotFoundError(f"robot description {path} not found (robot/README.md)")
    p = Bullet()
    try:
        body = p.loadURDF(str(path))
        names = tuple(p.getJointInfo(body, j)[1].decode() for j in range(p.getNumJoints(body)))
    except pb.error as e:
        raise RuntimeError(f"robot description {path} is malformed: {e}") from None
    finally:
        pb.disconnect(p.cid)
    if names != JOINT_NAMES:
        raise RuntimeError(f"robot description {path}: joints {names} differ from {JOINT_NAMES}")


# ======================= One Bullet world holding n robots (in a worker process, or in this one)
class World:
    """n robots (global indices ids, tasks 0 walk / 1 duck / 2 stand-up) in one DIRECT world."""

    PHYS_DT, DECIMATION = 0.005, 4                           # legged_gym sim dt, decimation

    def __init__(self, cfg: EnvConfig, ids, tasks, seed):
        self.cfg, self.ids, self.tasks = cfg, np.asarray(ids), np.asarray(tasks)
        self.rng = np.random.default_rng(seed)
        self.n, self.dt = n, dt = len(ids), self.PHYS_DT * self.DECIMATION
        p = self.p = Bullet()
        p.setGravity(0, 0, -9.81)
        p.setPhysicsEngineParameter(fixedTimeStep=self.PHYS_DT, numSolverIterations=cfg.solver_iterations,
                                    enableConeFriction=0)    # pyramid friction: ~30 % faster, measured
        self.plane = p.createMultiBody(0, p.createCollisionShape(pb.GEOM_PLANE))
        p.changeDynamics(self.plane, -1, lateralFriction=1.0)
        # collision groups: ground 1, robots 2 (not in their own mask), j-th duck table 4 << j % 29
        p.setCollisionFilterGroupMask(self.plane, -1, 1, 0x7FFFFFFF)
        cols = int(math.ceil(math.sqrt(cfg.num_envs)))                # robots 6 m apart on a grid
        self.origin = 6.0 * np.stack([self.ids % cols, self.ids // cols, 0 * self.ids], 1)  # (n, 3)
        self.bodies, self.tables = [], np.full(n, -1)
        half = np.asarray(cfg.table_size) / 2
        for k in range(n):
            b = p.loadURDF(str(URDF), self.origin[k] + [0, 0, 1], flags=pb.URDF_USE_INERTIA_FROM_FILE)
            bit = 1 << (2 + int((self.tasks[:k] == 1).sum()) % 29) if self.tasks[k] == 1 else 0
            if bit:
                self.tables[k] = p.createMultiBody(0, p.createCollisionShape(pb.GEOM_BOX, halfExtents=half),
                                                   p.createVisualShape(pb.GEOM_BOX, halfExtents=half))
                p.setCollisionFilterGroupMask(int(self.tables[k]), -1, bit, 2)
            for j in range(-1, 16):
                p.changeDynamics(b, j, linearDamping=0, angularDamping=0)   # Bullet default 0.04
                p.setCollisionFilterGroupMask(b, j, 2, 1 | bit)
            # TORQUE_CONTROL needs Bullet's default velocity motors switched off first
            p.setJointMotorControlArray(b, list(range(16)), pb.VELOCITY_CONTROL, forces=[0] * 16)
            self.bodies.append(b)
        self.base_mass = p.getDynamicsInfo(self.bodies[0], -1)[0]
        self.robot_of = np.full(p.getNumBodies() + 1, -1)          # Bullet body id -> robot k
        self.robot_of[self.bodies] = np.arange(n)
        self.max_steps, f0 = int(round(cfg.episode_s / dt)), np.zeros
        # per-robot episode variables (steps counted from the episode start)
        self.ep_step, self.sit_step, self.prefix, self.stand_steps = f0((4, n), int)
        self.stood, self.pushed, self.table_c = f0((3, n), bool)
        self.cmd_base, self.goal_x, self.table_x = f0((n, 3)), f0(n), f0((n, 2))
        self.last_a, self.qd_prev, self.tau = f0((3, n, 16))
        self.drive_hist, self.drive_tau = f0((cfg.actuator_latency_steps + 1, n, 12)), f0((n, 12))
        # the state as read from Bullet; ground[k, 1 + i]: link i touches the ground (0: base)
        self.pos, self.quat, self.lin_w, self.ang_w = f0((n, 3)), f0((n, 4)), f0((n, 3)), f0((n, 3))
        self.q, self.qd, self.wheel_w = f0((n, 16)), f0((n, 16)), f0((n, 4, 3))
        self.ground = f0((n, 17), bool)
        # banks: task -> (frames, prob); CPU seconds (thread_time) in stepSimulation, in step
        self.banks, self.sim_time, self.busy_time, self.pd_time, self.read_time = {}, 0.0, 0.0, 0.0, 0.0

    def _read(self, idx, contacts=True):
        """Bullet -> numpy for robots idx: base pose and velocity, joints, wheels, contacts."""
        p, idx = self.p, np.asarray(idx, dtype=int)
        bodies = [self.bodies[k] for k in idx]
        base = [p.getBasePositionAndOrientation(b) for b in bodies]
        vel = [p.getBaseVelocity(b) for b in bodies]
        # per robot: 16 joint states (q, qd, reaction forces, motor torque), transposed by zip
        js = [tuple(zip(*p.getJointStates(b, range(16)))) for b in bodies]
        ws = [p.getLinkStates(b, WHEEL_JOINTS.tolist()) for b in bodies]
        self.pos[idx], self.quat[idx] = [x[0] for x in base], [x[1] for x in base]
        self.lin_w[idx], self.ang_w[idx] = [x[0] for x in vel], [x[1] for x in vel]
        j = np.array([(r[0], r[1], r[3]) for r in js])                       # (n, 3, 16)
        self.q[idx], self.qd[idx] = j[:, 0], j[:, 1]
        self.tau[idx[:, None], WHEEL_JOINTS] = j[:, 2, WHEEL_JOINTS]       # the velocity motors' torque
        self.wheel_w[idx] = [[s[0] for s in r] for r in ws]
        self.ground[idx], self.table_c[idx] = False, False
        if contacts:
            # one call for the whole world: rows (body A, body B, link A, link B), read both ways
            c = np.array([cp[1:5] for cp in p.getContactPoints()], dtype=np.int64).reshape(-1, 4)
            for body, other, link in ((c[:, 0], c[:, 1], c[:, 2]), (c[:, 1], c[:, 0], c[:, 3])):
                k = self.robot_of[body]                                      # -1: not a robot
                mine = (k >= 0) & np.isin(k, idx)
                k, other, link = k[mine], other[mine], link[mine]
                ground = other == self.plane
                self.ground[k[ground], link[ground] + 1] = True
                self.table_c[k[other == self.tables[k]]] = True
        self._derive()

    def _derive(self):
        """Base-frame quantities, alpha, contact flags and phi(s) of the current state."""
        self.rot = rot_matrix(self.quat)                                     # (n, 3, 3)
        rt = self.rot.transpose(0, 2, 1)                                     # base-from-world
        self.lin_b = np.einsum("nij,nj->ni", rt, self.lin_w)                 # (n, 3)
        self.ang_b = np.einsum("nij,nj->ni", rt, self.ang_w)
        self.grav_b = -self.rot[:, 2, :]                                     # R^T (0, 0, -1)
        self.height = self.pos[:, 2]             # (n,) flat ground at z = 0 (terrain: subtract here)
        self.wheel_b = np.einsum("nij,nkj->nki", rt, self.wheel_w - self.pos[:, None]).reshape(self.n, 12)
        self.alpha = alpha_angle(self.rot)
        self.base_c, self.leg_c = self.ground[:, TRUNK_COLS].any(1), self.ground[:, LEG_COLS].any(1)
        self.front_c = self.ground[:, FRONT_WHEELS + 1].any(1)       # f: a front wheel on the ground
        # s: alpha < 15 deg, not f, and on the hind WHEELS: a thigh or shank on the ground is
        # kneeling (a stand-up policy found it: base 0.36 m high, and no way to sit from there)
        self.standing = (self.alpha < STAND_ALPHA) & ~self.front_c & ~self.leg_c
        self.phi = phi(self.height, self.quat, self.lin_b, self.ang_b, self.q, self.qd, self.wheel_b)

    def _style(self, k):
        """Style index of the selector after k steps of the episode. (n,)"""
        style = np.where((self.tasks == 2) & (k >= self.sit_step), 3, self.tasks)
        return np.where(k < self.prefix, 0, style)

    def _command(self, k):
        """(vx, vy, yaw) in the observation after k steps. (n, 3)"""
        cmd = self.cmd_base.copy()
        cmd[(self.tasks == 2) & (k >= self.sit_step)] = 0.0           # navigation ends on "sit"
        cmd[(self.tasks == 1) & (self.pos[:, 0] < self.goal_x), 0] = self.cfg.duck_cmd_vx
        cmd[k < self.prefix] = (self.cfg.walk_prefix_vx, 0.0, 0.0)
        return cmd

    def _sample_commands(self, idx):
        c, u = self.cfg, self.rng.uniform
        for k in idx:
            self.cmd_base[k] = ((u(*c.cmd_vx), u(*c.cmd_vy), u(*c.cmd_yaw)), (0, 0, 0),
                                (u(*c.nav_vx), 0, u(*c.nav_yaw)))[self.tasks[k]]

    def _obs(self):
        duck, x = self.tasks == 1, self.pos[:, 0]
        d = np.stack([self.goal_x - x, self.table_x[:, 0] - x, self.table_x[:, 1] - x], 1) * duck[:, None]
        obs = np.concatenate([self.lin_b, self.ang_b, self.grav_b, self._command(self.ep_step),
                              self.q[:, LEG_JOINTS] - Q0_LEG, self.qd, self.last_a,
                              np.eye(4)[self._style(self.ep_step)], d], 1) * OBS_SCALES
        return obs.astype(np.float32)                                        # (n, O)

    def reset(self, idx):
        """New episodes for robots idx; (n, O) observations of every robot."""
        cfg, p, r, dt, s = self.cfg, self.p, self.rng, self.dt, FRAME_SLICES
        for k in idx:
            b, task, o = self.bodies[k], self.tasks[k], self.origin[k]
            rsi = task in self.banks and r.random() < self.banks[task][1]
            if rsi:  # reference-state init: a random frame of the bank, placed at this origin
                f = self.banks[task][0][r.integers(len(self.banks[task][0]))]
                quat, q, qd, z = f[s["root_quat"]], f[s["joint_pos"]], f[s["joint_vel"]], f[2]
                rot = rot_matrix(quat[None])[0]
                lin, ang = rot @ f[s["lin_vel_b"]], rot @ f[s["ang_vel_b"]]
            else:
                quat, z, qd = np.array([0.0, 0, 0, 1]), 0.0, np.zeros(16)
                q = Q0 + r.uniform(-1, 1, 16) * cfg.reset_joint_noise * (np.arange(16) % 4 != 3)
                lin, ang = r.uniform(-1, 1, (2, 3)) * cfg.reset_vel_noise
            p.resetBasePositionAndOrientation(b, o + [0, 0, 2], quat)
            p.resetJointStatesMultiDof(b, list(range(16)), [[v] for v in q], [[v] for v in qd])
            # lift the base so that the lowest wheel starts 5 mm above the ground
            wz = min(w[0][2] for w in p.getLinkStates(b, WHEEL_JOINTS.tolist(), 0, 1))
            p.resetBasePositionAndOrientation(b, o + [0, 0, max(z, 2 - wz + WHEEL_RADIUS + 0.005)], quat)
            p.resetBaseVelocity(b, lin, ang)
            mu = r.uniform(*cfg.friction_range) if cfg.randomize_friction else cfg.wheel_friction
            for w in WHEEL_JOINTS:                                       # x ground: Bullet's product
                p.changeDynamics(b, int(w), lateralFriction=mu,          # along the axle (local y): less
                                 anisotropicFriction=[1.0, cfg.wheel_lateral_friction, 1.0])
            extra = r.uniform(*cfg.payload_range) if cfg.randomize_payload else 0.0
            p.changeDynamics(b, -1, mass=self.base_mass + extra)
            pre = self.prefix[k] = int(round(r.uniform(*cfg.walk_prefix_s) / dt)) \
                if task > 0 and not rsi else 0                       # no walking from a bank frame
            self.sit_step[k] = pre + int(round(r.uniform(*cfg.sit_time_s) / dt)) if task == 2 else 1 << 30
            if task == 1:
                front = o[0] + r.uniform(*cfg.table_dist) + pre * dt * cfg.walk_prefix_vx
                self.table_x[k] = front, front + cfg.table_size[0]
                self.goal_x[k] = self.table_x[k, 1] + cfg.goal_behind
                centre = [front + cfg.table_size[0] / 2, o[1], cfg.table_clearance + cfg.table_size[2] / 2]
                p.resetBasePositionAndOrientation(int(self.tables[k]), centre, [0, 0, 0, 1])
        idx = np.asarray(idx, dtype=int)
        self.ep_step[idx] = self.stand_steps[idx] = 0
        self.stood[idx] = self.pushed[idx] = False
        self.last_a[idx] = self.drive_tau[idx] = self.drive_hist[:, idx] = 0.0
        self._sample_commands(idx)
        self._read(idx, contacts=False)                 # contacts of a teleported body are stale
        self.qd_prev[idx] = self.qd[idx]
        return self._obs()

    def _physics(self, a):
        """Wheel velocity targets, then DECIMATION physics steps with the leg PD recomputed
        before each one (TORQUE_CONTROL). a: (n, A) clipped actions."""
        cfg, p, n, bodies = self.cfg, self.p, self.n, self.bodies
        legs, lim = LEG_JOINTS.tolist(), cfg.leg_torque_limit
        q_target = Q0_LEG + cfg.action_scale * a[:, LEG_JOINTS]                   # (n, L)
        for b, w in zip(bodies, (cfg.wheel_vel_scale * a[:, WHEEL_JOINTS]).tolist()):
            p.setJointMotorControlArray(b, WHEEL_JOINTS.tolist(), pb.VELOCITY_CONTROL, targetVelocities=w,
                                        forces=[cfg.wheel_torque_limit] * 4)
        get, put, step = p.getJointStates, p.setJointMotorControlArray, p.stepSimulation
        gain = self.PHYS_DT / (cfg.actuator_tau_s + self.PHYS_DT)
        for i in range(self.DECIMATION):
            if i == 0:      # the state _read at the end of the last step (a push moves the base only)
                q, qd = self.q[:, LEG_JOINTS], self.qd[:, LEG_JOINTS]
            else:
                q, qd = np.array([tuple(zip(*get(b, legs)))[:2] for b in bodies]).transpose(1, 0, 2)
            # tau = kp (q0 + 0.5 a - q) - kd qd, clipped to the drive's limit
            tau = np.clip(cfg.kp * (q_target - q) - cfg.kd * qd, -lim, lim)
            if cfg.actuator_model:
                # drive stand-in: the command arrives latency steps late, then a first-order lag
                self.drive_hist = np.concatenate([tau[None], self.drive_hist[:-1]])
                tau = self.drive_tau = self.drive_tau + gain * (self.drive_hist[-1] - self.drive_tau)
            for b, t in zip(bodies, tau.tolist()):
                put(b, legs, pb.TORQUE_CONTROL, forces=t)
            t0 = time.thread_time()
            step()
            self.sim_time += time.thread_time() - t0
        self.tau[:, LEG_JOINTS] = tau

    def _pushes(self):
        """Sec. III-C: kicks every push_interval_s; one when alpha first falls below the threshold."""
        cfg, u = self.cfg, self.rng.uniform
        every = int(round(cfg.push_interval_s / self.dt))
        kick = cfg.pushes & (self.ep_step > 0) & (self.ep_step % every == 0)
        if cfg.timed_pushes:
            crit = (self.tasks == 2) & ~self.pushed & (np.degrees(self.alpha) < cfg.timed_push_alpha_deg)
            self.pushed |= crit
            kick |= crit
        for k in np.flatnonzero(kick):
            v = self.lin_w[k] + np.append(u(-cfg.push_vel, cfg.push_vel, 2), 0.0)
            self.p.resetBaseVelocity(self.bodies[k], v.tolist(), self.ang_w[k].tolist())

    def _rewards(self, k, prefix):
        """Weighted task-reward terms of the transition taken at step k (dicts (n,)), its command."""
        cfg, t = self.cfg, self.tasks
        sit = (t == 2) & (k >= self.sit_step) & ~prefix
        # Sec. III-B: zero task reward for sit_buffer_s after the sit command (penalties too)
        buffer = sit & (k < self.sit_step + int(round(cfg.sit_buffer_s / self.dt)))
        stand = (t == 2) & ~sit & ~prefix
        cmd = self._command(k)
        s, f = self.standing.astype(float), self.front_c.astype(float)
        q, qd, lin, ang, goal_dx = self.q, self.qd, self.lin_b, self.ang_b, self.goal_x - self.pos[:, 0]
        values = {**table1_terms(self.tau, qd, self.qd_prev, self.dt, cmd, lin, ang, goal_dx),
                  **table2_terms(self.alpha, self.height, f, s, q, qd, cmd, lin, ang),
                  "table": self.table_c.astype(float)}
        walk, nav, after = (t == 0) | prefix, stand & self.standing, sit & ~buffer
        walk |= (t == 1) & (cfg.duck_cmd_vx > 0)                    # duck robots track theirs
        masks = {"torque": ~buffer, "dof_vel": ~buffer, "dof_acc": ~buffer, "lin_vel": walk,
                 "ang_vel": walk, "duck": (t == 1) & ~prefix, "table": (t == 1) & ~prefix,
                 "track_lin": nav, "track_ang": nav,
                 **dict.fromkeys(("alpha", "height", "feet", "wheels", "shoulder", "stand_pose"), stand),
                 **dict.fromkeys(("un_stand", "sit_down", "sit_dof_vel", "sit_dof_pos"), after)}
        scale = self.dt if cfg.reward_dt_scale else 1.0
        terms = {name: (cfg.weights[name] * scale * values[name] * masks[name]).astype(np.float32)
                 for name in TERMS}
        return terms, masks, cmd

    def step(self, actions):
        """One policy step of this world's robots. actions (n, A) -> dict of numpy arrays."""
        t_busy, cfg, tasks = time.thread_time(), self.cfg, self.tasks
        a = np.clip(np.asarray(actions, dtype=np.float64), -cfg.clip_actions, cfg.clip_actions)
        k = self.ep_step.copy()
        style, prefix, phi_t = self._style(k), k < self.prefix, self.phi.copy()      # phi(s_t)
        self._pushes()
        t_pd = time.thread_time()
        self._physics(a)
        t_read = time.thread_time()
        self.pd_time += t_read - t_pd                  # minus sim_time: the PD loop's own cost
        self.last_a = a
        self._read(range(self.n))
        self.read_time += time.thread_time() - t_read
        # a blown-up simulation: NaN or absurd numbers (Bullet caps speeds at 100 m/s, rad/s)
        big = np.stack([abs(x).max(1) for x in (self.pos - self.origin, self.lin_w, self.ang_w, self.qd)], 1)
        blown = ~np.isfinite(big).all(1) | (big > [1e3, 50, 80, 95]).any(1)   # m, m/s, rad/s, rad/s
        # phi(s_{t+1}) BEFORE any reset (a public AMP code takes it after the reset: wrong);
        # a blown-up robot's pair becomes (phi_t, phi_t), NaNs zeroed: finite, and rare
        phi_t = np.where(blown[:, None], np.nan_to_num(phi_t, posinf=0, neginf=0), phi_t)
        phi_next = np.where(blown[:, None], phi_t, self.phi)                 # (n, P)
        terms, masks, cmd = self._rewards(k, prefix)     # cmd: the command of this step
        terms = {name: np.where(blown, np.float32(0), v) for name, v in terms.items()}
        # terminations (Sec. III-C)
        qd = np.abs(self.qd)
        too_fast = (qd[:, LEG_JOINTS] > cfg.leg_vel_limit).any(1) | \
            (qd[:, WHEEL_JOINTS] > cfg.wheel_vel_limit).any(1)
        failed = self.base_c | (self.leg_c & (tasks != 2)) | blown
        failed |= (self.table_c & cfg.table_terminates) | (too_fast & cfg.joint_vel_termination)
        # stand-up bookkeeping: phase 1 starts at the first standing step
        stand_now = (tasks == 2) & (k < self.sit_step) & ~prefix & self.standing
        self.stood |= stand_now
        self.stand_steps += stand_now
        self.ep_step += 1
        self.qd_prev = self.qd.copy()
        resample = (tasks == 0) & (self.ep_step % int(round(cfg.cmd_resample_s / self.dt)) == 0)
        self._sample_commands(np.flatnonzero(resample))
        time_out = (self.ep_step >= self.max_steps) & ~failed
        done = failed | time_out
        # the last walking step of a prefix, the episode going on under the task's selector
        prefix_ends = (k + 1 == self.prefix) & ~done
        # first step under a new selector (s_t reached under the old style) or a blow-up: no D scores it
        switched = ((style != self._style(k - 1)) & (k > 0)) | blown
        phase = np.where(tasks == 2, np.where(k >= self.sit_step, 2, self.stood.astype(int)), 0)
        goal_dx = np.where(tasks == 1, self.goal_x - self.pos[:, 0], 0.0)
        state = {"base_height": self.height, "alpha": self.alpha, "standing": self.standing,
                 "front_contact": self.front_c, "table_contact": self.table_c, "goal_dx": goal_dx,
                 "knee_torque": self.tau[:, [2, 6, 10, 14]], "base_vz": self.lin_w[:, 2], "command": cmd,
                 "lin_vel_error": np.linalg.norm(cmd[:, :2] - self.lin_b[:, :2], axis=1) * (tasks == 0),
                 "ang_vel_error": np.abs(cmd[:, 2] - self.ang_b[:, 2]) * (tasks == 0),
                 "nav_error": np.abs(cmd[:, 0] + self.lin_b[:, 2]) * (tasks == 2),
                 "phase": np.where(prefix, -1, phase)}
        ended = np.flatnonzero(done)
        episode = {"length_s": self.ep_step[ended] * self.dt, "fell": failed[ended],
                   "stand_duration_s": self.stand_steps[ended][tasks[ended] == 2] * self.dt,
                   "duck_goal_dist": np.abs(goal_dx[ended][tasks[ended] == 1]), "blowups": blown[ended]}
        out = {"rewards": np.sum(list(terms.values()), 0), "dones": done, "time_outs": time_out,
               "phi": phi_t, "phi_next": phi_next, "style": style.astype(np.int64), "rew_terms": terms,
               "style_switched": switched, "task": tasks.astype(np.int64), "rew_masks": masks,
               "prefix_ends": prefix_ends, "blowups": int(blown.sum()),
               "state": {key: np.nan_to_num(v).astype(np.float32 if v.dtype == float else v.dtype)
                         for key, v in state.items()},                     # copies, finite
               "episode": {key: v.astype(np.float32) for key, v in episode.items() if len(v)}}
        out["obs"] = self.reset(ended) if len(ended) else self._obs()
        self.busy_time += time.thread_time() - t_busy
        return out

    def set_init_frames(self, task, frames, prob):
        self.banks[int(task)] = (np.asarray(frames, dtype=np.float64), float(prob))

    def frames(self):
        """The current state as motion-clip frames, columns in FRAME_SLICES order. (n, C)"""
        return np.concatenate([self.pos - self.origin, self.quat, self.q, self.lin_b, self.ang_b, self.qd,
                               self.wheel_b], 1)

    def render(self, idx, width, height, camera):
        """uint8 (height, width, 3) images, a camera following each robot of idx."""
        p, images = self.p, []
        proj = p.computeProjectionMatrixFOV(60, width / height, 0.05, 30)
        for k in idx:
            view = p.computeViewMatrixFromYawPitchRoll(self.pos[k].tolist(), camera["distance"],
                                                       camera["yaw"], camera["pitch"], 0, 2)
            img = p.getCameraImage(width, height, view, proj, renderer=pb.ER_TINY_RENDERER)[2]
            images.append(np.asarray(img, dtype=np.uint8).reshape(height, width, 4)[..., :3].copy())
        return images

    def timing(self):
        return {"sim_s": self.sim_time, "busy_s": self.busy_time,      # for `bench`
                "pd_s": self.pd_time, "read_s": self.read_time}

    def close(self):
        pb.disconnect(self.p.cid)


def join(parts):
    """Results of several worlds as one: arrays end to end along the robot axis, dicts key by
    key (a key some worlds lack is joined over those that have it), numbers summed."""
    if isinstance(parts[0], dict):
        keys = dict.fromkeys(k for p in parts for k in p)
        return {k: join([p[k] for p in parts if k in p]) for k in keys}
    return np.concatenate(parts) if isinstance(parts[0], np.ndarray) else sum(parts)


def _worker(conn, cfg, specs):
    """Worker process: Worlds built from specs, driven by (method, per-world args) messages."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the trainer's: it checkpoints
    try:
        worlds = [World(cfg, *spec) for spec in specs]
        conn.send(("ok", None))
        while (msg := conn.recv())[0] != "close":
            try:
                out = [getattr(w, msg[0])(*a) for w, a in zip(worlds, msg[1])]
                conn.send(("ok", join(out) if msg[2] else out))
            except Exception:
                conn.send(("error", traceback.format_exc()))
    except EOFError:                                             # the parent has gone
        return
    except Exception:
        conn.send(("error", traceback.format_exc()))


# ======================= The batched environment: torch at the interface, worlds behind it
class AowEnv:
    """num_envs wheeled ANYmals in worlds of <= robots_per_world, over num_workers processes."""

    STYLE_NAMES = ("walk", "duck", "stand", "sit")          # style indices 0..3; "stand" data-free
    TASK_NAMES = ("walk", "duck", "standup")
    DT = World.PHYS_DT * World.DECIMATION                    # 0.02 s policy step (50 Hz)
    PHI_DIM = PHI_DIM

    def __init__(self, cfg: EnvConfig):
        check_config(cfg)
        check_urdf(URDF)
        self.cfg, self.num_envs, self.num_obs, self.num_actions = cfg, cfg.num_envs, NUM_OBS, NUM_ACTIONS
        self.num_styles, self.phi_dim, self.dt = len(self.STYLE_NAMES), PHI_DIM, self.DT
        tasks = np.repeat(np.arange(3), task_counts(cfg.num_envs, cfg.task_weights))  # (N,) blocks
        # robot i lives in world i % M (every world holds a share of every task), world m in
        # worker m % W. Seeds follow the worlds: the same worlds give the same trajectories.
        w = max(cfg.num_workers, 1)
        m = max(w, -(-cfg.num_envs // cfg.robots_per_world))
        self.groups = [np.arange(i, cfg.num_envs, m) for i in range(m)]
        specs = [(g, tasks[g], [cfg.seed, i]) for i, g in enumerate(self.groups)]
        self.owner = [list(range(i, m, w)) for i in range(w)]        # the worlds of each worker
        # robots of each worker's joined results, in its order (in-process: all worlds, one part)
        self.rows = [np.concatenate([self.groups[i] for i in mine]) for mine in
                     (self.owner if cfg.num_workers else [list(range(m))])]
        self.procs, self.conns, self.worlds = [], [], []
        if cfg.num_workers == 0:
            self.worlds = [World(cfg, *spec) for spec in specs]
            return
        # fork: fast, and the workers touch only numpy and pybullet (never torch)
        ctx = mp.get_context("fork" if sys.platform.startswith("linux") else "spawn")
        for mine in self.owner:
            parent, child = ctx.Pipe()
            self.procs.append(ctx.Process(target=_worker, args=(child, cfg, [specs[i] for i in mine]),
                                          daemon=True))
            self.procs[-1].start()
            self.conns.append(parent)
        for conn in self.conns:
            self._answer(conn)

    def _answer(self, conn):
        status, value = conn.recv()
        if status != "ok":
            for proc in self.procs:
                proc.terminate()
            self.procs, self.conns = [], []
            raise RuntimeError(f"env_aow worker failed:\n{value}")
        return value

    def _call(self, name, per_world_args=None, joined=False):
        """World.name(*args) in every world, the workers in parallel; results in world order,
        or joined: one result per worker (fewer, larger messages), robots as in self.rows."""
        per_world_args = per_world_args or [()] * len(self.groups)
        if self.worlds:
            out = [getattr(w, name)(*a) for w, a in zip(self.worlds, per_world_args)]
            return [join(out)] if joined else out
        for conn, mine in zip(self.conns, self.owner):
            conn.send((name, [per_world_args[i] for i in mine], joined))
        if joined:
            return [self._answer(conn) for conn in self.conns]
        results = [None] * len(self.groups)
        for conn, mine in zip(self.conns, self.owner):
            for i, r in zip(mine, self._answer(conn)):
                results[i] = r
        return results

    def _merge(self, parts):
        """Joined per-worker arrays (or dicts of them) back in robot order (N, ...)."""
        if isinstance(parts[0], dict):
            return {key: self._merge([p[key] for p in parts]) for key in parts[0]}
        out = np.empty((self.num_envs,) + parts[0].shape[1:], dtype=parts[0].dtype)
        for rows, p in zip(self.rows, parts):
            out[rows] = p
        return out

    def reset(self) -> torch.Tensor:
        """Every robot to a fresh episode; (N, O) float32 observations."""
        obs = self._call("reset", [(np.arange(len(g)),) for g in self.groups], joined=True)
        return torch.from_numpy(self._merge(obs))

    def step(self, actions: torch.Tensor):
        """(N, A) actions -> obs (N, O), rewards (N,), dones (N,) bool, extras (module doc)."""
        a = actions.detach().cpu().numpy().astype(np.float64)
        parts = self._call("step", [(a[g],) for g in self.groups], joined=True)
        episode = join([p.pop("episode") for p in parts])        # ended episodes: not per robot
        blowups = sum(p.pop("blowups") for p in parts)
        out, t = self._merge(parts), torch.from_numpy
        obs, rew, done = (t(out.pop(key)) for key in ("obs", "rewards", "dones"))
        extras = {key: {k: t(x) for k, x in v.items()} if isinstance(v, dict) else t(v)
                  for key, v in out.items()}                         # tensors, or dicts of tensors
        extras.update(episode={k: t(v) for k, v in episode.items()}, blowups=blowups,
                      dones_count=int(done.sum()))
        return obs, rew, done, extras

    def frames(self) -> np.ndarray:
        """(N, C) the current state of every robot as motion frames (FRAME_SLICES)."""
        return self._merge(self._call("frames", joined=True))

    def set_init_frames(self, task: int, frames: np.ndarray, prob: float):
        """Reference-state init: resets of `task` start from a random frame with prob."""
        frames = np.asarray(frames, dtype=np.float64)
        if frames.ndim != 2 or frames.shape[1] != FRAME_DIM or not 0 <= prob <= 1 or task not in (0, 1, 2):
            raise ValueError(f"set_init_frames: task in 0..2, (F, {FRAME_DIM}) frames, prob in [0, 1]")
        self._call("set_init_frames", [(task, frames, prob)] * len(self.groups))

    def render(self, env_ids, width=320, height=240, camera=None) -> list:
        """uint8 (height, width, 3) RGB images of robots env_ids (headless tiny renderer)."""
        camera, m = {"distance": 2.5, "yaw": 45.0, "pitch": -20.0, **(camera or {})}, len(self.groups)
        images = self._call("render", [([i // m for i in env_ids if i % m == w], width, height, camera)
                                       for w in range(m)])                # robot i: world i % m
        return [images[i % m].pop(0) for i in env_ids]

    def close(self):
        for conn, proc in zip(self.conns, self.procs):
            conn.send(("close", ()))
            proc.join(timeout=5)
        for world in self.worlds:
            world.close()
        self.procs, self.conns, self.worlds = [], [], []


def bench(sizes=(64, 256), steps=100, action_std=0.5):
    """Policy steps/s, random actions, all cores. step_share: CPU time in stepSimulation / in
    World.step. The CPU-time rate: the wall-clock rate with the cores to ourselves."""
    for n in sizes:
        env = AowEnv(EnvConfig(num_envs=n))
        gen, _ = torch.Generator().manual_seed(0), env.reset()
        act = lambda: action_std * torch.randn(n, NUM_ACTIONS, generator=gen)  # noqa: E731
        for _ in range(10):                                              # warm-up, first resets
            env.step(act())
        before, t0 = env._call("timing"), time.perf_counter()
        dones = sum(int(env.step(act())[2].sum()) for _ in range(steps))
        rate, after = n * steps / (time.perf_counter() - t0), env._call("timing")
        sim, busy, pd, read = ([a[key] - b[key] for a, b in zip(after, before)]
                               for key in ("sim_s", "busy_s", "pd_s", "read_s"))
        cpu_rate = n * steps / max(sum(busy[i] for i in mine) for mine in env.owner)
        share = lambda x: sum(x) / sum(busy)                            # noqa: E731
        print(f"robots={n} workers={env.cfg.num_workers} worlds={len(env.groups)}: policy steps/s "
              f"{rate:.0f} (CPU-time rate {cpu_rate:.0f}), step_share {share(sim):.3f}, "
              f"dones per robot-step {dones / (n * steps):.4f}\n  worker time: stepSimulation "
              f"{share(sim):.0%}, leg PD reads/writes {share(pd) - share(sim):.0%}, state read "
              f"{share(read):.0%}, rewards/obs/resets {1 - share(pd) - share(read):.0%}")
        env.close()
    print(f"bench: policy_steps_per_s={rate:.1f} step_share={sum(sim) / sum(busy):.3f} robots={n} "
          f"workers={env.cfg.num_workers}")


if __name__ == "__main__":
    if sys.argv[1:2] != ["bench"]:  # default: 64 and 256 robots, one worker per core
        sys.exit("usage: python env_aow.py bench [robots ...]")
    bench(tuple(int(a) for a in sys.argv[2:]) or (64, 256))
