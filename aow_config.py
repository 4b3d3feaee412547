"""The settings of env_aow.py, grouped by concern as legged_gym's nested config classes, and
Tables I and II of the paper as one table of reward terms.

Paper: Vollenweider et al., arXiv:2203.14912. Sec. III: the tasks walk, duck, stand-up and
their weights [1, 1, 5]; Tables I and II: each task-reward term's weight, where it applies and
its formula, one row of REWARD_TERMS; Sec. III-B: the sit-down's buffer time; Sec. III-C: the
drive model, pushes, joint-velocity termination and rough terrain. A setting is
`--set env.<group>.<name>=value` (multiamp.py); `env_config(**settings)` builds one by name.
A config saved before the grouping loads through upgrade_settings. A schedule (multiamp.py)
may change SCHEDULABLE settings between iterations; `scheduled` gives their values.
Its own file because it is what a reader changes: env_aow.py simulates, this says what.
Imports: numpy, the standard library, motion_data (the joint order).
"""
from __future__ import annotations

import copy
import dataclasses
import json
import math
import os
from dataclasses import dataclass, field

import numpy as np

from motion_data import LEG_JOINTS

# tasks, in the order of AowEnv.TASK_NAMES and EnvConfig.task_weights
TASK_WALK, TASK_DUCK, TASK_STANDUP = 0, 1, 2
NUM_TASKS = 3
# legged_gym default pose, joint order LF RF LH RH x (HAA HFE KFE WHEEL)
Q0 = np.array([0, .4, -.8, 0, 0, .4, -.8, 0, 0, -.4, .8, 0, 0, -.4, .8, 0], dtype=np.float64)
Q0_LEG = Q0[LEG_JOINTS]                                      # (L,)
HAA = np.array([0, 4, 8, 12])                                # Table II shoulders: the HAA joints
HIND_LEG = np.array([8, 9, 10, 12, 13, 14])                  # q_hl of Table II: six hind-leg joints
FRONT_WHEELS = np.array([3, 7])


# ======================================== Settings, grouped by concern (legged_gym's nested
# config classes). Each default names its source. `--set env.<group>.<name>=...` (multiamp.py).
@dataclass
class Commands:
    """What the robots are told to do."""
    cmd_vx: tuple = (-1.0, 1.0)             # legged_gym lin_vel_x
    cmd_vy: tuple = (0.0, 0.0)              # 0: wheels cannot roll sideways (legged_gym +-1)
    cmd_yaw: tuple = (-1.0, 1.0)            # legged_gym ang_vel_yaw
    cmd_resample_s: float = 10.0            # legged_gym resampling_time
    nav_vx: tuple = (-0.5, 0.5)             # two-wheel driving command (chosen here)
    nav_yaw: tuple = (-0.5, 0.5)            # (chosen here)


@dataclass
class Tasks:
    """The episodes of the three tasks (Sec. III, III-B)."""
    episode_s: float = 10.0                 # legged_gym 20 s; shortened for CPU roll-outs
    sit_time_s: tuple = (5.0, 7.0)          # sit command time in a stand-up episode (here)
    sit_buffer_s: float = 1.0               # paper Sec. III-B "predefined time" (chosen)
    walk_prefix_s: tuple = (0.0, 0.0)       # duck/stand-up episodes may start walking (off)
    walk_prefix_vx: float = 0.5             # forward command while walking the prefix
    walk_prefix_prob: tuple = (1.0, 1.0)    # share of duck, stand-up episodes that walk first (the
                                            # rest: the command at step 0); one number: both
    table_clearance: float = 0.62           # duck table underside, chosen below the trunk top (0.73 m)
    table_size: tuple = (0.8, 1.2, 0.05)    # x length, y width, thickness (m), chosen
    table_dist: tuple = (1.0, 1.5)          # base -> table front at reset (m), chosen
    goal_behind: float = 0.6                # goal x = table back + this (m), chosen
    duck_cmd_vx: float = 0.0                # > 0: duck robots see the command (this, 0, 0) until
                                            # past the goal, and get Table I's tracking terms (chosen)
    table_terminates: bool = True           # touching the table ends the episode
    hop_limit_m: float = 0.0                # > 0: a stand-up with both hind wheels this far off the
                                            # ground before the sit command fails (a hop, not a roll)
    reset_joint_noise: float = 0.1          # U(+-) rad on the leg joints around q0 (chosen)
    reset_vel_noise: float = 0.1            # U(+-) m/s, rad/s on the base velocity (chosen)


