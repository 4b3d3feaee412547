"""The batched PyBullet world of the wheeled ANYmal ("AoW"): robots, tasks, task rewards.

Paper: Vollenweider et al., arXiv:2203.14912. Sec. III: the 16-DOF robot, tasks walk, duck,
stand-up weighted [1, 1, 5], phi(s) in R^50 (motion_data.phi, never re-defined here). Tables I,
II: the task rewards. Sec. III-B: zero task reward for a buffer after the sit command. Sec.
II-B: one-hot style selector c_s in the observation. Sec. III-C: joint-velocity termination,
random and timed pushes, an actuator model for the legs.

rsl_rl VecEnv manner: step(actions) -> (obs, rewards, dones, extras), torch at the interface,
numpy inside, in DIRECT Bullet worlds (class World) of <= robots_per_world robots spread over
num_workers processes (0: this one). One step = one policy step at 50 Hz = env.sim.substeps
physics steps (4 of 0.005 s: legged_gym). Legs: PD in TORQUE_CONTROL every physics step, tau = kp (q0 + 0.5 a - q)
- kd qd, clipped to 80 Nm. Wheels: target wheel_vel_scale * a, Bullet's implicit velocity motor.
World.step runs legged_gym's stages: actions and pushes, physics, then post_physics_step: state
read, blow-ups, check_termination, compute_reward, counters and commands, the outputs, reset_idx
and compute_observations (legged_gym counts and resamples before the rewards; here they score
the command the robot saw).

Tasks TASK_WALK, TASK_DUCK, TASK_STANDUP = 0, 1, 2 (AowEnv.TASK_NAMES); styles STYLE_WALK,
STYLE_DUCK, STYLE_STAND, STYLE_SIT = 0..3 (AowEnv.STYLE_NAMES): a task's own style, the walk
style in a walking prefix, the sit style from the stand-up's sit command on.

Observation (O = 63), in this order, with its scale:
  cols  0- 2  base linear velocity, base frame   x 2      cols 12-23  leg q - q0           x 1
  cols  3- 5  base angular velocity, base frame  x 0.25   cols 24-39  16 joint velocities  x 0.05
  cols  6- 8  gravity direction, base frame      x 1      cols 40-55  last actions         x 1
  cols  9-11  command (vx, vy, yaw rate)  x (2, 2, 0.25)  cols 56-59  style selector c_s (one-hot)
  cols 60-62  duck only, else 0: x_goal - x, x_table_front - x, x_table_back - x (world x, m)

Rewards: each term is weight * value * dt (legged_gym, reward_dt_scale); extras["rew_terms"]:
the weighted terms, extras["rew_masks"]: where each applies; the terms: aow_config.REWARD_TERMS.
Two duck options beyond the paper, off by default: `table`, a term while the robot touches its
table (with table_terminates off), and duck_cmd_vx, a forward command with Table I's tracking.
Terminations: trunk or hip on the ground; thigh or shank on the ground (walk and duck); the
duck table touched (table_terminates); a joint faster than its limit (Sec. III-C); time-out
(flagged apart in extras["time_outs"]). extras["state"]["phase"]: PHASE_WALK_PREFIX (-1) in a
walking prefix, PHASE_BEFORE_STAND (0) before the first stand, PHASE_STOOD (1) after it,
PHASE_SIT (2) from the sit command on (walk and duck robots stay at 0 after any prefix).
extras["prefix_ends"]: the last step of a walking prefix (the next one is under the task's
selector); the training loop may end the walk's returns there (multiamp.py, cut_prefix_returns).
Blow-ups (extras["blowups"], robots this step): a non-finite number read from Bullet (wheel motor
torques included), the base or a leg joint beyond BLOWUP_LIMITS, a wheel far beyond Bullet's 100
rad/s cap (a wheel at the cap obeys a legal action), or a non-finite action (zeroed before use,
robots counted in extras["nonfinite_actions"]). Such a step fails with zero reward, the pair
(phi_t, phi_t) and style_switched set, and the robot restarts in a newly loaded body (Bullet keeps
a NaN in a velocity motor through resets): no NaN or inf reaches an output.

Workers (workers.py, AowEnv's base class WorkerPool): one process per core; a worker that
dies, raises or hangs stops them all with a WorkerError naming it. Builds of >= 1024 robots
report progress on stderr.

Sec. III-C's parts of World, each off by default, are in robustness.py: RoughTerrain (phi's base
height is taken above the ground under the base; the observation stays blind, no height scan),
Pushes, and DriveModel, a stand-in for the learned actuator network.
Left out: GPU simulation.
Imports: numpy, torch (interface only), pybullet, the standard library, motion_data (phi), workers
(the processes), robustness (Sec. III-C's parts).
Dimensions: N robots, n of one world, O = 63 obs, A = J = 16 actions/joints, L = 12 leg joints,
P = 50 phi columns, C = 57 motion-frame columns.
"""
from __future__ import annotations

import functools
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pybullet as pb
import torch

from aow_config import (FRONT_WHEELS, NUM_TASKS, Q0, Q0_LEG, REWARD_TERMS, SCHEDULABLE, TASK_DUCK,  # noqa: F401
                        TASK_STANDUP, TASK_WALK, EnvConfig, Tasks, check_config, env_config, regrouped,
                        task_shares, with_settings, GROUP_OF, by_name, scheduled, upgrade_settings)  # (the settings' interface)
from workers import WorkerError, WorkerPool, concat_results  # noqa: F401 (the env's error)
from motion_data import phi, PHI_DIM, FRAME_DIM, FRAME_SLICES, JOINT_NAMES, LEG_JOINTS, WHEEL_JOINTS
from robustness import DriveModel, Pushes, RoughTerrain

