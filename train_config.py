"""The settings of a training run: TrainConfig, the presets as data, and `show`.

Paper: Vollenweider et al., arXiv:2203.14912. Sec. III: the styles and tasks (walk, duck,
stand-up weighted [1, 1, 5]) and its six experiment configurations, here presets; Sec. III-B:
the sit-down style's data are the reversed stand-up; Sec. III-C: the robustness measures,
on in `paper`, off in `paper_calm`.

The dataclasses hold the sources' defaults (paper, legged_gym, AMP_for_hardware); PRESETS
holds every change a preset makes, as data, each with its reason and the number of its item
in the README's "Deviations from the paper" (D<n>), and a preset's schedule: settings that
change between iterations (multiamp.apply_schedule). Dotted keys, as `--set` takes them:
`iterations`, `ppo.<field>`, `disc.<field>`, `env.<group>.<field>` (aow_config.py).
Its own file because it is what a reader changes, beside multiamp.py's Algorithm 1.
Imports: torch, the standard library, ppo, discriminator, motion_data (the clips), aow_config.
"""
from __future__ import annotations

import copy
import json
import math
import os
import re
from dataclasses import asdict, dataclass, field, fields, is_dataclass
from pathlib import Path

import torch

from discriminator import DiscConfig, check_disc_config
from motion_data import STYLE_CLIPS
from ppo import PPOConfig, check_ppo_config
from ppo import config_from_dict as ppo_config_from_dict

ROOT = Path(__file__).resolve().parent
# Which styles each task of env_aow.py uses (Sec. III): the stand-up episode starts in the
# data-free "stand" style and switches to "sit" on the sit command (Sec. III-B).
TASK_STYLES = {"walk": ("walk",), "duck": ("duck",), "standup": ("stand", "sit")}
# The motion data M^i of each style with data; "stand" is data-free (Sec. II-D).
WALK_CLIPS, DUCK_CLIPS, SIT_CLIPS = (STYLE_CLIPS[style] for style in ("walk", "duck", "sit"))


def opt(default, help: str):
    """A dataclass field whose help text is also its `--help` line (CleanRL's habit)."""
    if isinstance(default, (list, dict)):   # a fresh copy for every config
        return field(default_factory=lambda: copy.deepcopy(default), metadata={"help": help})
    return field(default=default, metadata={"help": help})


@dataclass
class TrainConfig:
    preset: str = opt("paper", "named configuration, see PRESETS")
    run_name: str = opt("paper", "results go to runs/<run_name>/")
    seed: int = opt(1, "seeds torch, numpy, python, PPO and the simulation")
    device: str = opt("cpu", "device of the networks; the simulation always runs on CPU workers")
    iterations: int = opt(1000, "PPO iterations (Alg. 1 outer loop)")
    num_envs: int = opt(256, "robots simulated in parallel (the paper: 4096 on a GPU)")
    task_weights: tuple = opt((1.0, 1.0, 5.0), "robots per task walk, duck, stand-up (Sec. III)")
    save_every: int = opt(50, "checkpoint every K iterations (and at the end)")
    keep_from: int = opt(0, "from this iteration on, each checkpoint is also kept as "
                            "kept/<iteration>/checkpoint.pt (0: only the latest)")
    cut_prefix_returns: bool = opt(False, "PPO's returns of a walking prefix end at its last step "
                                          "(bootstrapped as a time-out, extras['prefix_ends'])")
    standup_rsi: float = opt(0.0, "share of stand-up episodes that start standing, from the "
                                  "standing frames of data/standup.json (0: the paper's setup)")
    clips: dict = opt({"walk": WALK_CLIPS, "duck": DUCK_CLIPS, "sit": SIT_CLIPS},
                      "motion data M^i per style: glob patterns under the repo")
    ppo: PPOConfig = field(default_factory=PPOConfig)
    disc: DiscConfig = field(default_factory=DiscConfig)
    env: dict = opt({}, "env_aow.EnvConfig fields (num_envs, seed, task_weights come from above)")
    schedule: dict = opt({}, "iteration -> {env setting: value, or a ramp {'ramp': [a, b], 'until': "
                             "iteration}}, applied between iterations (apply_schedule)")