@dataclass
class Control:
    """Actions to torques: the legs' PD, the wheels' motors, Sec. III-C's drive model."""
    kp: float = 80.0                        # legged_gym anymal_c stiffness
    kd: float = 2.0                         # legged_gym anymal_c damping
    action_scale: float = 0.5               # legged_gym anymal_c
    clip_actions: float = 10.0              # legged_gym clips at 100; 10 is ample here
    leg_torque_limit: float = 80.0          # ANYmal C URDF effort
    wheel_vel_scale: float = 10.0           # rad/s per action unit: 1 m/s at r = 0.1 m
    wheel_torque_limit: float = 40.0        # robot/README.md
    actuator_model: bool = False            # Sec. III-C stand-in: target latency + torque lag (legs)
    actuator_tau_s: float = 0.01            # first-order torque lag time constant (chosen)
    actuator_latency_steps: int = 1         # physics steps the target takes to the drive (chosen)
    actuator_saturation_nm: float = 0.0     # > 0: the torque-speed curve, torque_speed_clip (Isaac Lab's
    actuator_speed_rad_s: float = 7.5       # ANYdrive 3: 120 Nm, no torque left at 7.5 rad/s); 0: none
    drive_share: float = 1.0                # share of new episodes with the drive model (a schedule ramps it)


@dataclass
class Disturbances:
    """Sec. III-C: the joint-velocity termination, pushes, and legged_gym's randomisation."""
    joint_vel_termination: bool = True      # paper Sec. III-C
    leg_vel_limit: float = 20.0             # chosen: the URDF's 7.5 ends 85 % of random-action steps
    wheel_vel_limit: float = 30.0           # robot/README.md
    vel_limit_scale: float = 1.0            # the limits x this (a schedule loosens them early on)
    vel_limit_steps: int = 1                # policy steps in a row beyond a limit that end it (1: the first)
    pushes: bool = False                    # random base-velocity kicks (Sec. III-C)
    push_interval_s: float = 15.0           # legged_gym (of 20 s episodes; each robot at its own phase)
    push_vel: float = 1.0                   # legged_gym max_push_vel_xy
    timed_pushes: bool = False              # a kick backwards in the last part of the stand-up
    timed_push_alpha_deg: float = 45.0      # alpha falling from this ...
    timed_push_alpha_min_deg: float = 20.0  # ... to this: the robot braking to balance (chosen)
    timed_push_prob: float = 0.5            # per stand-up episode (chosen: half stand up unkicked)
    timed_push_vel: float = 0.5             # m/s (chosen: half the random kick)
    randomize_friction: bool = False        # wheels' friction, drawn per episode
    friction_range: tuple = (0.5, 1.25)     # legged_gym
    randomize_payload: bool = False         # mass added to the base, per episode
    payload_range: tuple = (-5.0, 5.0)      # legged_gym added_mass_range (kg)
    payload_kg: float = 0.0                 # the mass added when not randomized (no random draw)


@dataclass
class Terrain:
    """Sec. III-C's rough terrain for the walk robots (World._build_terrain)."""
    on: bool = False                        # off: every robot on the plane
    levels: int = 10                        # legged_gym num_rows
    tile_m: float = 8.0                     # legged_gym terrain_length
    bump_m: float = 0.05                    # bump amplitude of the hardest level (legged_gym's rough 0.05)
    curriculum: bool = True                 # Rudin et al.: up a level after a long walk, down after a short one
    start_level: int = 5                    # legged_gym max_init_terrain_level (curriculum off: every robot's)