URDF = Path(__file__).resolve().parent / "robot" / "aow.urdf"
NUM_OBS, NUM_ACTIONS = 63, 16
# styles of the selector c_s, in the order of AowEnv.STYLE_NAMES ("stand" has no data)
STYLE_WALK, STYLE_DUCK, STYLE_STAND, STYLE_SIT = 0, 1, 2, 3
NUM_STYLES = 4
TASK_STYLE = np.array([STYLE_WALK, STYLE_DUCK, STYLE_STAND])  # a task's style outside prefix and sit
STYLE_ONE_HOT = np.eye(NUM_STYLES)                            # row c: the selector c_s of style c
# extras["state"]["phase"]
PHASE_WALK_PREFIX, PHASE_BEFORE_STAND, PHASE_STOOD, PHASE_SIT = -1, 0, 1, 2
NEVER = 1 << 30                                               # sit step of walk and duck robots
ALL_JOINTS = list(range(16))                                 # Bullet joint indices = joint order
IS_LEG = np.arange(16) % 4 != 3                              # (J,) True on the 12 leg joints
KFE = np.array([2, 6, 10, 14])                               # the knees
# columns of World.ground: 0 the base, 1 + i the child link of joint i
TRUNK_COLS, LEG_COLS = [0, 1, 5, 9, 13], [2, 3, 6, 7, 10, 11, 14, 15]   # base + hips; thighs, shanks
WHEEL_RADIUS = 0.1                                            # robot/aow.urdf
STAND_ALPHA = math.radians(15.0)                              # "standing": alpha < 15 deg
# a blown-up simulation: |base offset|, |v|, |w|, leg |qd|, wheel |qd| beyond these (m, m/s,
# rad/s, rad/s, rad/s). Bullet caps joint speeds at 100 rad/s: a leg near the cap runs away,
# a wheel at it obeys a legal action (clip_actions x wheel_vel_scale = 100 rad/s)
BLOWUP_LIMITS = [1e3, 50, 80, 95, 150]
# Bullet collision groups: ground 1, robots 2 (not in their own mask), j-th duck table 4 << j % 29
GROUP_GROUND, GROUP_ROBOTS = 1, 2
# builds of at least this many robots (~10 ms each) report progress on stderr
BUILD_PROGRESS_ROBOTS = 1024


OBS_SCALES = np.concatenate([[2.0] * 3, [0.25] * 3, [1.0] * 3, [2.0, 2.0, 0.25], [1.0] * 12,
                             [0.05] * 16, [1.0] * 16, [1.0] * NUM_STYLES, [1.0] * 3])  # (O,)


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


def camera_matrices(camera: dict, width: int, height: int) -> tuple:
    """Bullet's view and projection matrices (16 numbers each, column-major) of a camera
    {"target", "distance", "yaw", "pitch"}: 60 degrees of view, z up."""
    view = pb.computeViewMatrixFromYawPitchRoll(camera["target"], camera["distance"], camera["yaw"],
                                                camera["pitch"], 0, 2)
    return view, pb.computeProjectionMatrixFOV(60, width / height, 0.05, 30)


def pixels(points: np.ndarray, camera: dict, width: int, height: int) -> np.ndarray:
    """Where world points (n, 3) fall in camera's image: (n, 2) pixel x (right), y (down)."""
    view, proj = (np.array(m).reshape(4, 4).T for m in camera_matrices(camera, width, height))
    clip = proj @ view @ np.c_[points, np.ones(len(points))].T              # (4, n)
    ndc = clip[:2] / clip[3]                                                  # -1..1, y up
    return np.stack([(ndc[0] + 1) / 2 * width, (1 - ndc[1]) / 2 * height], 1)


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
    """pybullet's functions bound to one physics client (no physicsClientId noise): DIRECT,
    or `mode` pb.GUI while evaluate.py's live viewer builds its one in-process world."""
    mode = pb.DIRECT

    def __init__(self):
        self.cid = pb.connect(self.mode)
        if self.cid < 0:
            raise RuntimeError("env_aow: PyBullet could not connect (a GUI needs a display)")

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


def duck_table(cid: int, size, centre=(0.0, 0.0, 0.0), rgba=None) -> int:
    """The duck task's table: a static box of full size (x, y, z) m at centre, in physics
    client cid (rgba None: Bullet's white); -> body id."""
    half = [v / 2 for v in size]
    colour = {} if rgba is None else {"rgbaColor": list(rgba)}
    shape = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half, physicsClientId=cid)
    look = pb.createVisualShape(pb.GEOM_BOX, halfExtents=half, physicsClientId=cid, **colour)
    return pb.createMultiBody(0, shape, look, list(centre), physicsClientId=cid)


class CpuTimer:
    """CPU seconds (time.thread_time) summed over the `with timer:` blocks it timed."""
    __slots__ = ("seconds", "started")

    def __init__(self):
        self.seconds, self.started = 0.0, 0.0

    def __enter__(self):
        self.started = time.thread_time()

    def __exit__(self, *exc):
        self.seconds += time.thread_time() - self.started


@dataclass
class Transition:
    """One policy step s_t -> s_t+1 of a world's robots, filled in by World.step's stages. (n,) each"""
    actions: np.ndarray                     # (n, A) clipped actions, non-finite entries zeroed
    nonfinite: np.ndarray                   # the robot's action had a non-finite entry
    ep_step: np.ndarray                     # steps since the episode start, at s_t
    style: np.ndarray                       # selector index at s_t
    prefix: np.ndarray                      # s_t in the walking prefix
    phi: np.ndarray                         # (n, P) phi(s_t)
    phi_next: np.ndarray = None             # (n, P) phi(s_t+1), before any reset
    blown: np.ndarray = None                # the simulation blew up
    failed: np.ndarray = None               # terminated, not a time-out
    too_fast: np.ndarray = None             # failed by the joint-velocity limits (Sec. III-C)
    command: np.ndarray = None              # (n, 3) the command of this step
    terms: dict = None                      # name -> (n,) float32 weighted reward term
    masks: dict = None                      # name -> (n,) bool, where the term applies
    time_out: np.ndarray = None
    done: np.ndarray = None
    ended: np.ndarray = None                # indices of the robots whose episode ends here