# ======================================== Presets, as data
# A preset: an optional "base" preset, one line "about" it, "set": dotted keys as `--set`
# takes them -> (value, reason), and an optional "schedule": iteration -> {key: (value,
# reason)}, the value from that iteration on, or a ramp {"ramp": [a, b], "until": end} going
# linearly from a there to b at end (apply_schedule). D<n>: item n of README "Deviations".
# the cheaper networks and discriminators for 2 CPU cores, and the skill fixes: `paper` and
# the teachers' base `all` share them
SIZED_FOR_CPU = {
    "ppo.actor_hidden": ((256, 128, 64), "D2: an update ~3x cheaper on one CPU thread"),
    "ppo.critic_hidden": ((256, 128, 64), "D2: as the actor"),
    "ppo.init_std": (0.5, "D3: D does not score every policy step -1 from the start"),
    "disc.hidden": ((512, 256), "D4: 4x cheaper than AMP_for_hardware's [1024, 512]"),
    "disc.n_updates": (2, "D4: 2 steps at 1e-4 saturate D less than 20 at 1e-3"),
    "disc.learning_rate": (1e-4, "D4: as n_updates"),
    "disc.buffer_capacity": (50_000, "D4: about 8 iterations of roll-outs"),
    "disc.input_noise": (1.0, "D5: without it every D told the policy apart from iteration ~150"),
    "disc.style_weight": (0.04, "D6: 2 x dt, the footing of the dt-scaled task terms"),
    "env.disturb.joint_vel_termination": (False, "D7: ends 21 % of robot-steps at random actions"),
    "env.rewards.torque": (-1e-5, "D8: legged_gym's; Table I's -1e-4 makes r < 0"),
    "env.rewards.dof_acc": (-2.5e-7, "D8: legged_gym's, as torque"),
    "env.tasks.walk_prefix_s": ((0.0, 1.5), "D9: trains the walk -> duck and walk -> stand switches"),
    "cut_prefix_returns": (True, "D10: the walk is not scored by the next skill's reward"),
    "env.tasks.table_terminates": (False, "D11: ending on contact taught it to stop short"),
    "env.rewards.table": (-3.0, "D11: more per step than the duck term can pay"),
    "env.tasks.duck_cmd_vx": (0.5, "D12: the duck term alone let the robots crawl"),
}
# Sec. III-C's robustness measures (`paper` has them, `paper_calm` not)
SEC_3C = {
    "env.disturb.pushes": (True, "Sec. III-C: random disturbances"),
    "env.disturb.push_interval_s": (7.5, "legged_gym's 15 s of 20 s episodes, scaled to our 10 s"),
    "env.disturb.timed_pushes": (True, "Sec. III-C: the stand-up's critical phase, the worst direction"),
    "env.control.actuator_model": (True, "Sec. III-C: an actuator model (target latency + torque lag stand-in)"),
    "env.control.actuator_saturation_nm": (120.0, "D25: Isaac Lab's ANYdrive 3 curve, no torque left at 7.5 rad/s"),
    "env.control.drive_share": (0.0, "D25: the stand-up found first (schedule); with the drive from 0 it came ~300 later"),
    "env.disturb.leg_vel_limit": (11.25, "D26: 1.5 x the URDF's 7.5, where the drive's curve leaves no torque"),
    "env.disturb.vel_limit_steps": (2, "D26: one-step spikes of the sampled action ended most episodes"),
    "env.rewards.sit_dof_vel_legs_only": (True, "Table II: r_dof_vel without the wheels"),
    "env.disturb.randomize_friction": (True, "legged_gym's domain randomisation"),
    "env.disturb.randomize_payload": (True, "legged_gym's domain randomisation"),
    "env.terrain.on": (True, "Sec. III-C: rough terrain, Rudin et al.'s curriculum (the walk)"),
}
# the students' drive (Sec. III-C, D25) on the teachers' robot: legs bounded by the
# torque-speed curve, wheels free up to their own limit, so the clips are motion it can make
TEACHER_DRIVE = {key: SEC_3C[key] for key in ("env.control.actuator_model", "env.control.actuator_saturation_nm")}
PRESETS = {
    "paper": {"about": "`make train`: Sec. III's three tasks, walk, duck, stand-up [1, 1, 5], with Sec. III-C, "
                       "sized for 2 CPU cores", "set": {
        **SIZED_FOR_CPU,
        "iterations": (1400, "D14: at 1000 the stand-up was still being learned"),
        "ppo.entropy_coef": (0.0, "D24: without it the mean action tracks the speed and stays up"),
        **SEC_3C,
    }, "schedule": {
        300: {"env.control.drive_share": ({"ramp": [0.0, 1.0], "until": 600},
                                          "D25: the drive model in a share of new episodes rising to all")},
        600: {"env.disturb.joint_vel_termination": (True, "Sec. III-C: a safety tolerance to the limits, once "
                                                          "the drive is in every episode"),
              "env.disturb.vel_limit_scale": ({"ramp": [2.5, 1.0], "until": 1200},
                                              "loose first (28 rad/s): the full limit ends most random-action steps")},
        1200: {"env.tasks.walk_prefix_prob": ([1.0, 0.75], "D28: a quarter of the stand-ups commanded at the "
                                                           "first step; from the first iteration on it cost the stand-up")},
    }},
    # `paper` without Sec. III-C (its settings back at their defaults, no schedule): the
    # baseline of the robustness table
    "paper_calm": {"base": "paper", "about": "`paper` without Sec. III-C", "schedule": {}, "set": {
        key: (default, "Sec. III-C off") for key, default in (
            ("env.disturb.pushes", False), ("env.disturb.push_interval_s", 15.0), ("env.disturb.timed_pushes", False),
            ("env.control.actuator_model", False), ("env.control.actuator_saturation_nm", 0.0),
            ("env.control.drive_share", 1.0), ("env.disturb.leg_vel_limit", 20.0), ("env.disturb.vel_limit_steps", 1),
            ("env.rewards.sit_dof_vel_legs_only", False), ("env.disturb.randomize_friction", False),
            ("env.disturb.randomize_payload", False), ("env.terrain.on", False))}},
    # the teachers' and the smoke test's base: the CPU sizing without paper's length and entropy
    "all": {"about": "the three tasks sized for 2 CPU cores, 1000 iterations, no Sec. III-C: the teachers' base",
            "set": {**SIZED_FOR_CPU,
                    "standup_rsi": (0.25, "D13: balancing and sitting practised before the stand-up is found")}},
    # the twins of `paper` for its comparisons: its settings, only the clips changed
    "no_sit_prior": {"base": "paper", "about": "`paper` with a data-free sit-down (Sec. III-B's baseline)",
                     "set": {"clips": ({"walk": WALK_CLIPS, "duck": DUCK_CLIPS}, "no sit-down data")}},
    "no_priors": {"base": "paper", "about": "`paper` with every style data-free: the style score's twin",
                  "set": {"clips": ({}, "no motion data: the task reward alone (Table I)")}},
    "smoke": {"base": "all", "about": "a few iterations in seconds: the end-to-end test", "set": {
        key: (value, "seconds, not a real run") for key, value in (
            ("iterations", 3), ("num_envs", 8), ("save_every", 2), ("ppo.num_steps", 8),
            ("ppo.num_minibatches", 2), ("ppo.actor_hidden", (32, 32)), ("ppo.critic_hidden", (32, 32)),
            ("disc.hidden", (32, 32)), ("disc.batch_size", 32), ("disc.n_updates", 1),
            ("env.sim.num_workers", 1))}},
    # the teachers whose recordings become motion data (Sec. III: walking "recorded from
    # another RL policy"; Sec. III-B: the stand-up of "traditional RL training with a task
    # reward formulation"): one task, every style data-free, task reward only (Table I)
    "walk_teacher": {"base": "all", "about": "the walk task alone, data-free: records data/walk_*.json",
                     "set": {"task_weights": ((1.0, 0.0, 0.0), "walking only"),
                             "clips": ({}, "data-free: the task reward alone (Table I)"),
                             "standup_rsi": (0.0, "no stand-up robots"),
                             **TEACHER_DRIVE,
                             "ppo.entropy_coef": (0.0, "D18: without it the mean action learns to turn"),
                             "iterations": (800, "D21: its mean action is recorded at 11 of 30 commands then")}},
    "standup_teacher": {"base": "paper", "about": "`paper`'s robot and schedule, the stand-up alone, data-free: "
                                             "records data/standup.json",
                        "set": {"task_weights": ((0.0, 0.0, 1.0), "the stand-up only"),
                                "clips": ({}, "data-free: the task reward alone (Sec. III-B)"),
                                "env.tasks.walk_prefix_s": ((0.0, 0.0), "no walking first"),
                                "env.rewards.yaw_rate": (-0.25, "D22: the rise holds its heading (the sit-down's data)"),
                                "iterations": (1100, "D21: at 900 it stood, its heading off by 24 degrees")},
                        "schedule": {
                            300: {"env.control.drive_share": ({"ramp": [0.0, 1.0], "until": 600}, "as `paper`'s")},
                            600: {"env.disturb.joint_vel_termination": (True, "as `paper`'s, the limit tightened by 900"),
                                  "env.disturb.vel_limit_scale": ({"ramp": [2.5, 1.0], "until": 900}, "as `paper`'s, sooner")},
                            900: {"env.rewards.yaw_rate": (-1.0, "D22: four times the price of turning, to hold 20 degrees")}}},
    # the other five configurations of Sec. III: `paper` with other task weights; styles of
    # absent tasks have no data
    "standup_only": {"base": "paper", "about": "Sec. III: the stand-up alone", "set": {
        "task_weights": ((0.0, 0.0, 1.0), "Sec. III"), "clips": ({"sit": SIT_CLIPS}, "its styles")}},
    "duck_only": {"base": "paper", "about": "Sec. III: the duck alone", "set": {
        "task_weights": ((0.0, 1.0, 0.0), "Sec. III"), "clips": ({"duck": DUCK_CLIPS}, "its style")}},
    "walk_only": {"base": "paper", "about": "Sec. III: walking alone", "set": {
        "task_weights": ((1.0, 0.0, 0.0), "Sec. III"), "clips": ({"walk": WALK_CLIPS}, "its style")}},
    "walk_standup": {"base": "paper", "about": "Sec. III: walk and stand-up", "set": {
        "task_weights": ((1.0, 0.0, 5.0), "Sec. III"),
        "clips": ({"walk": WALK_CLIPS, "sit": SIT_CLIPS}, "their styles")}},
    "walk_duck": {"base": "paper", "about": "Sec. III: walk and duck", "set": {
        "task_weights": ((1.0, 1.0, 0.0), "Sec. III"),
        "clips": ({"walk": WALK_CLIPS, "duck": DUCK_CLIPS}, "their styles")}},
}