# Tables I and II, one row a term: its default weight, where it applies (World._reward_masks)
# and its unweighted value, of the reward inputs x (World._reward_inputs). `table` (not in the
# paper, 0 here): 1 while a duck robot touches its table, for training with table_terminates
# off. dof_acc -1e-4 (legged_gym -2.5e-7) dominates the early rewards. Signs: the tables omit
# the tracking terms' minus (exp(-e^2 / 0.25)) and write the duck term as e^{+0.8|.|}, which
# would grow with the distance; f: a front wheel on the ground, s: standing (both 0/1).
REWARD_TERMS = {
    # Table I: every task, all 16 joints (tau: 12 leg PD + 4 wheel motor torques)
    "torque":      (-1e-4, "awake",    lambda x: np.sum(x.tau ** 2, 1)),
    "dof_vel":     (-1e-4, "awake",    lambda x: np.sum(x.qd ** 2, 1)),
    "dof_acc":     (-1e-4, "awake",    lambda x: np.sum(((x.qd - x.qd_prev) / x.dt) ** 2, 1)),
    "lin_vel":     (1.5,   "walking",  lambda x: np.exp(-np.sum((x.cmd[:, :2] - x.lin_b[:, :2]) ** 2, 1) / 0.25)),
    "ang_vel":     (1.5,   "walking",  lambda x: np.exp(-(x.cmd[:, 2] - x.ang_b[:, 2]) ** 2 / 0.25)),
    "duck":        (2.0,   "ducking",  lambda x: np.exp(-0.8 * np.abs(x.goal_dx))),
    "table":       (0.0,   "ducking",  lambda x: x.table_c.astype(float)),
    # Table II, the stand-up: (pi/2 - alpha) / (pi/2), p_z, f, sum qd_fw^2 (1 - f), ...
    "alpha":       (2.0,   "standing_up", lambda x: (math.pi / 2 - x.alpha) / (math.pi / 2)),
    "height":      (3.0,   "standing_up", lambda x: x.height),
    "feet":        (-2.0,  "standing_up", lambda x: x.front),
    "wheels":      (-0.003, "standing_up", lambda x: np.sum(x.qd[:, FRONT_WHEELS] ** 2, 1) * (1 - x.front)),
    "shoulder":    (-1.0,  "standing_up", lambda x: np.sum(x.q[:, HAA] ** 2, 1)),
    "stand_pose":  (1.0,   "standing_up", lambda x: np.exp(-0.1 * np.sum((x.q[:, HIND_LEG] - Q0[HIND_LEG]) ** 2, 1))),
    # not in the paper, 0 here: the squared yaw rate about the world's vertical, so that a
    # stand-up holds its heading (the stand-up teacher's recording is the sit-down's data)
    "yaw_rate":    (0.0,   "standing_up", lambda x: x.ang_w[:, 2] ** 2),
    # navigation on two wheels, exp(-4 ||.||^2) s: the base z axis points backwards, x is the yaw axis
    "track_lin":   (2.0,   "navigating", lambda x: np.exp(-4 * (x.cmd[:, 0] + x.lin_b[:, 2]) ** 2) * x.standing),
    "track_ang":   (2.0,   "navigating", lambda x: np.exp(-4 * (x.cmd[:, 2] - x.ang_b[:, 0]) ** 2) * x.standing),
    # the sit-down, after its buffer: exp(-0.5 ||q0 - q||^2) alpha / (pi/2) with q without wheels
    "un_stand":    (-3.0,  "sitting",  lambda x: np.maximum((math.pi / 2 - x.alpha) / (math.pi / 2) * 3, 0)),
    "sit_down":    (2.65,  "sitting",  lambda x: np.minimum(x.alpha, math.pi / 2) / (math.pi / 2)),
    "sit_dof_vel": (-0.015, "sitting", lambda x: np.sum(x.qd[:, x.sit_joints] ** 2, 1)),
    "sit_dof_pos": (3.0,   "sitting",  lambda x: np.exp(-0.5 * np.sum((Q0_LEG - x.q[:, LEG_JOINTS]) ** 2, 1))
                    * x.alpha / (math.pi / 2)),
}
TERMS = tuple(REWARD_TERMS)                                   # the reward terms, in order
# the weights as settings, env.rewards.<term>, with two switches
Rewards = dataclasses.make_dataclass("Rewards", [(name, float, field(default=row[0])) for name, row in
                                                 REWARD_TERMS.items()] + [
    ("dt_scale", bool, field(default=True)),                  # legged_gym multiplies reward scales by dt
    ("sit_dof_vel_legs_only", bool, field(default=False))])   # Table II's r_dof_vel over the 12 leg
                                                              # joints (D16: all 16)