# ======================= One Bullet world holding n robots (in a worker process, or in this one)
class Scene:
    """A part of World: the Bullet side. Building the world (solver, ground, robots, tables),
    reading the state into numpy (base, joints, wheels, contacts) and what follows from it
    (base-frame velocities, alpha, contact flags, phi), placing a robot, rendering."""
    GROUND_GROUP = GROUP_GROUND            # the terrain's collision group (robustness.RoughTerrain)

    def _build_scene(self):
        """Solver settings, the ground plane, the robots on a grid and the duck robots' tables."""
        p, cfg = self.p, self.cfg
        p.setGravity(0, 0, -9.81)
        p.setPhysicsEngineParameter(fixedTimeStep=self.phys_dt, numSolverIterations=cfg.sim.solver_iterations,
                                    enableConeFriction=0)    # pyramid friction: ~30 % faster
        self.plane = p.createMultiBody(0, p.createCollisionShape(pb.GEOM_PLANE))
        p.changeDynamics(self.plane, -1, lateralFriction=1.0)
        p.setCollisionFilterGroupMask(self.plane, -1, GROUP_GROUND, 0x7FFFFFFF)
        per_row = int(math.ceil(math.sqrt(cfg.num_envs)))               # robots 6 m apart on a grid
        self.origin = 6.0 * np.stack([self.ids % per_row, self.ids // per_row, 0 * self.ids], 1)  # (n, 3)
        self.bodies, self.tables, self.table_group = [], np.full(self.n, -1), np.zeros(self.n, int)
        for robot in range(self.n):
            self.bodies.append(self._add_robot(robot))
        self.base_mass = p.getDynamicsInfo(self.bodies[0], -1)[0]
        self._index_bodies()

    def _add_robot(self, robot):
        """Load one robot (and its table if it ducks), set its collisions and motors; -> body id."""
        p = self.p
        body = p.loadURDF(str(URDF), self.origin[robot] + [0, 0, 1], flags=pb.URDF_USE_INERTIA_FROM_FILE)
        if self.tasks[robot] == TASK_DUCK:
            # the j-th duck robot's table is in group 4 << j % 29: only robots touch it
            group = self.table_group[robot] = 1 << (2 + int((self.tasks[:robot] == TASK_DUCK).sum()) % 29)
            self.tables[robot] = duck_table(p.cid, self.cfg.tasks.table_size)
            p.setCollisionFilterGroupMask(int(self.tables[robot]), -1, group, GROUP_ROBOTS)
        self._set_up_body(robot, body)
        return body

    def _set_up_body(self, robot, body):
        """A freshly loaded robot's damping, collision groups, leg speed cap and motors (off for
        TORQUE_CONTROL)."""
        p, touches = self.p, GROUP_GROUND | int(self.table_group[robot])
        for link in range(-1, 16):
            p.changeDynamics(body, link, linearDamping=0, angularDamping=0)   # Bullet default 0.04
            p.setCollisionFilterGroupMask(body, link, GROUP_ROBOTS, touches)
        # TORQUE_CONTROL needs Bullet's default velocity motors switched off first
        p.setJointMotorControlArray(body, ALL_JOINTS, pb.VELOCITY_CONTROL, forces=[0] * 16)

    def _reload(self, robot):
        """A blown-up robot in a new body: Bullet keeps a NaN in a velocity motor through resets."""
        self.p.removeBody(self.bodies[robot])
        self.bodies[robot] = self.p.loadURDF(str(URDF), self.origin[robot] + [0, 0, 1],
                                             flags=pb.URDF_USE_INERTIA_FROM_FILE)
        self._set_up_body(robot, self.bodies[robot])
        self._index_bodies()

    def _index_bodies(self):
        """robot_of: Bullet body id -> robot index (-1: the ground, a table)."""
        self.grounds = [self.plane] + ([self.terrain] if self.terrain is not None else [])
        self.robot_of = np.full(max(self.bodies + self.tables.tolist() + self.grounds) + 1, -1)
        self.robot_of[self.bodies] = np.arange(self.n)

    def timer(self, name) -> CpuTimer:
        """`with self.timer("sim"):` adds the block's CPU seconds to that bench timer."""
        return self.timers[name]

    def _read(self, idx, contacts=True):
        """Bullet -> numpy for robots idx: base pose and velocity, joints, wheels, contacts."""
        p, idx = self.p, np.asarray(idx, dtype=int)
        bodies = [self.bodies[robot] for robot in idx]
        base = [p.getBasePositionAndOrientation(b) for b in bodies]
        vel = [p.getBaseVelocity(b) for b in bodies]
        # per robot: 16 joint states (q, qd, reaction forces, motor torque), transposed by zip
        joints = [tuple(zip(*p.getJointStates(b, range(16)))) for b in bodies]
        wheels = [p.getLinkStates(b, WHEEL_JOINTS.tolist()) for b in bodies]
        self.pos[idx], self.quat[idx] = [x[0] for x in base], [x[1] for x in base]
        self.lin_w[idx], self.ang_w[idx] = [x[0] for x in vel], [x[1] for x in vel]
        q_qd_tau = np.array([(r[0], r[1], r[3]) for r in joints])                 # (n, 3, 16)
        self.q[idx], self.qd[idx] = q_qd_tau[:, 0], q_qd_tau[:, 1]
        self.tau[idx[:, None], WHEEL_JOINTS] = q_qd_tau[:, 2, WHEEL_JOINTS]    # the velocity motors' torque
        self.wheel_w[idx] = [[link[0] for link in r] for r in wheels]
        self.ground[idx], self.table_c[idx], self.front_force[idx] = False, False, 0.0
        if contacts:
            self._read_contacts(idx)
        self._derive_state()

    def _read_contacts(self, idx):
        """Ground and table contacts of robots idx, from one getContactPoints call for the world,
        and the front wheels' normal force on the ground (of the last physics step)."""
        # rows (body A, body B, link A, link B, normal force), one pass; ids read both ways
        rows = np.array([cp[1:5] + cp[9:10] for cp in self.p.getContactPoints()]).reshape(-1, 5)
        c, force = rows[:, :4].astype(np.int64), rows[:, 4]
        for body, other, link in ((c[:, 0], c[:, 1], c[:, 2]), (c[:, 1], c[:, 0], c[:, 3])):
            robot = self.robot_of[body]                                      # -1: not a robot
            wanted = (robot >= 0) & np.isin(robot, idx)
            robot, other, link, f = robot[wanted], other[wanted], link[wanted], force[wanted]
            on_ground = np.isin(other, self.grounds)
            self.ground[robot[on_ground], link[on_ground] + 1] = True
            self.table_c[robot[other == self.tables[robot]]] = True
            front = on_ground & np.isin(link, FRONT_WHEELS)
            np.add.at(self.front_force, robot[front], f[front])

    def _derive_state(self):
        """Base-frame quantities, alpha, contact flags and phi(s) of the current state."""
        self.rot = rot_matrix(self.quat)                                     # (n, 3, 3)
        rt = self.rot.transpose(0, 2, 1)                                     # base-from-world
        self.lin_b = np.einsum("nij,nj->ni", rt, self.lin_w)                 # (n, 3)
        self.ang_b = np.einsum("nij,nj->ni", rt, self.ang_w)
        self.grav_b = -self.rot[:, 2, :]                                     # R^T (0, 0, -1)
        self.height = self.pos[:, 2] - self.ground_height(self.pos[:, :2])   # (n,) above the ground below
        self.wheel_b = np.einsum("nij,nkj->nki", rt, self.wheel_w - self.pos[:, None]).reshape(self.n, 12)
        self.alpha = alpha_angle(self.rot)
        self.base_c, self.leg_c = self.ground[:, TRUNK_COLS].any(1), self.ground[:, LEG_COLS].any(1)
        self.front_c = self.ground[:, FRONT_WHEELS + 1].any(1)       # f: a front wheel on the ground
        # s: alpha < 15 deg, not f, and on the hind WHEELS: a thigh or shank on the ground is
        # kneeling, from which the robot cannot sit down
        self.standing = (self.alpha < STAND_ALPHA) & ~self.front_c & ~self.leg_c
        self.phi = phi(self.height, self.quat, self.lin_b, self.ang_b, self.q, self.qd, self.wheel_b)

    def _place(self, robot, quat, z, q, qd, lin, ang):
        """Teleport a robot: pose, joints, then up to base height z or 5 mm wheel clearance."""
        p, body, origin = self.p, self.bodies[robot], self.origin[robot]
        p.resetBasePositionAndOrientation(body, origin + [0, 0, 2], quat)
        p.resetJointStatesMultiDof(body, ALL_JOINTS, [[v] for v in q], [[v] for v in qd])
        # lift the base so that the lowest wheel starts 5 mm above the ground (the highest bump
        # within 1 m on terrain)
        wheel_z = min(link[0][2] for link in p.getLinkStates(body, WHEEL_JOINTS.tolist(), 0, 1))
        z = max(z, 2 - wheel_z + WHEEL_RADIUS + 0.005) + self.highest_ground_near(origin[:2])
        p.resetBasePositionAndOrientation(body, origin + [0, 0, z], quat)
        p.resetBaseVelocity(body, lin, ang)

    def frames(self):
        """The current state as motion-clip frames, columns in FRAME_SLICES order. (n, C)"""
        return np.concatenate([self.pos - self.origin, self.quat, self.q, self.lin_b, self.ang_b, self.qd,
                               self.wheel_b], 1)

    def render(self, idx, width, height, camera):
        """uint8 (height, width, 3) images, a camera following each robot of idx (or held
        on camera["target"])."""
        p, images = self.p, []
        for robot in idx:
            view, proj = camera_matrices({"target": self.pos[robot].tolist(), **camera}, width, height)
            img = p.getCameraImage(width, height, view, proj, renderer=pb.ER_TINY_RENDERER)[2]
            images.append(np.asarray(img, dtype=np.uint8).reshape(height, width, 4)[..., :3].copy())
        return images

    def timing(self):
        """CPU seconds so far, for `bench`."""
        return {f"{name}_s": timer.seconds for name, timer in self.timers.items()}

    def close(self):
        pb.disconnect(self.p.cid)


class World(Scene, RoughTerrain, Pushes, DriveModel):
    """n robots (global indices ids, tasks TASK_*) in one DIRECT world."""

    DT = 0.02                                                # the policy step: legged_gym's 50 Hz

    def __init__(self, cfg: EnvConfig, ids, tasks, seed):
        self.cfg, self.ids, self.tasks = cfg, np.asarray(ids), np.asarray(tasks)
        self.task_style = TASK_STYLE[self.tasks]                  # (n,) outside prefix and sit
        self.rng = np.random.default_rng(seed)
        # the pushes' own stream: switching them on leaves every other draw as it was
        self.push_rng, terrain_rng, self.drive_rng = (np.random.default_rng(s) for s in
                                                      np.random.SeedSequence(seed).spawn(3))
        self.n, self.dt = len(ids), self.DT
        # physics steps of phys_dt per policy step (legged_gym's decimation: 4, at 200 Hz)
        self.decimation, self.phys_dt = cfg.sim.substeps, self.DT / cfg.sim.substeps
        # the configured durations in policy steps
        self.max_steps = int(round(cfg.tasks.episode_s / self.dt))
        self.resample_every = int(round(cfg.commands.cmd_resample_s / self.dt))
        self.p = Bullet()
        self.terrain, self.level = None, np.zeros(self.n, int)      # level: of the walk robots' tiles
        self._build_scene()
        self._allocate_state()
        if cfg.terrain.on:
            self._build_terrain(terrain_rng)
        # init_frames: task -> (frames (F, C), prob) of reference-state init
        self.init_frames = {}
        # CPU seconds in stepSimulation, the leg PD loop, the state read, all of step (bench)
        self.timers = {name: CpuTimer() for name in ("sim", "busy", "pd", "read")}

    def _allocate_state(self):
        """Per-robot episode variables (steps counted from the episode start) and the state as
        read from Bullet, all zero; ground[i, 1 + j]: link j of robot i touches the ground (0: base)."""
        n = self.n
        self.ep_step, self.sit_step, self.prefix, self.stand_steps = np.zeros((4, n), int)
        self.over_steps = np.zeros(n, int)              # policy steps in a row beyond a velocity limit
        self.stood, self.table_c = np.zeros((2, n), bool)
        self.cmd_base, self.goal_x, self.table_x = np.zeros((n, 3)), np.zeros(n), np.zeros((n, 2))
        self.last_a, self.qd_prev, self.tau = np.zeros((3, n, 16))
        self._allocate_pushes()
        self._allocate_drive()
        self.pos, self.lin_w, self.ang_w = np.zeros((3, n, 3))              # world frame
        self.quat = np.zeros((n, 4))                                         # xyzw
        self.q, self.qd, self.wheel_w = np.zeros((n, 16)), np.zeros((n, 16)), np.zeros((n, 4, 3))
        self.ground = np.zeros((n, 17), bool)
        self.front_force = np.zeros(n)                                       # N, both front wheels

    # ----------------------------------------------------------------- what a robot sees
    def _style(self, ep_step):
        """Style index of the selector after ep_step steps of the episode. (n,)"""
        sitting = (self.tasks == TASK_STANDUP) & (ep_step >= self.sit_step)
        style = np.where(sitting, STYLE_SIT, self.task_style)
        return np.where(ep_step < self.prefix, STYLE_WALK, style)

    def _command(self, ep_step):
        """(vx, vy, yaw) in the observation after ep_step steps. (n, 3)"""
        cmd = self.cmd_base.copy()
        cmd[(self.tasks == TASK_STANDUP) & (ep_step >= self.sit_step)] = 0.0   # navigation ends on "sit"
        cmd[(self.tasks == TASK_DUCK) & (self.pos[:, 0] < self.goal_x), 0] = self.cfg.tasks.duck_cmd_vx
        cmd[ep_step < self.prefix] = (self.cfg.tasks.walk_prefix_vx, 0.0, 0.0)
        return cmd

    def _sample_commands(self, idx):
        """New base commands of robots idx: walk (vx, vy, yaw), duck none, stand-up navigation."""
        c, u = self.cfg, self.rng.uniform
        for robot in idx:
            # five draws for every robot, whatever its task: later draws do not depend on it
            walk = (u(*c.commands.cmd_vx), u(*c.commands.cmd_vy), u(*c.commands.cmd_yaw))
            navigate = (u(*c.commands.nav_vx), 0, u(*c.commands.nav_yaw))
            by_task = {TASK_WALK: walk, TASK_DUCK: (0, 0, 0), TASK_STANDUP: navigate}
            self.cmd_base[robot] = by_task[self.tasks[robot]]

    def _obs(self):
        """The observations of every robot (module doc). (n, O) float32"""
        duck, x = self.tasks == TASK_DUCK, self.pos[:, 0]
        duck_dx = np.stack([self.goal_x - x, self.table_x[:, 0] - x, self.table_x[:, 1] - x], 1)
        duck_dx *= duck[:, None]                                               # (n, 3)
        obs = np.concatenate([self.lin_b, self.ang_b, self.grav_b, self._command(self.ep_step),
                              self.q[:, LEG_JOINTS] - Q0_LEG, self.qd, self.last_a,
                              STYLE_ONE_HOT[self._style(self.ep_step)], duck_dx], 1) * OBS_SCALES
        return obs.astype(np.float32)                                        # (n, O)

    # ----------------------------------------------------------------- resets
    def reset(self, idx):
        """New episodes for robots idx; (n, O) observations of every robot."""
        for robot in idx:
            self._reset_robot(robot)
        idx = np.asarray(idx, dtype=int)
        self.ep_step[idx] = self.stand_steps[idx] = self.over_steps[idx] = 0
        self.stood[idx] = False
        self.last_a[idx] = self.tau[idx] = 0.0
        self._sample_commands(idx)
        self._read(idx, contacts=False)                 # contacts of a teleported body are stale
        self.qd_prev[idx] = self.qd[idx]
        self._reset_pushes(idx)
        self._reset_drive(idx)
        return self._obs()

    def _reset_robot(self, robot):
        """One robot's new episode in Bullet: start state, friction and payload, episode times."""
        if self.terrain is not None and self.tasks[robot] == TASK_WALK:      # onto its level's tile
            self.origin[robot] = self.tile_centre(self.level[robot])
        from_frame, start = self._start_state(self.tasks[robot])
        self._place(robot, *start)
        self._randomize_dynamics(robot)
        self._draw_episode(robot, from_frame)

    def _start_state(self, task):
        """A random reference frame (with the task's init prob) or the noisy default pose.
        -> from_frame, (quat, z, q, qd, lin, ang) with velocities in the world frame"""
        r, cols = self.rng, FRAME_SLICES
        from_frame = task in self.init_frames and r.random() < self.init_frames[task][1]
        if from_frame:  # reference-state init: a random frame, placed at this robot's origin
            frames = self.init_frames[task][0]
            f = frames[r.integers(len(frames))]
            quat, q, qd, z = f[cols["root_quat"]], f[cols["joint_pos"]], f[cols["joint_vel"]], f[2]
            rot = rot_matrix(quat[None])[0]
            lin, ang = rot @ f[cols["lin_vel_b"]], rot @ f[cols["ang_vel_b"]]
        else:
            quat, z, qd = np.array([0.0, 0, 0, 1]), 0.0, np.zeros(16)
            q = Q0 + r.uniform(-1, 1, 16) * self.cfg.tasks.reset_joint_noise * IS_LEG
            lin, ang = r.uniform(-1, 1, (2, 3)) * self.cfg.tasks.reset_vel_noise
        return from_frame, (quat, z, q, qd, lin, ang)

    def _randomize_dynamics(self, robot):
        """The episode's wheel friction and base payload (fixed values unless randomized)."""
        cfg, r, body = self.cfg, self.rng, self.bodies[robot]
        mu = r.uniform(*cfg.disturb.friction_range) if cfg.disturb.randomize_friction else cfg.sim.wheel_friction
        for wheel in WHEEL_JOINTS:                                   # x ground: Bullet's product
            self.p.changeDynamics(body, int(wheel), lateralFriction=mu)
        extra = r.uniform(*cfg.disturb.payload_range) if cfg.disturb.randomize_payload else cfg.disturb.payload_kg
        self.p.changeDynamics(body, -1, mass=self.base_mass + extra)

    def _draw_episode(self, robot, from_frame):
        """The episode's walking prefix, sit step (stand-up) and table place (duck)."""
        cfg, r, dt, task = self.cfg, self.rng, self.dt, self.tasks[robot]
        # no walking prefix from a reference frame, nor for the walk task itself; at a share
        # below 1 the others get their command at the first step (no draw at 1: same numbers)
        share = np.concatenate([[0.0], task_shares(cfg.tasks.walk_prefix_prob)])[task]   # walk: 0
        walks = task != TASK_WALK and not from_frame and (share >= 1 or r.random() < share)
        prefix = self.prefix[robot] = int(round(r.uniform(*cfg.tasks.walk_prefix_s) / dt)) if walks else 0
        self.sit_step[robot] = prefix + int(round(r.uniform(*cfg.tasks.sit_time_s) / dt)) \
            if task == TASK_STANDUP else NEVER
        if task == TASK_DUCK:
            origin = self.origin[robot]
            # the table lies further on by the distance the prefix walks
            front = origin[0] + r.uniform(*cfg.tasks.table_dist) + prefix * dt * cfg.tasks.walk_prefix_vx
            self.table_x[robot] = front, front + cfg.tasks.table_size[0]
            self.goal_x[robot] = self.table_x[robot, 1] + cfg.tasks.goal_behind
            centre = [front + cfg.tasks.table_size[0] / 2, origin[1], cfg.tasks.table_clearance + cfg.tasks.table_size[2] / 2]
            self.p.resetBasePositionAndOrientation(int(self.tables[robot]), centre, [0, 0, 0, 1])

    def _reset_ended(self, tr: Transition):
        """legged_gym's reset_idx + compute_observations: robots whose episode ended start anew,
        blown-up ones in a new body. -> (n, O)"""
        for robot in np.flatnonzero(tr.blown):
            self._reload(robot)
        if self.terrain is not None and self.cfg.terrain.curriculum:
            self._update_levels(tr)
        return self.reset(tr.ended) if len(tr.ended) else self._obs()

    # ----------------------------------------------------------------- one policy step
    def step(self, actions):
        """One policy step (legged_gym's step): actions (n, A) -> dict of numpy arrays (module doc)."""
        with self.timer("busy"):
            tr = self._apply_actions(actions)           # clipped; s_t's step count, style, phi
            self._pushes()
            with self.timer("pd"):                      # minus sim: the PD loop's own cost
                self._physics(tr.actions)
            return self._post_physics_step(tr)

    def _post_physics_step(self, tr: Transition):
        """legged_gym's post_physics_step: state, terminations, rewards, counters, outputs, resets."""
        with self.timer("read"):
            self._read(range(self.n))
        self._check_blowups(tr)
        self._check_termination(tr)
        self._compute_reward(tr)
        self._update_counters(tr)
        out = self._outputs(tr)
        out["obs"] = self._reset_ended(tr)
        return out

    def _apply_actions(self, actions) -> Transition:
        """Zero non-finite actions, clip, keep them for the next observation; record s_t. -> Transition"""
        cfg, ep_step, a = self.cfg, self.ep_step.copy(), np.asarray(actions, dtype=np.float64)
        finite = np.isfinite(a)                  # a NaN reaching Bullet poisons the robot's motors
        a = np.where(finite, a, 0.0)
        self.last_a = a = np.clip(a, -cfg.control.clip_actions, cfg.control.clip_actions)
        return Transition(actions=a, nonfinite=~finite.all(1), ep_step=ep_step, style=self._style(ep_step),
                          prefix=ep_step < self.prefix, phi=self.phi.copy())  # phi(s_t)

    def _physics(self, a):
        """Wheel velocity targets, then `decimation` physics steps, each after the leg PD. a: (n, A)"""
        cfg, p, bodies = self.cfg.control, self.p, self.bodies
        legs, lim = LEG_JOINTS.tolist(), cfg.leg_torque_limit
        q_target = Q0_LEG + cfg.action_scale * a[:, LEG_JOINTS]                   # (n, L)
        for body, wheel_vel in zip(bodies, (cfg.wheel_vel_scale * a[:, WHEEL_JOINTS]).tolist()):
            p.setJointMotorControlArray(body, WHEEL_JOINTS.tolist(), pb.VELOCITY_CONTROL,
                                        targetVelocities=wheel_vel, forces=[cfg.wheel_torque_limit] * 4)
        get, put, simulate = p.getJointStates, p.setJointMotorControlArray, p.stepSimulation
        sim_timer = self.timer("sim")
        for i in range(self.decimation):
            if i == 0:      # the state _read at the end of the last step (a push moves the base only)
                q, qd = self.q[:, LEG_JOINTS], self.qd[:, LEG_JOINTS]
            else:
                q, qd = np.array([tuple(zip(*get(b, legs)))[:2] for b in bodies]).transpose(1, 0, 2)
            target = self._drive_target(q_target) if cfg.actuator_model else q_target
            # tau = kp (q0 + 0.5 a - q) - kd qd, clipped to the drive's limit
            tau = np.clip(cfg.kp * (target - q) - cfg.kd * qd, -lim, lim)
            if cfg.actuator_model:
                tau = self._drive_torque(tau, qd)
            for body, body_tau in zip(bodies, tau.tolist()):
                put(body, legs, pb.TORQUE_CONTROL, forces=body_tau)
            with sim_timer:
                simulate()
        self.tau[:, LEG_JOINTS] = tau

    def _check_blowups(self, tr: Transition):
        """A non-finite action, number read or absurd speed (BLOWUP_LIMITS): tr.blown; phi(s_t+1)
        taken now, before any reset."""
        qd, n = self.qd, self.n
        big = np.stack([abs(x).max(1) for x in (self.pos - self.origin, self.lin_w, self.ang_w,
                                                qd[:, LEG_JOINTS], qd[:, WHEEL_JOINTS])], 1)
        # the wheels' motor torques in tau too: a NaN there stays in Bullet, speeds look fine
        read = np.concatenate([big, self.quat, self.q, self.tau, self.wheel_w.reshape(n, 12)], 1)
        tr.blown = ~np.isfinite(read).all(1) | (big > BLOWUP_LIMITS).any(1) | tr.nonfinite
        # phi(s_t+1) BEFORE any reset (AMP_for_hardware also reads it before reset_idx); a
        # blown-up robot's pair becomes (phi_t, phi_t), NaNs zeroed: finite, and rare
        tr.phi = np.where(tr.blown[:, None], np.nan_to_num(tr.phi, posinf=0, neginf=0), tr.phi)
        tr.phi_next = np.where(tr.blown[:, None], tr.phi, self.phi)            # (n, P)

    def _check_termination(self, tr: Transition):
        """Failures (module doc, Sec. III-C) without the time-outs. -> tr.failed"""
        cfg, qd = self.cfg, np.abs(self.qd)
        f = cfg.disturb.vel_limit_scale                  # > 1 while a schedule keeps the limits loose
        too_fast = ((qd[:, LEG_JOINTS] > f * cfg.disturb.leg_vel_limit).any(1) |
                    (qd[:, WHEEL_JOINTS] > f * cfg.disturb.wheel_vel_limit).any(1)) & cfg.disturb.joint_vel_termination
        failed = self.base_c | (self.leg_c & (self.tasks != TASK_STANDUP)) | tr.blown
        # a joint beyond its limit for vel_limit_steps policy steps in a row (1: any step)
        self.over_steps = np.where(too_fast, self.over_steps + 1, 0)
        tr.too_fast = self.over_steps >= cfg.disturb.vel_limit_steps
        failed |= (self.table_c & cfg.tasks.table_terminates) | tr.too_fast
        if cfg.tasks.hop_limit_m > 0:
            failed |= self.hind_lift() > cfg.tasks.hop_limit_m
        tr.failed = failed

    def hind_lift(self) -> np.ndarray:
        """The lower hind wheel's gap to the ground (m) of stand-up robots before the sit
        command, 0 for the others: a roll onto the hind wheels keeps it near 0. (n,)"""
        hind = self.wheel_w[:, 2:]                                       # LH, RH centres (n, 2, 3)
        ground = self.ground_height(hind[..., :2].reshape(-1, 2)).reshape(-1, 2)
        lift = (hind[..., 2] - WHEEL_RADIUS - ground).min(1)
        rising = (self.tasks == TASK_STANDUP) & (self.ep_step < self.sit_step) & (self.ep_step >= self.prefix)
        return np.where(rising, lift, 0.0)

    def _compute_reward(self, tr: Transition):
        """Tables I and II (REWARD_TERMS): each term weight x dt x value where it applies; its
        masks and the command the robot saw -> tr. A blown-up robot's terms are 0."""
        rewards = self.cfg.rewards
        tr.command = self._command(tr.ep_step)
        x, where = self._reward_inputs(tr), self._reward_masks(tr)
        scale = self.dt if rewards.dt_scale else 1.0
        tr.masks = {name: where[applies] for name, (_, applies, _) in REWARD_TERMS.items()}
        weighted = {name: (getattr(rewards, name) * scale * value(x) * tr.masks[name]).astype(np.float32)
                    for name, (_, _, value) in REWARD_TERMS.items()}
        tr.terms = {name: np.where(tr.blown, np.float32(0), v) for name, v in weighted.items()}

    def _reward_inputs(self, tr: Transition) -> SimpleNamespace:
        """What REWARD_TERMS' values read, by the tables' names: tau, q, qd, the command, base
        velocities, alpha, p_z, f (front), s (standing), x_goal - x."""
        legs_only = self.cfg.rewards.sit_dof_vel_legs_only
        return SimpleNamespace(tau=self.tau, q=self.q, qd=self.qd, qd_prev=self.qd_prev, dt=self.dt,
                               cmd=tr.command, lin_b=self.lin_b, ang_b=self.ang_b, ang_w=self.ang_w, alpha=self.alpha,
                               height=self.height, front=self.front_c.astype(float),
                               standing=self.standing.astype(float), table_c=self.table_c,
                               goal_dx=self.goal_x - self.pos[:, 0],
                               sit_joints=LEG_JOINTS if legs_only else slice(None))

    def _reward_masks(self, tr: Transition) -> dict:
        """Where each kind of term applies (REWARD_TERMS' second column). (n,) bool each"""
        tasks, prefix, ep_step = self.tasks, tr.prefix, tr.ep_step
        sit = (tasks == TASK_STANDUP) & (ep_step >= self.sit_step) & ~prefix
        # Sec. III-B: zero task reward for sit_buffer_s after the sit command (penalties too)
        buffer = sit & (ep_step < self.sit_step + int(round(self.cfg.tasks.sit_buffer_s / self.dt)))
        stand = (tasks == TASK_STANDUP) & ~sit & ~prefix
        walking = (tasks == TASK_WALK) | prefix
        walking |= (tasks == TASK_DUCK) & (self.cfg.tasks.duck_cmd_vx > 0)   # duck robots track theirs
        return {"awake": ~buffer, "walking": walking, "ducking": (tasks == TASK_DUCK) & ~prefix,
                "standing_up": stand, "navigating": stand & self.standing, "sitting": sit & ~buffer}

    def _update_counters(self, tr: Transition):
        """Stand-up bookkeeping, the step counter, qd_prev, walk commands, time-outs -> tr.done."""
        tasks = self.tasks
        # phase PHASE_STOOD starts at the first standing step
        stand_now = (tasks == TASK_STANDUP) & (tr.ep_step < self.sit_step) & ~tr.prefix & self.standing
        self.stood |= stand_now
        self.stand_steps += stand_now
        self.ep_step += 1
        self.qd_prev = self.qd.copy()
        resample = (tasks == TASK_WALK) & (self.ep_step % self.resample_every == 0)
        self._sample_commands(np.flatnonzero(resample))
        tr.time_out = (self.ep_step >= self.max_steps) & ~tr.failed
        tr.done = tr.failed | tr.time_out
        tr.ended = np.flatnonzero(tr.done)

    def _outputs(self, tr: Transition) -> dict:
        """The step's results (module doc), of s_t+1 before any reset; without obs."""
        ep_step, tasks = tr.ep_step, self.tasks
        # the last walking step of a prefix, the episode going on under the task's selector
        prefix_ends = (ep_step + 1 == self.prefix) & ~tr.done
        # first step under a new selector (s_t reached under the old style) or a blow-up: no D scores it
        switched = ((tr.style != self._style(ep_step - 1)) & (ep_step > 0)) | tr.blown
        goal_dx = np.where(tasks == TASK_DUCK, self.goal_x - self.pos[:, 0], 0.0)
        state = self._state_record(tr, goal_dx)
        return {"rewards": np.sum(list(tr.terms.values()), 0), "dones": tr.done, "time_outs": tr.time_out,
                "phi": tr.phi, "phi_next": tr.phi_next, "style": tr.style.astype(np.int64),
                "rew_terms": tr.terms, "style_switched": switched, "task": tasks.astype(np.int64),
                "rew_masks": tr.masks, "prefix_ends": prefix_ends, "blowups": int(tr.blown.sum()),
                "nonfinite_actions": int(tr.nonfinite.sum()),
                "state": {key: np.nan_to_num(v).astype(np.float32 if v.dtype == float else v.dtype)
                          for key, v in state.items()},                     # copies, finite
                "episode": self._episode_stats(tr, goal_dx)}

    def _state_record(self, tr: Transition, goal_dx) -> dict:
        """extras["state"]: what the evaluation reads of s_t+1, per robot. dict of (n,) or (n, k)"""
        tasks, cmd, lin_b = self.tasks, tr.command, self.lin_b
        stood = np.where(self.stood, PHASE_STOOD, PHASE_BEFORE_STAND)
        phase = np.where(tasks == TASK_STANDUP, np.where(tr.ep_step >= self.sit_step, PHASE_SIT, stood),
                         PHASE_BEFORE_STAND)
        return {"base_height": self.height, "alpha": self.alpha, "standing": self.standing,
                "front_contact": self.front_c, "front_force": self.front_force.copy(),
                "leg_contact": self.leg_c, "table_contact": self.table_c,
                "goal_dx": goal_dx,
                "knee_torque": self.tau[:, KFE], "base_vz": self.lin_w[:, 2], "command": cmd,
                "hind_knee_q": self.q[:, KFE[2:]].mean(1),           # LH, RH (motion_data.LEGS)
                "base_xyz": self.pos,                                # world frame (Fig. 5's path)
                "too_fast": tr.too_fast,                             # ended by the joint-velocity limits
                "lin_vel_error": np.linalg.norm(cmd[:, :2] - lin_b[:, :2], axis=1) * (tasks == TASK_WALK),
                "ang_vel_error": np.abs(cmd[:, 2] - self.ang_b[:, 2]) * (tasks == TASK_WALK),
                "nav_error": np.abs(cmd[:, 0] + lin_b[:, 2]) * (tasks == TASK_STANDUP),
                "phase": np.where(tr.prefix, PHASE_WALK_PREFIX, phase)}

    def _episode_stats(self, tr: Transition, goal_dx) -> dict:
        """extras["episode"]: the episodes ending at this step (keys without one left out)."""
        ended = tr.ended
        tasks = self.tasks[ended]
        episode = {"length_s": self.ep_step[ended] * self.dt, "fell": tr.failed[ended],
                   "too_fast": tr.too_fast[ended],           # ended by the joint-velocity limits
                   "stand_duration_s": self.stand_steps[ended][tasks == TASK_STANDUP] * self.dt,
                   "duck_goal_dist": np.abs(goal_dx[ended][tasks == TASK_DUCK]), "blowups": tr.blown[ended]}
        return {key: v.astype(np.float32) for key, v in episode.items() if len(v)}

    # ----------------------------------------------------------------- the rest of the interface
    def set_init_frames(self, task, frames, prob):
        """Resets of `task` start from a random one of frames (F, C) with probability prob."""
        self.init_frames[int(task)] = (np.asarray(frames, dtype=np.float64), float(prob))

    def configure(self, changes: dict):
        """Settings a schedule changes between iterations (SCHEDULABLE), read live from cfg."""
        self.cfg = with_settings(self.cfg, **regrouped(changes))


def build_worlds(cfg, specs, who):
    """Worlds of specs; builds of >= BUILD_PROGRESS_ROBOTS robots tell stderr every ~5 s and when done."""
    worlds, start = [], time.monotonic()
    shown, total = start, sum(len(spec[0]) for spec in specs)
    for spec in specs:
        worlds.append(World(cfg, *spec))
        now = time.monotonic()
        if cfg.num_envs >= BUILD_PROGRESS_ROBOTS and (now - shown > 5 or len(worlds) == len(specs)):
            shown = now
            print(f"env_aow: {who}: {len(worlds)}/{len(specs)} worlds built ({sum(w.n for w in worlds)}/"
                  f"{total} robots, {now - start:.0f} s)", file=sys.stderr, flush=True)
    return worlds


# ======================= The batched environment: torch at the interface, worlds behind it
class AowEnv(WorkerPool):
    """num_envs wheeled ANYmals in worlds of <= robots_per_world, over num_workers processes."""

    STYLE_NAMES = ("walk", "duck", "stand", "sit")          # STYLE_WALK .. STYLE_SIT; "stand" data-free
    TASK_NAMES = ("walk", "duck", "standup")                 # TASK_WALK, TASK_DUCK, TASK_STANDUP
    DT = World.DT                                            # 0.02 s policy step (50 Hz)
    PHI_DIM = PHI_DIM

    def __init__(self, cfg: EnvConfig):
        check_config(cfg)
        check_urdf(URDF)
        self.cfg, self.num_envs, self.num_obs, self.num_actions = cfg, cfg.num_envs, NUM_OBS, NUM_ACTIONS
        self.num_styles, self.phi_dim, self.dt = NUM_STYLES, PHI_DIM, self.DT
        self.procs, self.conns, self.worlds, self.init_frames = [], [], [], []
        specs = self._assign_robots()
        if self.cfg.sim.num_workers == 0:
            self.worlds = build_worlds(self.cfg, specs, "in-process")
        else:
            self._start_workers(build_worlds, specs)

    def _assign_robots(self):
        """Tasks, worlds and workers of the robots. -> World arguments (ids, tasks, seed) per world"""
        cfg = self.cfg
        tasks = np.repeat(np.arange(NUM_TASKS), task_counts(cfg.num_envs, cfg.task_weights))  # (N,) blocks
        # robot i lives in world i % M (every world holds a share of every task), world m in
        # worker m % W. Seeds follow the worlds: the same worlds give the same trajectories.
        num_procs = max(cfg.sim.num_workers, 1)
        num_worlds = max(num_procs, -(-cfg.num_envs // cfg.sim.robots_per_world))
        self.robots_of_world = [np.arange(i, cfg.num_envs, num_worlds) for i in range(num_worlds)]
        self.worlds_of_worker = [list(range(i, num_worlds, num_procs)) for i in range(num_procs)]
        # robots of each worker's concatenated results, in its order (in-process: all worlds, one part)
        self.robots_of_worker = [np.concatenate([self.robots_of_world[i] for i in worlds]) for worlds in
                                 (self.worlds_of_worker if cfg.sim.num_workers else [list(range(num_worlds))])]
        return [(ids, tasks[ids], [cfg.seed, i]) for i, ids in enumerate(self.robots_of_world)]

    def reset(self) -> torch.Tensor:
        """Every robot to a fresh episode; (N, O) float32 observations."""
        obs = self._call("reset", [(np.arange(len(ids)),) for ids in self.robots_of_world], concat=True)
        return torch.from_numpy(self._in_robot_order(obs))

    def step(self, actions: torch.Tensor):
        """(N, A) actions -> obs (N, O), rewards (N,), dones (N,) bool, extras (module doc)."""
        a = actions.detach().cpu().numpy().astype(np.float64)
        parts = self._call("step", [(a[ids],) for ids in self.robots_of_world], concat=True)
        episode = concat_results([part.pop("episode") for part in parts])   # ended episodes: not per robot
        counts = {key: sum(part.pop(key) for part in parts) for key in ("blowups", "nonfinite_actions")}
        out, tensor = self._in_robot_order(parts), torch.from_numpy
        obs, rew, done = (tensor(out.pop(key)) for key in ("obs", "rewards", "dones"))
        extras = {key: {name: tensor(x) for name, x in v.items()} if isinstance(v, dict) else tensor(v)
                  for key, v in out.items()}                         # tensors, or dicts of tensors
        extras.update(episode={name: tensor(v) for name, v in episode.items()}, **counts)  # ints
        return obs, rew, done, extras

    def configure(self, changes: dict):
        """Change SCHEDULABLE settings (name -> value) in every world, between iterations
        (multiamp.py's schedule): each is read live, at the next step or reset."""
        if unknown := set(changes) - SCHEDULABLE:
            raise ValueError(f"EnvConfig: {sorted(unknown)} cannot change mid-run; these can: {sorted(SCHEDULABLE)}")
        now = by_name(self.cfg)
        changes = {key: v for key, v in changes.items() if now[key.split(".")[1]] != v}
        if not changes:                          # the schedule's usual iteration: nothing new
            return
        cfg = with_settings(self.cfg, **regrouped(changes))
        check_config(cfg)
        self.cfg = cfg
        self._call("configure", [(changes,)] * len(self.robots_of_world))

    def curriculum_metrics(self) -> dict:
        """The terrain curriculum's state for the log: the walk robots' mean tile level."""
        if not self.cfg.terrain.on:
            return {}
        levels = np.concatenate(self._call("terrain_levels"))
        return {"env/terrain_level": float(levels.mean()) if len(levels) else 0.0}

    def frames(self) -> np.ndarray:
        """(N, C) the current state of every robot as motion frames (FRAME_SLICES)."""
        return self._in_robot_order(self._call("frames", concat=True))

    def set_init_frames(self, task: int, frames: np.ndarray, prob: float):
        """Reference-state init: resets of `task` start from a random frame with prob."""
        frames = np.asarray(frames, dtype=np.float64)
        if frames.ndim != 2 or frames.shape[1] != FRAME_DIM or not 0 <= prob <= 1 or \
                task not in (TASK_WALK, TASK_DUCK, TASK_STANDUP):
            raise ValueError(f"set_init_frames: task in 0..2, (F, {FRAME_DIM}) frames, prob in [0, 1]")
        self.init_frames.append((task, frames, prob))
        self._call("set_init_frames", [(task, frames, prob)] * len(self.robots_of_world))

    def render(self, env_ids, width=320, height=240, camera=None) -> list:
        """uint8 (height, width, 3) RGB images of robots env_ids (headless tiny renderer)."""
        camera = {"distance": 2.5, "yaw": 45.0, "pitch": -20.0, **(camera or {})}
        num_worlds = len(self.robots_of_world)                   # robot i: world i % num_worlds
        images = self._call("render", [([i // num_worlds for i in env_ids if i % num_worlds == world],
                                        width, height, camera) for world in range(num_worlds)])
        return [images[i % num_worlds].pop(0) for i in env_ids]

    def close(self):
        """Ask the workers to exit, end those still there after <= 5 s, close the worlds; never hangs."""
        self._close_workers()
        for world in self.worlds:
            world.close()
        self.worlds = []