class ConfigError(ValueError):
    """A configuration (or a file it names) that cannot work; raised before any training."""


def full_env(env: dict = None) -> dict:
    """EnvConfig's groups (group -> {name: value}) with env's on top, as config.json holds them."""
    from aow_config import GROUPS, env_config
    try:
        return {k: v for k, v in asdict(env_config(**(env or {}))).items() if k in GROUPS}
    except ValueError as err:
        raise ConfigError(str(err)) from None


def setting_default(cfg: TrainConfig, key: str):
    """The value KEY holds in cfg now; a ConfigError for a key that names no setting."""
    settings = all_settings(cfg)
    if key not in settings:
        raise ConfigError(f"{key!r} names no setting: expected a field of TrainConfig, ppo.<PPOConfig "
                          f"field>, disc.<DiscConfig field> or env.<group>.<field> (`show` lists them)")
    return settings[key]


def checked_value(key: str, value, current):
    """value in the type of the setting's current value: ints widen to float, lists to tuples."""
    value = float(value) if type(current) is float and type(value) is int else value
    value = tuple(value) if isinstance(value, list) else value
    kind = tuple if isinstance(current, (tuple, list)) else type(current)
    if current is not None and type(value) is not kind:        # type(): True is no int here
        like = f"JSON list like {json.dumps(list(current))}" if kind is tuple else f"{kind.__name__} like {current!r}"
        raise ConfigError(f"{key}={value!r}: expected a {like}")
    return value