@dataclass
class Sim:
    """Bullet and the worker processes."""
    substeps: int = 4                       # physics steps per 0.02 s policy step: legged_gym's 200 Hz
    solver_iterations: int = 20             # chosen: fewer let the robot sag
    wheel_friction: float = 1.0             # chosen, x ground 1.0: Bullet's 0.5 x 0.5 lets the legs splay
    robots_per_world: int = 32              # chosen: Bullet's solver slows past ~32 per world
    num_workers: int = field(default_factory=lambda: min(2, os.cpu_count() or 1))  # one per core
    worker_timeout_s: float = 120.0         # a worker silent this long is hung (a step of 128 robots
                                            # takes ~0.1 s); its build gets this (at least
                                            # BUILD_TIMEOUT_MIN_S) once more per 256 robots


GROUPS = {"commands": Commands, "tasks": Tasks, "control": Control, "disturb": Disturbances,
          "terrain": Terrain, "rewards": Rewards, "sim": Sim}


@dataclass
class EnvConfig:
    """Settings of the AoW environment: three of the run, the rest in GROUPS."""
    num_envs: int = 64                      # paper 4096 on GPU; a CPU-sized default
    seed: int = 0                           # same seed and settings: same trajectories
    task_weights: tuple = (1.0, 1.0, 5.0)   # paper Sec. III: walk, duck, stand-up
    commands: Commands = field(default_factory=Commands)
    tasks: Tasks = field(default_factory=Tasks)
    control: Control = field(default_factory=Control)
    disturb: Disturbances = field(default_factory=Disturbances)
    terrain: Terrain = field(default_factory=Terrain)
    rewards: Rewards = field(default_factory=Rewards)
    sim: Sim = field(default_factory=Sim)


GROUP_OF = {f.name: group for group, kind in GROUPS.items() for f in dataclasses.fields(kind)}
# settings by their names before the grouping (configs saved then): name -> group.name
LEGACY = {**{name: f"{group}.{name}" for name, group in GROUP_OF.items()},
          "terrain": "terrain.on", "terrain_levels": "terrain.levels", "terrain_tile_m": "terrain.tile_m",
          "terrain_bump_m": "terrain.bump_m", "terrain_curriculum": "terrain.curriculum",
          "terrain_start_level": "terrain.start_level", "reward_dt_scale": "rewards.dt_scale"}


def with_settings(cfg: EnvConfig, **settings) -> EnvConfig:
    """A copy of cfg with settings changed: num_envs, seed, task_weights; a group as a dict of
    its fields; a field by its name alone (unique over the groups) or by its name before the
    grouping (LEGACY); `weights`, the old dict of reward weights. A ValueError names the rest."""
    cfg = copy.deepcopy(cfg)
    for key, value in settings.items():
        if key in ("num_envs", "seed", "task_weights"):
            setattr(cfg, key, value)
        elif key in GROUPS and isinstance(value, dict) or key == "weights":
            group = getattr(cfg, "rewards" if key == "weights" else key)
            for name, v in value.items():
                if not hasattr(group, name):
                    raise ValueError(f"EnvConfig: {key} has no setting {name!r}")
                setattr(group, name, v)
        elif key in LEGACY:
            group, name = LEGACY[key].split(".")
            setattr(getattr(cfg, group), name, value)
        else:
            raise ValueError(f"EnvConfig: no setting named {key!r}")
    return cfg


