"""Using a trained Multi-AMP policy: the skills table, robustness, export, a GIF of the showcase.

Paper: Vollenweider et al., arXiv:2203.14912. Sec. III: the skills a policy must show
(walk with velocity tracking, duck under a table, stand up on the hind wheels, drive on
two wheels, sit down again) and the selector switches between them; Sec. III-B: the
sit-down's touchdown, gentler with the reversed stand-up as its prior; Sec. III-C: the
disturbances the policy is trained against.

  eval        fixed-seed episodes of every skill the run trained -> a table and eval.json, with
              a style-fidelity score per style with data (does the policy move like its clips?)
  robustness  every skill under one disturbance at a time (Sec. III-C) -> eval.json's "robustness"
  export      TorchScript, ONNX and policy.json (observation columns and scales, action meaning,
              joint order, gains, rates) of a checkpoint
  play        a scripted tour of the selector changes -> play.gif, curves.png, policy.pt; with
              --gui a live PyBullet window instead, one robot steered by keys (both in viewer.py)
  fig5, fig6, seeds   the paper's figures and the README's seeds table (viewer.py, figures.py)

Shell: python evaluate.py eval --checkpoint runs/paper/checkpoint.pt [--robots 32]
       python evaluate.py play --run-name paper
A checkpoint carries its settings (multiamp.py writes them; ppo.py reads them back), so this
file needs only env_aow.py, ppo.py, motion_data.py, style_fidelity.py and figures.py beside it
(viewer.py for play and fig5). Every robot is scored on its FIRST episode, under the policy's mean
action, CALM: no pushes, no randomised friction or payload.
Imports: numpy, torch, onnx (export only), env_aow, ppo, motion_data, style_fidelity (the style
score), figures (the tables and figures).
Dimensions: T steps, N robots, P = 50 phi dims.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import re
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
import torch

import env_aow
import figures
import motion_data as md
import ppo
import style_fidelity
from env_aow import PHASE_SIT, PHASE_STOOD
from ppo import CheckpointError

ROOT = Path(__file__).resolve().parent


class EvalError(ValueError):
    """A run or an option that cannot be evaluated; one line, naming the file or the option.
    (A file that is no checkpoint or shipped policy is ppo.CheckpointError, printed alike.)"""


def load_policy(path: Path):
    """ppo.load_policy for this robot: a checkpoint.pt, or a shipped policy.pt with its
    policy.json. -> (act: raw obs (N, O) -> mean actions (N, A), the run's settings, its iteration)"""
    return ppo.load_policy(path, env_aow.NUM_OBS, env_aow.NUM_ACTIONS)


# what a training run may randomise, switched off for the evaluation (the robustness table
# switches them on one at a time); the plane instead of terrain; each row its own robots per task
CALM = {"pushes": False, "timed_pushes": False, "randomize_friction": False, "randomize_payload": False,
        "terrain": False, "walk_prefix_prob": 1.0}   # 1: every robot walks the prefix its row sets


def env_config(config: dict, **env_overrides) -> "env_aow.EnvConfig":
    """The run's env settings as its schedule ends (every ramp done: the robot the preset
    trains for, whatever iteration a checkpoint is of), another run's robot (robustness
    --robot-of), CALM, then the overrides (by name, env_aow.with_settings)."""
    try:
        env, schedule = env_aow.upgrade_settings(config["env"])
    except ValueError as err:
        raise EvalError(str(err)) from None
    schedule.update(config.get("schedule", {}))
    final = {key[4:]: value for key, value in env_aow.scheduled(schedule, math.inf).items()}
    cfg = env_aow.with_settings(env_aow.env_config(**env), **env_aow.regrouped(final))
    cfg = env_aow.with_settings(cfg, **{**config.get("robot", {}), **CALM, **env_overrides})
    cfg.sim.num_workers = min(cfg.sim.num_workers, cfg.num_envs)
    return cfg


def env_for(config: dict, **env_overrides):
    """A fresh AoW environment of env_config."""
    return env_aow.AowEnv(env_config(config, **env_overrides))


def run_episodes(act, env, max_steps: int):
    """Every robot's FIRST episode under the deterministic policy; per-step state records.

    Returns (states: dict key -> (T, N) or (T, N, k) arrays, alive: (T, N) bool with the
    steps each robot was still in its first episode, fell: (N,) bool).
    """
    obs = env.reset()
    alive, fell = torch.ones(env.num_envs, dtype=torch.bool), torch.zeros(env.num_envs, dtype=torch.bool)
    records, alive_t = defaultdict(list), []
    for _ in range(max_steps):
        obs, _, dones, extras = env.step(act(obs))
        alive_t.append(alive.clone())
        for key, value in extras["state"].items():
            records[key].append(torch.as_tensor(value).clone())
        for key in ("style", "phi", "phi_next"):         # the style score's transitions
            records[key].append(extras[key].clone())
        fell |= alive & dones & ~extras["time_outs"]
        alive &= ~dones
        if not alive.any():
            break
    return ({k: torch.stack(v).numpy() for k, v in records.items()},
            torch.stack(alive_t).numpy(), fell.numpy())


def mean_or_nan(x: np.ndarray) -> float:
    return float(x.mean()) if x.size else float("nan")


TURNING_RAD_S = 0.3         # a walk command with |yaw rate| from here on counts as a turn


def walk_metrics(s: dict, alive: np.ndarray, fell: np.ndarray, dt: float) -> dict:
    """Velocity tracking after the first second (which starts from rest), falls, posture."""
    settled = alive.copy()
    settled[: int(1.0 / dt)] = False
    back = s["command"][..., 0] < 0                      # (T, N) commanded backwards
    yaw_cmd = np.abs(s["command"][..., 2])                # (T, N)
    turning = settled & (yaw_cmd >= TURNING_RAD_S)
    turner = yaw_cmd[0] >= TURNING_RAD_S                  # (N,) by the first command
    return {"lin_vel_error_m_s": float(s["lin_vel_error"][settled].mean()),
            "ang_vel_error_rad_s": float(s["ang_vel_error"][settled].mean()),
            "fall_rate": float(fell.mean()),
            # the same error split by the sign of the commanded vx
            "lin_vel_error_forward_m_s": mean_or_nan(s["lin_vel_error"][settled & ~back]),
            "lin_vel_error_backward_m_s": mean_or_nan(s["lin_vel_error"][settled & back]),
            # the yaw error where a turn is commanded, beside the commanded |yaw rate| there:
            # equal numbers mean the robots do not turn at all
            "ang_vel_error_turning_rad_s": mean_or_nan(s["ang_vel_error"][turning]),
            "commanded_yaw_turning_rad_s": mean_or_nan(yaw_cmd[turning]),
            "fall_rate_turning": mean_or_nan(fell[turner]),
            # of fall_rate: the episodes the joint-velocity limits ended (Sec. III-C, D26)
            "fall_rate_joint_limit": float((s["too_fast"] & alive).any(0).mean()),
            "fall_rate_straight": mean_or_nan(fell[~turner]),
            # the walk clips drive at 0.639 m (data/README.md): lower is a crouch
            "mean_base_height_m": float(s["base_height"][settled].mean())}


def duck_metrics(s: dict, alive: np.ndarray, fell: np.ndarray, dt: float) -> dict:
    """Success: past the goal behind the table without touching it and without a fall."""
    touched = (s["table_contact"] & alive).any(0)
    reached = ((s["goal_dx"] <= 0.0) & alive).any(0)
    return {"success_rate": float((reached & ~touched & ~fell).mean()),
            "touched_table": float(touched.mean()), "fall_rate": float(fell.mean()),
            # how deep it crouched: the lowest base height, mean over robots
            "lowest_base_m": float(np.where(alive, s["base_height"], np.inf).min(0).mean())}


def standup_metrics(s: dict, alive: np.ndarray, fell: np.ndarray, dt: float):
    """Stand-up and sit-down rows of the table from the records of run_episodes.

    s: key -> (T, N) per-step state of env_aow (phase: env_aow.PHASE_*);
    alive: (T, N) steps of each robot's first episode; fell: (N,) it ended by a failure.
    """
    N = alive.shape[1]
    last = s["phase"][np.maximum(alive.sum(0) - 1, 0), np.arange(N)]       # (N,) at its end
    standing = s["standing"] & alive & (s["phase"] < PHASE_SIT)            # (T, N) before sit
    stood, drive = standing.any(0), standing & (s["phase"] == PHASE_STOOD)
    nan = float("nan")
    stand = {"stand_rate": float(stood.mean()),
             # a switch ends in the new skill: it stood and did not fall before the sit command
             "success_rate": float((stood & ~(fell & (last < PHASE_SIT))).mean()),
             "stand_duration_s": float(standing.sum(0).mean() * dt),
             "two_wheel_tracking_error_m_s": float(s["nav_error"][drive].mean()) if drive.any() else nan}
    # sit-down: back on four wheels (front contact, trunk within 30 deg of level) at the end
    # of an episode that did not fall; touchdown = the front wheels' first contact after the
    # sit command, peaks over +-0.1 s around it while the robot is still in that episode
    sat = stood & ~fell & (s["phase"][-1] == PHASE_SIT) & s["front_contact"][-1] \
        & (s["alpha"][-1] > math.radians(60.0))
    sitting = (s["phase"] == PHASE_SIT) & alive
    touch = sitting[1:] & s["front_contact"][1:] & ~s["front_contact"][:-1]    # (T-1, N)
    peaks = {"base_vz": [], "knee_torque": [], "front_force": [], "knee_lead": []}
    for robot in np.flatnonzero(stood & touch.any(0)):
        step = int(np.argmax(touch[:, robot])) + 1
        window = slice(max(step - 5, 0), step + 6)
        for key in ("base_vz", "knee_torque", "front_force"):
            peaks[key].append(np.abs(s[key][window, robot][alive[window, robot]]).max())
        peaks["knee_lead"].append(knee_lead(s, robot, int(np.argmax(sitting[:, robot])), step) * dt)
    mean = lambda key: float(np.mean(peaks[key])) if peaks[key] else nan        # noqa: E731
    sit = {"success_rate": float(sat.sum() / stood.sum()) if stood.any() else nan,
           "peak_vertical_speed_m_s": mean("base_vz"), "peak_knee_torque_Nm": mean("knee_torque"),
           "peak_front_wheel_force_N": mean("front_force"),
           # Fig. 5's order: share of sit-downs whose hind knees lead the tilt, and by how long
           "knee_first_rate": float(np.mean(np.array(peaks["knee_lead"]) > 0)) if peaks["knee_lead"] else nan,
           "knee_lead_s": mean("knee_lead"),
           # of the robots that stood: sit-downs the joint-velocity limits ended (Sec. III-C, D26)
           "ended_by_joint_limit": float((s["too_fast"] & sitting).any(0)[stood].mean()) if stood.any() else nan}
    return stand, sit


def knee_lead(s: dict, robot: int, sit_step: int, touch_step: int) -> int:
    """Steps by which the hind knees lead the trunk's tilt between the sit command and the
    touchdown (Fig. 5: the prior lowers the centre of gravity with the hind knees first):
    the step the trunk passes half its tilt (alpha, standing 0 -> four wheels pi/2) minus the
    step the hind knees pass half their largest flexion change. > 0: knees first."""
    window = slice(sit_step, touch_step + 1)
    knee = np.abs(s["hind_knee_q"][window, robot] - s["hind_knee_q"][sit_step, robot])
    tilt = s["alpha"][window, robot] - s["alpha"][sit_step, robot]
    return int(np.argmax(tilt >= 0.5 * tilt[-1])) - int(np.argmax(knee >= 0.5 * knee.max()))


def style_score(name: str, records: dict, alive: np.ndarray, fell: np.ndarray, dt: float) -> dict:
    """style_fidelity.score of the transitions the policy made under style `name`: does it
    move like that style's clips?"""
    return style_fidelity.score(name, env_aow.AowEnv.STYLE_NAMES.index(name), records, alive, dt)


def json_safe(x):
    """NaN and inf as None, through dicts and lists (JSON has neither)."""
    if isinstance(x, dict):
        return {k: json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    return None if isinstance(x, float) and not math.isfinite(x) else x


def skill_episodes(act, config: dict, task: str, episodes: int, seed: int, **overrides):
    """Every robot on `task` for one episode (run_episodes) -> (states, alive, fell, dt)."""
    weights = tuple(float(t == task) for t in env_aow.AowEnv.TASK_NAMES)
    shown = ", ".join(f"{k} {v}" for k, v in overrides.items())
    print(f"evaluate: {task}, {episodes} robots" + (f" ({shown})" if shown else ""), file=sys.stderr)
    env = env_for(config, num_envs=episodes, seed=seed, task_weights=weights, **overrides)
    try:
        return (*run_episodes(act, env, int(env.cfg.tasks.episode_s / env.dt) + 1), env.dt)
    finally:
        env.close()


def evaluate(path: Path, episodes: int = 32, seed: int = 12345, out_dir: Path = None) -> dict:
    """The skills table of the README, written to eval.json in out_dir (default: beside path)."""
    if episodes < 1:
        raise EvalError(f"--robots {episodes}: evaluate at least one robot per skill")
    act, config, iteration = load_policy(path)
    table = {"checkpoint": str(path), "iteration": iteration, "robots": episodes}
    styled = skill_rows(table, act, config, episodes, seed)
    table["style"] = {name: style_score(name, *records) for name, records in styled.items()}
    if accuracy := disc_accuracy(Path(path), iteration):
        table["disc_accuracy"] = accuracy
    write_eval(Path(out_dir or Path(path).parent) / "eval.json", table)
    return table


def disc_accuracy(checkpoint: Path, iteration: int, last: int = 500) -> dict:
    """Each D^i's accuracy (policy vs data, metrics.csv's disc/<style>/accuracy) averaged over
    the last `last` iterations up to the checkpoint's, from the run's metrics.csv beside it (or
    two folders up, for kept/<it>/checkpoint.pt); {} for a policy without one."""
    run = next((d for d in list(checkpoint.parents)[0:3:2] if (d / "metrics.csv").is_file()), None)
    if run is None:
        return {}
    rows = [r for r in figures.read_metrics(run) if iteration - last < float(r["iteration"]) <= iteration]
    keys = [k for k in (rows[0] if rows else {}) if k.startswith("disc/") and k.endswith("/accuracy")]
    return {k.split("/")[1]: mean_or_nan(np.array([float(r[k]) for r in rows if r[k]])) for k in keys}


def skill_rows(table: dict, act, config: dict, episodes: int, seed: int) -> dict:
    """The rows of every task the run trained, into table. -> style: the episodes that show it"""
    weight = dict(zip(env_aow.AowEnv.TASK_NAMES, config["task_weights"]))

    def episodes_of(task: str, **overrides):
        return skill_episodes(act, config, task, episodes, seed, **overrides)

    styled = {}
    if weight["walk"] > 0:
        styled["walk"] = episodes_of("walk")
        table["walk"] = walk_metrics(*styled["walk"])
    if weight["duck"] > 0:
        for name, prefix in (("duck", 0.0), ("switch_walk_to_duck", 2.0)):
            records = episodes_of("duck", walk_prefix_s=(prefix, prefix))
            table[name] = duck_metrics(*records)
            styled.setdefault("duck", records)
    if weight["standup"] > 0:
        # the sit command 5 s after the stand command for every robot (at 7 s after a 2 s walk)
        for name, prefix in (("standup", 0.0), ("switch_walk_to_stand", 2.0)):
            records = episodes_of("standup", walk_prefix_s=(prefix, prefix), sit_time_s=(5.0, 5.0))
            table[name], sit = standup_metrics(*records)
            if name == "standup":
                table["sitdown"] = sit
                table["switch_stand_to_sit"] = {"success_rate": sit["success_rate"]}
                styled["sit"] = records
    return styled


def write_eval(out: Path, table: dict) -> None:
    """table -> out (strict JSON), saying so when it replaces a file; what an earlier table of
    the same checkpoint and iteration holds beside table's keys (its robustness tables, its
    skills table) stays in it."""
    old = read_eval(out)
    if out.is_file():
        print(f"evaluate: overwriting {out}", file=sys.stderr)
    if same_policy(old, table):
        table = {**old, **table}
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(json_safe(table), indent=2, allow_nan=False))


def read_eval(path: Path) -> dict:
    """An eval.json's table; {} for none, or for one that is not a JSON object (it is replaced)."""
    try:
        table = json.loads(path.read_text()) if path.is_file() else {}
    except (ValueError, UnicodeDecodeError):
        print(f"evaluate: {path} is not JSON; it will be replaced", file=sys.stderr)
        return {}
    return table if isinstance(table, dict) else {}


def same_policy(a: dict, b: dict) -> bool:
    """The same checkpoint file (relative, absolute or through a link) at the same iteration."""
    where = lambda table: os.path.realpath(table["checkpoint"]) if table.get("checkpoint") else None   # noqa: E731
    return (where(a), a.get("iteration")) == (where(b), b.get("iteration"))


def format_eval(table: dict) -> str:
    lines = [f"evaluation of {table['checkpoint']} (iteration {table['iteration']}, "
             f"{table['robots']} robots per skill, fixed seed)"]
    lines += [f"  {skill:22s} " + ", ".join(f"{k} {v:.3f}" for k, v in values.items())
              for skill, values in table.items() if isinstance(values, dict) and skill != "style"]
    for name, v in table.get("style", {}).items():     # 0.5: moves like its data
        gaps = ", ".join(f"{col} {gap}" for col, gap in v.get("largest_gaps", []))
        ci = " ({:.3f}-{:.3f})".format(*v["nn_ci"]) if "nn_ci" in v else ""
        lines.append(f"  {'style ' + name:22s} auc {v['auc']:.3f}, nn_distance {v['nn_distance']:.3f}{ci}, "
                     f"{v['transitions']} transitions; largest gaps: {gaps}")
    return "\n".join(lines)


# ========== robustness (Sec. III-C): the skills under the disturbances the paper trains against
ROBUSTNESS = {                           # condition -> env overrides, one disturbance at a time
    "nominal": {},
    "random_pushes": {"pushes": True, "push_interval_s": 5.0},          # two kicks in every episode
    "timed_pushes": {"timed_pushes": True, "timed_push_prob": 1.0},     # every stand-up kicked
    # the same kick forwards: env_aow's backwards kick should be the worse of the two
    "timed_pushes_forward": {"timed_pushes": True, "timed_push_prob": 1.0, "timed_push_vel": -0.5},
    "actuator_model": {"actuator_model": True},
    # and with an electric drive's torque-speed curve (Isaac Lab's ANYdrive 3: 120 Nm, 7.5 rad/s)
    "torque_speed": {"actuator_model": True, "actuator_saturation_nm": 120.0},
    "friction_0.5": {"wheel_friction": 0.5},
    "friction_1.25": {"wheel_friction": 1.25},
    "payload_-5kg": {"payload_kg": -5.0},
    "payload_+5kg": {"payload_kg": 5.0},
    # the walk on every third terrain level (duck and stand-up stay on the plane, env_aow)
    **{f"terrain_level_{k}": {"terrain": True, "terrain_curriculum": False, "terrain_start_level": k}
       for k in (0, 3, 6, 9)},
}


# the robot's side of a run's env: its leg drives and the joint-velocity limits that end an
# episode; `robustness --robot-of FILE` puts a policy on the robot of another run (its
# config.json, or a shipped policy.json), so that policies trained on different robots meet
# the same conditions
ROBOT_KEYS = ("actuator_model", "actuator_tau_s", "actuator_latency_steps", "actuator_saturation_nm",
              "actuator_speed_rad_s", "joint_vel_termination", "leg_vel_limit",
              "wheel_vel_limit", "vel_limit_steps")


def settings_by_name(config: dict) -> dict:
    """A run's env settings at its last iteration, by field name (EnvConfig's defaults for
    those it predates)."""
    return env_aow.by_name(env_config(config))


def robot_settings(config: dict) -> dict:
    """A run's config -> its ROBOT_KEYS settings (EnvConfig's defaults for those it predates)."""
    env = settings_by_name(config)
    return {key: env[key] for key in ROBOT_KEYS}


def robot_of(path: Path) -> tuple:
    """A run's config.json or a policy.json -> (its preset's name, its ROBOT_KEYS settings;
    EnvConfig's defaults for those it predates)."""
    try:
        config = json.loads(Path(path).read_text())
        config = config.get("config", config)                  # policy.json holds the run's config
        return str(config["preset"]), robot_settings(config)
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as err:
        raise EvalError(f"--robot-of {path}: not a run's config.json or a policy.json ({err!r})") from None


def robustness(path: Path, episodes: int = 16, seed: int = 12345, out_dir: Path = None,
               robot: Path = None) -> dict:
    """Each trained skill's success (the walk: its error and falls) under each ROBUSTNESS
    condition -> eval.json's "robustness" (beside path, or in out_dir); with robot (a config.json
    or policy.json) on that run's robot (robot_of), into "robustness_on_<its preset>"."""
    if episodes < 1:
        raise EvalError(f"--robots {episodes}: evaluate at least one robot per skill and condition")
    act, config, iteration = load_policy(path)
    preset = None
    if robot is not None:
        preset, settings = robot_of(robot)
        config = {**config, "robot": settings}           # env_config: after the run's own
    weight = dict(zip(env_aow.AowEnv.TASK_NAMES, config["task_weights"]))
    rows = {}
    for condition, overrides in ROBUSTNESS.items():
        row = rows[condition] = {}
        # terrain holds the walk alone; a timed push kicks the stand-up alone
        runs = {"walk"} if overrides.get("terrain") else {"standup"} if overrides.get("timed_pushes") \
            else {"walk", "duck", "standup"}
        weight_of = {task: weight[task] * (task in runs) for task in weight}
        if weight_of["walk"] > 0:
            walk = walk_metrics(*skill_episodes(act, config, "walk", episodes, seed, **overrides))
            row.update(walk_error_m_s=walk["lin_vel_error_m_s"], walk_falls=walk["fall_rate"])
        # as the skills table's duck and stand-up rows: no walking first, the sit command at 5 s
        if weight_of["duck"] > 0:
            row["duck"] = duck_metrics(*skill_episodes(act, config, "duck", episodes, seed, walk_prefix_s=(0.0, 0.0),
                                                       **overrides))["success_rate"]
        if weight_of["standup"] > 0:
            stand, sit = standup_metrics(*skill_episodes(act, config, "standup", episodes, seed, walk_prefix_s=(0.0, 0.0),
                                                         sit_time_s=(5.0, 5.0), **overrides))
            row.update(standup=stand["success_rate"], sitdown=sit["success_rate"])
    key = "robustness" if robot is None else f"robustness_on_{preset}"
    rows = {"robots": episodes, **({} if robot is None else {"robot_of": preset, "robot_file": str(robot)}), **rows}
    write_eval(Path(out_dir or Path(path).parent) / "eval.json", {"checkpoint": str(path), "iteration": iteration, key: rows})
    return rows


def format_robustness(rows: dict) -> str:
    columns = list(next(v for v in rows.values() if isinstance(v, dict)))
    robot = f"{rows['robot_of']}'s robot" if "robot_of" in rows else "the robot it was trained on"
    lines = [f"robustness ({rows['robots']} robots per skill and condition, on {robot}): success rates, "
             "the walk's error",
             f"  {'condition':16s} " + " ".join(f"{c:>14s}" for c in columns)]
    lines += [f"  {name:16s} " + " ".join(f"{row[c]:14.3f}" if c in row else f"{'-':>14s}" for c in columns)
              for name, row in rows.items() if isinstance(row, dict)]
    return "\n".join(lines)


# what the exported policy reads and writes (env_aow.py's module docstring has the table)
OBS_COLUMNS = [((0, 3), "base linear velocity, base frame (m/s)"), ((3, 6), "base angular velocity, base frame (rad/s)"),
               ((6, 9), "gravity direction, base frame"), ((9, 12), "command vx, vy (m/s), yaw rate (rad/s)"),
               ((12, 24), "leg joint positions minus the default pose (rad), joint order without wheels"),
               ((24, 40), "16 joint velocities (rad/s), joint order"), ((40, 56), "the last actions"),
               ((56, 60), "one-hot style selector: walk, duck, stand, sit"),
               ((60, 63), "duck only, else 0: goal, table front, table back minus base x (world, m)")]


def contract(config: dict) -> dict:
    """What the exported policy reads and writes, with the run's own gains and scales."""
    env = settings_by_name(config)
    legs = [name for i, name in enumerate(md.JOINT_NAMES) if env_aow.IS_LEG[i]]
    return {
        "input": "float32 (n, 63) raw observations; column i is the physical value times scale[i]",
        "observation": [{"columns": list(cols), "meaning": what,
                         "scale": env_aow.OBS_SCALES[cols[0]:cols[1]].tolist()} for cols, what in OBS_COLUMNS],
        "output": "float32 (n, 16) mean actions in joint order; clip to +-clip_actions",
        "action": {"legs": "position target q0 + action_scale * a (rad) for a PD torque loop at the physics rate",
                   "wheels": "velocity target wheel_vel_scale * a (rad/s)",
                   "action_scale": env["action_scale"], "wheel_vel_scale": env["wheel_vel_scale"],
                   "clip_actions": env["clip_actions"]},
        "joint_order": list(md.JOINT_NAMES), "leg_joints": legs, "default_pose_rad": env_aow.Q0.tolist(),
        "pd": {"kp": env["kp"], "kd": env["kd"], "leg_torque_limit_Nm": env["leg_torque_limit"],
               "wheel_torque_limit_Nm": env["wheel_torque_limit"]},
        # the drive and limits it was trained on: the policy expects that robot (robot_of)
        "robot": robot_settings(config),
        "rate_hz": round(1 / env_aow.World.DT),
        "physics_hz": round(env["substeps"] / env_aow.World.DT)}


def export_policy(checkpoint: Path, out_dir: Path, onnx: bool = False) -> Path:
    """policy.pt (TorchScript: raw obs -> mean action, normaliser inside, no autograd),
    with onnx policy.onnx of the same, and policy.json (the run's settings, its iteration,
    its contract) of a checkpoint, into out_dir."""
    state = ppo.load_run(checkpoint)
    if onnx:
        onnx_package()                                   # before anything is written
    out_dir.mkdir(parents=True, exist_ok=True)
    agent = ppo.agent_from(state, env_aow.NUM_OBS, env_aow.NUM_ACTIONS)
    ppo.export_actor(agent, str(out_dir / "policy.pt"))
    if onnx:
        export_onnx(out_dir / "policy.pt", out_dir / "policy.onnx")
    std = agent.actor_critic.log_std.detach().exp().tolist()     # the noise training sampled with
    (out_dir / "policy.json").write_text(json.dumps({"iteration": state["iteration"], **contract(state["config"]),
                                                     "action_std": std, "config": state["config"]}, indent=2))
    return out_dir / "policy.pt"


def onnx_package():
    try:
        import onnx
    except ImportError:
        raise EvalError("export needs the onnx package: pip install -r requirements.txt") from None
    return onnx


def export_onnx(torchscript: Path, out: Path) -> Path:
    """The TorchScript actor as ONNX (opset 17, any batch size: input "obs", output "actions");
    needs the onnx package (requirements.txt)."""
    import warnings
    onnx = onnx_package()
    module = torch.jit.load(str(torchscript))
    with warnings.catch_warnings():                     # the TorchScript-based exporter is deprecated
        warnings.simplefilter("ignore")
        torch.onnx.export(module, (torch.zeros(1, env_aow.NUM_OBS),), str(out), dynamo=False, opset_version=17,
                          input_names=["obs"], output_names=["actions"],
                          dynamic_axes={"obs": {0: "n"}, "actions": {0: "n"}})
    onnx.checker.check_model(onnx.load(str(out)))
    return out


SHIPPED = ROOT / "policies" / "paper" / "policy.pt"


def policy_of(run_dir: Path, checkpoint) -> Path:
    """--checkpoint, else the run's checkpoint.pt; for `paper` without one, the shipped policy."""
    if checkpoint:
        return Path(checkpoint)
    if not (run_dir / "checkpoint.pt").exists() and run_dir.name == "paper" and SHIPPED.exists():
        print(f"evaluate: no {run_dir / 'checkpoint.pt'}: using the shipped {SHIPPED}", file=sys.stderr)
        return SHIPPED
    return run_dir / "checkpoint.pt"


def build_parser() -> argparse.ArgumentParser:
    """The command line: one subcommand per job, each with --run-name/--checkpoint."""
    parser = argparse.ArgumentParser(prog="evaluate.py", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    e = sub.add_parser("eval", help="fixed-seed episodes of every skill -> table, eval.json")
    e.add_argument("--robots", type=int, default=32, help="robots per skill")
    r = sub.add_parser("robustness", help="every skill under pushes, timed pushes (both ways), the drive "
                       "model, friction and payload changes, the walk on terrain levels -> eval.json's "
                       "robustness table")
    r.add_argument("--robots", type=int, default=16, help="robots per skill and condition")
    r.add_argument("--robot-of", default=None, type=Path, metavar="FILE", help="on the leg drives and "
                   "joint-velocity limits of this run (its config.json, or a policy.json) instead of the "
                   "policy's own")
    p = sub.add_parser("play", help="scripted selector changes -> play.gif, curves.png, policy.pt")
    p.add_argument("--gui", action="store_true", help="drive one robot live in PyBullet's window instead "
                   "(keys 1-4: walk, duck, stand up, sit down; arrows: the command)")
    p.add_argument("--seconds", type=float, default=None, help="--gui: close after this many seconds")
    x = sub.add_parser("export", help="policy.pt (TorchScript), policy.onnx and policy.json (the contract) "
                       "of a checkpoint, for deployment")
    x.add_argument("--out", required=True, help="folder to write into (created)")
    f = sub.add_parser("fig6", help="the paper's Fig. 6 from runs' metrics.csv: r_stand, its two-wheel "
                       "yaw tracking and the longest stand over iterations, a line per preset (mean, band "
                       "over seeds); prints when each run's r_stand reaches 90 %% of its final value")
    f.add_argument("runs", nargs="+", help="run folders, or run names under --runs-dir")
    f.add_argument("--out", required=True, type=Path, help="the PNG to write")
    f.add_argument("--runs-dir", default=str(ROOT / "runs"))
    t = sub.add_parser("seeds", help="the README's seeds table of runs' eval.json: a column per run, the "
                       "mean and the worst, * where a target is missed")
    t.add_argument("runs", nargs="+", help="run names under --runs-dir, folders holding eval.json, or eval.json files")
    t.add_argument("--runs-dir", default=str(ROOT / "runs"))
    s = sub.add_parser("fig5", help="the paper's Fig. 5 view: a row of sit-down frames per policy, seen "
                       "from the side, the base's path drawn on them")
    s.add_argument("policies", nargs="+", help="run names under --runs-dir (their checkpoint.pt; paper "
                   "without one: policies/paper) or policy.pt / checkpoint.pt files")
    s.add_argument("--out", required=True, type=Path, help="the PNG to write")
    s.add_argument("--runs-dir", default=str(ROOT / "runs"))
    for command in (e, r, p, x):
        command.add_argument("--run-name", default="paper")
        command.add_argument("--checkpoint", default=None, help="a checkpoint.pt or a shipped policy.pt "
                             "(default: runs/<run-name>/checkpoint.pt; for paper without one, "
                             "policies/paper/policy.pt)")
        command.add_argument("--runs-dir", default=str(ROOT / "runs"))
    return parser


def run_command(args) -> str:
    """Does what args asks. -> what to print"""
    if args.command == "fig6":
        return figures.fig6([run if Path(run).is_dir() else Path(args.runs_dir) / run for run in args.runs], args.out)
    if args.command == "seeds":
        files = [Path(r) if Path(r).is_file() else (Path(r) if Path(r).is_dir() else Path(args.runs_dir) / r) / "eval.json"
                 for r in args.runs]
        if missing := [str(f) for f in files if not f.is_file()]:
            raise EvalError(f"no eval.json at {', '.join(missing)}: evaluate the run first")
        return figures.seeds_table({Path(r).name.removesuffix(".json"): read_eval(f) for r, f in zip(args.runs, files)})
    if args.command == "fig5":
        import viewer                        # it imports this file: loaded where it is used
        paths = [Path(p) if Path(p).is_file() else policy_of(Path(args.runs_dir) / p, None) for p in args.policies]
        rows = []
        for name, path in zip(args.policies, paths):
            label, strip = "", viewer.sit_strip(path)
            if strip is None:                # every sit-down ended: seen again, run on past the limits
                print(f"evaluate: {path}: no robot of 8 ran on through the sit-down; drawn again with the "
                      f"joint-velocity termination off", file=sys.stderr)
                label, strip = ", past the joint-speed limits", viewer.sit_strip(path, past_limits=True)
            if strip is None:
                raise EvalError(f"{path}: no robot of 8 ran on through the sit-down; nothing to draw")
            frames, px, rate, robot = strip
            rows.append((f"{name} (robot {robot}{label})", frames, px, rate))
        return f"wrote {figures.fig5(rows, viewer.STRIP_S, args.out)}"
    if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._-]*", args.run_name):
        raise EvalError(f"--run-name {args.run_name!r}: one folder name under {args.runs_dir} (letters, "
                        f"digits, '.', '_', '-'; not starting with '.' or '-')")
    run_dir = Path(args.runs_dir) / args.run_name
    path = policy_of(run_dir, args.checkpoint)
    out = None if path.name == "checkpoint.pt" else run_dir       # eval.json beside a shipped policy
    if args.command == "eval":
        return format_eval(evaluate(path, episodes=args.robots, out_dir=out))
    if args.command == "robustness":
        return format_robustness(robustness(path, episodes=args.robots, out_dir=out, robot=args.robot_of))
    if args.command == "export":
        if path.name != "checkpoint.pt":
            raise EvalError(f"export: {path} is not a checkpoint.pt (a shipped policy is exported already)")
        folder = Path(args.out)
        export_policy(path, folder, onnx=True)
        return f"wrote {folder / 'policy.pt'}, {folder / 'policy.onnx'}, {folder / 'policy.json'}"
    import viewer
    return viewer.view(path, args.seconds) if args.gui else viewer.play(path, run_dir)


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    torch.set_num_threads(1)          # the cores belong to the simulation workers
    try:
        print(run_command(args))
        return 0
    except (EvalError, CheckpointError, figures.FigureError) as err:
        print(f"evaluate: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("\nevaluate: interrupted", file=sys.stderr)
        return 130
    except OSError as err:                   # a folder it cannot write, a file where a folder goes
        print(f"evaluate: {err.filename or ''}: {err.strerror or err}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