def apply_setting(cfg: TrainConfig, key: str, value) -> None:
    """Set one dotted key (the form of PRESETS and of --set) on cfg, type-checked."""
    value = copy.deepcopy(checked_value(key, value, setting_default(cfg, key)))   # PRESETS stay
    if key == "schedule":                                      # --set's JSON names iterations "1200"
        value = {int(k) if isinstance(k, str) and k.isdigit() else k: v for k, v in value.items()}
    parts = key.split(".")
    if parts[0] == "env":                                      # env.<group>.<name>
        cfg.env.setdefault(parts[1], {})[parts[2]] = value
    elif len(parts) == 2:
        setattr(getattr(cfg, parts[0]), parts[1], value)
    else:
        setattr(cfg, key, value)


def parse_setting(item: str) -> tuple:
    """--set KEY=VALUE -> (key, value): VALUE in JSON (true, 0.5, [1, 0, 5]), else a string."""
    key, sep, text = item.partition("=")
    if not sep or not key:
        raise ConfigError(f"--set {item!r}: expected KEY=VALUE")
    try:
        return key, json.loads(text)
    except json.JSONDecodeError:
        return key, text


def preset_chain(name: str) -> list:
    """The preset and its bases, the most basic first."""
    chain = []
    while name is not None:
        if name not in PRESETS:
            raise ConfigError(f"unknown preset {name!r}; choose one of {sorted(PRESETS)}")
        chain.insert(0, name)
        name = PRESETS[name].get("base")
    return chain