def regrouped(changes: dict) -> dict:
    """{"group.name": value} -> {group: {name: value}}, with_settings' group form."""
    out = {}
    for key, value in changes.items():
        group, name = key.split(".")
        out.setdefault(group, {})[name] = value
    return out


def env_config(**settings) -> EnvConfig:
    """EnvConfig's defaults with settings (with_settings' forms): env_config(num_envs=8, kp=40.0)."""
    return with_settings(EnvConfig(), **settings)


def by_name(cfg: EnvConfig) -> dict:
    """Every grouped setting by its field name alone (unique over the groups): name -> value."""
    return {name: getattr(getattr(cfg, group), name) for name, group in GROUP_OF.items()}


# settings that are gone, with the value that meant "off": a config with that value loads, any
# other is refused. leg_speed_cap was Bullet's per-body speed limit, which held the wheels at
# the legs' 7.5 rad/s in the teachers' recordings (EXPERIMENTS.md#teachers-3); walk_prefix_turns
# gave stand-up prefixes turning commands, no gain at seeds 1, 2 (EXPERIMENTS.md#prefix-turns)
RETIRED = {"control.leg_speed_cap": 0.0, "tasks.walk_prefix_turns": False}


def drop_retired(env: dict) -> dict:
    """env (grouped or flat) without its RETIRED settings; a ValueError if one is not off."""
    env = copy.deepcopy(env)
    for key, off in RETIRED.items():
        group, name = key.split(".")
        for where in (env, env.get(group) if isinstance(env.get(group), dict) else {}):
            if name in where and where.pop(name) != off:
                raise ValueError(f"env.{key} is no longer supported (only {off!r}); such a run cannot be loaded")
    return env


def upgrade_settings(env: dict) -> tuple:
    """config.json's env settings -> (group -> {name: value}, a schedule). A config saved before
    the grouping names settings flat: each goes to its group (env_aow.LEGACY), the old reward
    weights to rewards, and the curriculum settings become the schedule they amount to (the
    same values at every iteration). A ValueError names what cannot be mapped."""
    env = drop_retired(env)
    if all(key in GROUPS and isinstance(value, dict) for key, value in env.items()):
        return env, {}
    env, schedule = dict(env), {}
    pop = lambda *keys: [env.pop(k, 0) for k in keys]            # noqa: E731  (0: off)
    if pop("task_weights_from")[0]:
        raise ValueError("env.task_weights_from (late task weights) is no longer supported; "
                          "such a run cannot be loaded")
    env.pop("task_weights_late", None)
    start, end = pop("actuator_from", "actuator_iters")
    if end and env.get("actuator_model"):             # the drive in a share of new episodes 0 -> 1
        env["drive_share"] = 0.0
        schedule.setdefault(start, {})["env.control.drive_share"] = {"ramp": [0.0, 1.0], "until": end}
    start, end, loose = pop("vel_limit_from", "vel_limit_iters", "vel_limit_start")
    if end and env.get("joint_vel_termination"):      # none before start, then loose -> x 1
        env["joint_vel_termination"] = start == 0
        schedule.setdefault(start, {}).update({"env.disturb.joint_vel_termination": True,
                                               "env.disturb.vel_limit_scale": {"ramp": [loose, 1.0], "until": end}})
    start, late = pop("sit_buffer_from", "sit_buffer_late_s")
    if start:
        schedule.setdefault(start, {})["env.tasks.sit_buffer_s"] = late
    if start := pop("walk_prefix_from")[0]:           # every one walking first before start
        schedule.setdefault(start, {})["env.tasks.walk_prefix_prob"] = env["walk_prefix_prob"]
        env["walk_prefix_prob"] = [1.0, 1.0]
    if unknown := sorted(set(env) - set(LEGACY) - {"weights"}):
        raise ValueError(f"env settings {unknown} are no longer known; such a run cannot be loaded")
    nested = {"rewards": dict(env.pop("weights", {}))}
    for key, value in env.items():
        group, name = LEGACY[key].split(".")
        nested.setdefault(group, {})[name] = value
    return nested, schedule


def scheduled(schedule: dict, it: int) -> dict:
    """The env settings a schedule sets at iteration it (dotted key -> value): each key's entry
    of the latest iteration <= it; a ramp goes linearly from a at its iteration to b at until."""
    out = {}
    for start in sorted(schedule, key=int):
        if int(start) > it:
            break
        for key, value in schedule[start].items():
            if isinstance(value, dict):
                (a, b), end = value["ramp"], value["until"]
                value = a + (b - a) * min(1.0, max(0.0, (it - int(start)) / (end - int(start))))
            out[key] = value
    return out


# what a schedule (multiamp.py) may change between iterations: each is read at every step or reset
SCHEDULABLE = {"control.drive_share", "disturb.vel_limit_scale", "disturb.joint_vel_termination",
               "tasks.sit_buffer_s", "tasks.walk_prefix_prob", "rewards.yaw_rate"}

def task_shares(x) -> np.ndarray:
    """walk_prefix_prob as the (duck, stand-up) shares: one number is both."""
    return np.resize(np.asarray(x, dtype=float).reshape(-1), 2)


def numbers(x):
    """x as a flat float array, or None where it is no list of numbers (a setting's check)."""
    try:
        return np.asarray(x, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        return None


def shares_ok(x) -> bool:
    """One or two numbers in [0, 1] (EnvConfig.walk_prefix_prob)."""
    x = numbers(x)
    return x is not None and x.size in (1, 2) and bool(((x >= 0) & (x <= 1)).all())


# Each setting's range, declared beside its group (tests/test_env.py checks that every field
# has one): "range" two numbers low to high, ">0", ">=0", "[0,1]", "int>=1", "int>=0", "bool",
# "finite" any finite number, "3>0" three positive numbers, "shares" one or two in [0, 1]
RULES = {
    "commands": {"cmd_vx": "range", "cmd_vy": "range", "cmd_yaw": "range", "cmd_resample_s": ">0",
                 "nav_vx": "range", "nav_yaw": "range"},
    "tasks": {"episode_s": ">0", "sit_time_s": "range>=0", "sit_buffer_s": ">=0", "walk_prefix_s": "range>=0",
              "walk_prefix_vx": "finite", "walk_prefix_prob": "shares", "table_clearance": ">0",
              "table_size": "3>0", "table_dist": "range>=0", "goal_behind": ">=0", "duck_cmd_vx": ">=0",
              "table_terminates": "bool", "hop_limit_m": ">=0", "reset_joint_noise": ">=0", "reset_vel_noise": ">=0"},
    "control": {"kp": ">0", "kd": ">=0", "action_scale": ">0", "clip_actions": ">0", "leg_torque_limit": ">0",
                "wheel_vel_scale": ">0", "wheel_torque_limit": ">0", "actuator_model": "bool",
                "actuator_tau_s": ">=0", "actuator_latency_steps": "int>=0", "actuator_saturation_nm": ">=0",
                "actuator_speed_rad_s": ">0", "drive_share": "[0,1]"},
    "disturb": {"joint_vel_termination": "bool", "leg_vel_limit": ">0", "wheel_vel_limit": ">0",
                "vel_limit_scale": ">0", "vel_limit_steps": "int>=1", "pushes": "bool", "push_interval_s": ">0",
                "push_vel": ">=0", "timed_pushes": "bool", "timed_push_alpha_deg": ">0",
                "timed_push_alpha_min_deg": ">=0", "timed_push_prob": "[0,1]", "timed_push_vel": "finite",
                "randomize_friction": "bool", "friction_range": "range>0", "randomize_payload": "bool",
                "payload_range": "range", "payload_kg": "finite"},
    "terrain": {"on": "bool", "levels": "int>=1", "tile_m": ">0", "bump_m": ">=0", "curriculum": "bool",
                "start_level": "int>=0"},
    "rewards": {**{name: "finite" for name in REWARD_TERMS}, "dt_scale": "bool", "sit_dof_vel_legs_only": "bool"},
    "sim": {"substeps": "int>=1", "solver_iterations": "int>=1", "wheel_friction": ">0",
            "robots_per_world": "int>=1", "num_workers": "int>=0", "worker_timeout_s": ">0"},
}


def _real(x) -> bool:
    return type(x) in (int, float) and math.isfinite(x)


def rule_holds(rule: str, v) -> bool:
    """Does value v keep a RULES rule?"""
    pair = isinstance(v, (tuple, list)) and len(v) == 2 and all(map(_real, v)) and v[0] <= v[1]
    return {"range": pair, "range>=0": pair and v[0] >= 0, "range>0": pair and v[0] > 0,
            ">0": _real(v) and v > 0, ">=0": _real(v) and v >= 0, "[0,1]": _real(v) and 0 <= v <= 1,
            "int>=1": type(v) is int and v >= 1, "int>=0": type(v) is int and v >= 0, "bool": type(v) is bool,
            "finite": _real(v), "shares": shares_ok(v) and all(map(_real, np.ravel(v).tolist())),
            "3>0": isinstance(v, (tuple, list)) and len(v) == 3 and all(_real(x) and x > 0 for x in v)}[rule]


RULE_TEXT = {"range": "two numbers, low to high", "range>=0": "two numbers >= 0, low to high",
             "range>0": "two numbers > 0, low to high", ">0": "a number > 0", ">=0": "a number >= 0",
             "[0,1]": "a number in [0, 1]", "int>=1": "an integer >= 1", "int>=0": "an integer >= 0",
             "bool": "true or false", "finite": "a finite number", "shares": "1 or 2 numbers in [0, 1]",
             "3>0": "three numbers > 0"}


def check_ranges(cfg: EnvConfig) -> None:
    """Every setting of every group within its RULES range: a ValueError naming the first that
    is not, its value and its rule."""
    for group, rules in RULES.items():
        for name, rule in rules.items():
            value = getattr(getattr(cfg, group), name)
            if not rule_holds(rule, value):
                raise ValueError(f"env.{group}.{name}={json_value(value)}: must be {RULE_TEXT[rule]}")


def json_value(v) -> str:
    return json.dumps(list(v) if isinstance(v, tuple) else v)


def check_config(cfg: EnvConfig) -> None:
    """Refuse impossible settings with a message naming the field: each setting's range
    (check_ranges), then the relations between them."""
    check_ranges(cfg)
    w = np.asarray(cfg.task_weights, dtype=float).reshape(-1)
    for bad, msg in ((w.shape != (NUM_TASKS,), "task_weights needs 3 weights (walk, duck, standup)"),
                     ((w < 0).any() or w.sum() <= 0, "task_weights must be >= 0, not all zero"),
                     (cfg.num_envs < (w > 0).sum(), "num_envs is below the number of weighted tasks"),
                     (cfg.sim.num_workers > cfg.num_envs, "num_workers must be in [0, num_envs]"),
                     (w.shape == (NUM_TASKS,) and w[TASK_STANDUP] > 0 and cfg.tasks.walk_prefix_s[1]
                      + cfg.tasks.sit_time_s[1] + cfg.tasks.sit_buffer_s >= cfg.tasks.episode_s,
                      "walk prefix + sit time + buffer >= episode_s"),
                     (cfg.disturb.push_interval_s < 0.02, "push_interval_s must be at least one policy step (0.02 s)"),
                     (not cfg.disturb.timed_push_alpha_min_deg < cfg.disturb.timed_push_alpha_deg <= 90,
                      "timed_push_alpha_min_deg and timed_push_alpha_deg need 0 <= min < max <= 90"),
                     (cfg.terrain.on and not (cfg.terrain.start_level < cfg.terrain.levels and cfg.terrain.tile_m >= 2),
                      "terrain needs start_level < levels and tile_m >= 2")):
        if bad:
            raise ValueError(f"EnvConfig: {msg} (task_weights {cfg.task_weights}, num_envs {cfg.num_envs})")