def build_config(preset: str, flags: dict = None, sets: list = (), base: TrainConfig = None):
    """TrainConfig of a preset (or of a saved run, base) with the command line's flags and
    --set items on top. Returns (cfg, sources: key -> where its value comes from)."""
    cfg, sources = copy.deepcopy(base) if base else TrainConfig(), {}
    for name in ([] if base else preset_chain(preset)):
        for key, (value, why) in PRESETS[name]["set"].items():
            apply_setting(cfg, key, value)
            sources[key] = f"preset {name}: {why}"
        if "schedule" in PRESETS[name]:               # a preset's schedule replaces its base's
            cfg.schedule = {}
            sources = {k: v for k, v in sources.items() if not k.startswith("schedule.")}
        for it, changes in PRESETS[name].get("schedule", {}).items():
            for key, (value, why) in changes.items():
                cfg.schedule.setdefault(it, {})[key] = copy.deepcopy(value)
                sources[f"schedule.{it}.{key}"] = f"preset {name}: {why}"
    if not base:
        cfg.preset = cfg.run_name = preset         # --run-name, if given, overrides it below
        sources.update(preset="the preset", run_name="the preset's name")
    for key, value in (flags or {}).items():
        if value is not None:
            apply_setting(cfg, key, value)
            sources[key] = "--" + key.replace("_", "-")
    for item in sets:
        key, value = parse_setting(item)
        apply_setting(cfg, key, value)
        sources[key] = "--set"
    cfg.ppo.seed = cfg.seed                   # PPO seeds its own init and sampling stream
    sources["ppo.seed"] = "seed"
    check_settings(cfg)
    return cfg, sources


# what one robot costs on this CPU (measured: 256 robots take ~350 MB and ~2.4 s to build)
ROBOT_MB = 1.4


def check_schedule(cfg: TrainConfig) -> None:
    """Every entry of the schedule: an iteration >= 1, a setting the env reads live, a value
    of the setting's type, a ramp of two numbers ending later. The env settings it makes at
    each of its iterations are checked by env_aow.check_config (build_aow)."""
    from aow_config import SCHEDULABLE
    for it, changes in cfg.schedule.items():
        if type(it) is not int or it < 0:
            raise ConfigError(f"schedule: iteration {it!r} must be an int >= 0")
        for key, value in changes.items():
            if not (key.startswith("env.") and key[4:] in SCHEDULABLE):
                raise ConfigError(f"schedule {it}: {key} cannot change mid-run; these can: "
                                  f"{sorted('env.' + k for k in SCHEDULABLE)}")
            if isinstance(value, dict):
                ramp, end = value.get("ramp"), value.get("until")
                if set(value) != {"ramp", "until"} or type(end) is not int or end <= it or not (
                        isinstance(ramp, (list, tuple)) and len(ramp) == 2 and
                        all(type(x) in (int, float) and math.isfinite(x) for x in ramp)):
                    raise ConfigError(f"schedule {it}: {key}={value!r}: a ramp is {{'ramp': [a, b], "
                                      f"'until': an iteration > {it}}}")
            else:
                changes[key] = checked_value(key, value, setting_default(cfg, key))


def check_settings(cfg: TrainConfig) -> None:
    """Ranges of every setting that is not the environment's (env_aow.check_config has those)."""
    check_schedule(cfg)
    for name, check in (("ppo", check_ppo_config), ("disc", check_disc_config)):
        try:
            check(getattr(cfg, name))
        except ValueError as err:
            raise ConfigError(f"{name}.{err}") from None
    for key, ok, allowed in (("iterations", cfg.iterations >= 1, ">= 1"), ("num_envs", cfg.num_envs >= 1, ">= 1"),
                             ("save_every", cfg.save_every >= 1, ">= 1"),
                             ("keep_from", cfg.keep_from >= 0, ">= 0"),
                             ("standup_rsi", 0 <= cfg.standup_rsi <= 1, "in [0, 1]"),
                             ("ppo.num_minibatches", cfg.ppo.num_minibatches <= cfg.ppo.num_steps * cfg.num_envs,
                              "at most ppo.num_steps x num_envs samples")):
        if not ok:
            raise ConfigError(f"{key}={setting_default(cfg, key)!r}: must be {allowed}")
    for key, value in all_settings(cfg).items():               # Infinity and NaN parse as JSON numbers
        if type(value) is float and not math.isfinite(value):
            raise ConfigError(f"{key}={value!r}: must be a finite number")
    if cfg.ppo.lr_min > cfg.ppo.lr_max:
        raise ConfigError(f"ppo.lr_min={cfg.ppo.lr_min!r} is above ppo.lr_max={cfg.ppo.lr_max!r}: low to high")
    if not 0 <= cfg.seed < 2**32:
        raise ConfigError(f"seed={cfg.seed}: must be in [0, 2^32 - 1] (numpy's seeds)")
    check_memory(cfg)
    if not re.fullmatch(r"cpu|cuda(:\d+)?", cfg.device):
        raise ConfigError(f"device={cfg.device!r}: use cpu or cuda (the networks' device)")
    if cfg.device.startswith("cuda") and not torch.cuda.is_available():
        raise ConfigError(f"device={cfg.device!r}: no CUDA device here; use cpu")


def check_memory(cfg: TrainConfig) -> None:
    """What the robots, the style buffers and one discriminator update would take, against 80 %
    of this machine's memory. An update holds its data and policy batches' inputs and each
    hidden layer's activations about three times (the gradient penalty's double backward)."""
    phi2 = 100                                                   # (phi(s), phi(s')), 2 x 50 floats
    width = phi2 + sum(cfg.disc.hidden)
    parts = {"num_envs": cfg.num_envs * ROBOT_MB,
             "disc.buffer_capacity": len(cfg.clips) * cfg.disc.buffer_capacity * phi2 * 4 / 2**20,
             "disc.batch_size": 2 * cfg.disc.batch_size * width * 4 * 3 / 2**20}
    memory_mb = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**20
    if sum(parts.values()) > 0.8 * memory_mb:
        key = max(parts, key=parts.get)
        raise ConfigError(f"{key}={setting_default(cfg, key)!r}: would take about {sum(parts.values()) / 1024:.0f} "
                          f"GB ({key} {parts[key] / 1024:.0f} GB); this machine has {memory_mb / 1024:.0f} GB")


def all_settings(cfg: TrainConfig) -> dict:
    """Every dotted key with the value it will run with (EnvConfig's defaults filled in)."""
    out = {f.name: getattr(cfg, f.name) for f in fields(cfg) if not is_dataclass(getattr(cfg, f.name))
           and f.name != "env"}
    out.update({f"{sub}.{k}": v for sub in ("ppo", "disc") for k, v in asdict(getattr(cfg, sub)).items()})
    out.update({f"env.{group}.{k}": v for group, values in full_env(cfg.env).items() for k, v in values.items()})
    return out


def show(cfg: TrainConfig, sources: dict) -> str:
    lines = [f"preset {cfg.preset} ({' <- '.join(reversed(preset_chain(cfg.preset)))}): "
             f"{PRESETS[cfg.preset]['about']}",
             "  (env.num_envs, env.seed and env.task_weights are num_envs, seed and task_weights)"]
    for key, value in all_settings(cfg).items():
        value = list(value) if isinstance(value, tuple) else value
        if key != "schedule":
            lines.append(f"  {key:28s} {json.dumps(value):34s} {sources.get(key, 'default')}")
    for it in sorted(cfg.schedule):
        for key, value in cfg.schedule[it].items():
            value = list(value) if isinstance(value, tuple) else value
            lines.append(f"  schedule {it:<5d} {key:28s} {json.dumps(value):34s} "
                         f"{sources.get(f'schedule.{it}.{key}', '--set')}")
    return "\n".join(lines)


def config_from_dict(d: dict) -> TrainConfig:
    tup = lambda sub: {k: tuple(v) if isinstance(v, list) else v for k, v in sub.items()}  # noqa: E731
    try:
        ppo = ppo_config_from_dict(d["ppo"])
    except ValueError as err:
        raise ConfigError(str(err)) from None
    from aow_config import upgrade_settings
    try:
        env, schedule = upgrade_settings(d.get("env", {}))
    except ValueError as err:
        raise ConfigError(str(err)) from None
    schedule.update(d.get("schedule", {}))
    d = dict(d)                      # init_policy, retired: a fine-tune's start (EXPERIMENTS standup-ft)
    if (start := d.pop("init_policy", "")) != "":
        raise ConfigError(f"init_policy={start!r}: this version has no such setting")
    schedule = {int(it): {k: tuple(v) if isinstance(v, list) else v for k, v in changes.items()}
                for it, changes in schedule.items()}                 # JSON keys are strings
    return TrainConfig(**{**tup(d), "env": env, "schedule": schedule, "ppo": ppo,
                          "disc": DiscConfig(**tup(d["disc"]))})
