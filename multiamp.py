"""Multi-AMP training program: Algorithm 1 of the paper, top to bottom.

Paper: Vollenweider et al., "Advanced Skills through Multiple Adversarial Motion Priors in
Reinforcement Learning" (arXiv:2203.14912).
  - Algorithm 1 (Sec. II-C): roll out the policy, add the style reward of the ACTIVE style to
    the task reward, file each transition into that style's buffer B^d, run n_updates updates
    of every discriminator, then one PPO update. `learn()` below is that loop; its comments
    carry the algorithm's line numbers.
  - Sec. II-D: data-free styles get style reward 0 (they have no discriminator).
  - Sec. III: the default styles and tasks (walk, duck, stand-up weighted [1, 1, 5]) and the
    six experiment configurations; Sec. III-B: the sit-down style uses the reversed stand-up.

This is the one file that wires the concept files together: env_aow.py (the robot),
ppo.py (PPO), discriminator.py (D^i, B^i, Eq. 1-2) and motion_data.py (phi, M^i). The loop
itself knows only the VecEnv interface (reset, step -> obs, rewards, dones, extras) plus
extras["phi"], ["phi_next"], ["style"], ["style_switched"], ["time_outs"] (and, optional,
["prefix_ends"]), so it trains the small test environments in tests/ as well as the wheeled ANYmal.

Commands (`python multiamp.py -h`): train (a preset), eval (the skills table), play (a GIF).

Left out: rough terrain and its game-inspired curriculum (Sec. III-C), the learned actuator
network (env_aow.py has a simple drive model instead), multi-GPU simulation.
Imports: numpy, torch, tqdm, matplotlib and the project's four concept files.
"""
from __future__ import annotations

import argparse
import copy
import csv
import glob
import json
import math
import os
import random
import signal
import sys
import time
from collections import defaultdict
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path

import numpy as np
import torch

from discriminator import DiscConfig, MultiStyleDiscriminators
from ppo import CPU_HIDDEN, PPO, PPOConfig, export_actor

ROOT = Path(__file__).resolve().parent

# Which styles each task of env_aow.py uses (Sec. III): the stand-up episode starts in the
# data-free "stand" style and switches to "sit" on the sit command (Sec. III-B).
TASK_STYLES = {"walk": ("walk",), "duck": ("duck",), "standup": ("stand", "sit")}
# The motion data of each style with data; "stand" is data-free (Sec. II-D).
DEFAULT_CLIPS = {"walk": ("data/walk_*.json",), "duck": ("data/duck.json",),
                 "sit": ("data/sitdown.json",)}   # sit: the reversed stand-up recording (Sec. III-B)


def opt(default, help: str):
    """A dataclass field whose help text is also its `--help` line (CleanRL's habit)."""
    if isinstance(default, (list, dict)):   # a fresh copy for every config
        return field(default_factory=lambda: copy.deepcopy(default), metadata={"help": help})
    return field(default=default, metadata={"help": help})


@dataclass
class TrainConfig:
    preset: str = opt("paper", "named configuration, see PRESETS")
    run_name: str = opt("paper", "results go to runs/<run_name>/")
    seed: int = opt(1, "seeds torch, numpy, python and the simulation")
    device: str = opt("cpu", "device of the networks; the simulation always runs on CPU workers")
    iterations: int = opt(1000, "PPO iterations (Alg. 1 outer loop); `paper` runs 1400: "
                                "about 61 min on 2 cores (measured)")
    num_envs: int = opt(256, "robots simulated in parallel (the paper: 4096 on a GPU)")
    task_weights: tuple = opt((1.0, 1.0, 5.0), "robots per task walk, duck, stand-up (Sec. III)")
    late_style_weight: tuple = opt((), "(i, w): from iteration i on, the style reward weight is w "
                                       "instead of disc.style_weight; (): no change")
    save_every: int = opt(50, "checkpoint every K iterations (and at the end)")
    cut_prefix_returns: bool = opt(True, "PPO's returns of a walking prefix end at its last step "
                                         "(bootstrapped as a time-out, extras['prefix_ends']), so "
                                         "the walk is not scored by the next skill's reward")
    standup_rsi: float = opt(0.25, "share of stand-up episodes that start standing, from the "
                                   "standing frames of data/standup.json (0: the paper's setup)")
    clips: dict = opt(dict(DEFAULT_CLIPS), "motion data M^i per style: glob patterns under the repo")
    ppo: PPOConfig = field(default_factory=PPOConfig)
    disc: DiscConfig = field(default_factory=DiscConfig)
    env: dict = opt({}, "overrides of env_aow.EnvConfig fields")


# What the CPU presets change from the paper's / legged_gym's numbers, and why (measured
# on the 2-core machine with `walk_only`, 128 robots, see README "Training"):
CPU_ENV = {
    # Sec. III-C's joint-velocity termination ends 21% of robot-steps at random actions of
    # std 1 even at 20 rad/s (1.8% without it): exploration dies before it starts.
    "joint_vel_termination": False,
    # duck and stand-up episodes start with up to 1.5 s of walking, so the policy also
    # learns the selector switches walk -> duck and walk -> stand that `eval` measures
    "walk_prefix_s": (0.0, 1.5),
    # Touching the duck table ends nothing: the robot is held at the table's edge and pays
    # the `table` term below while it touches, until it finds the crouch that gets it under.
    # Ending the episode on contact taught it to stop short of the table instead (measured,
    # duck_only, 64 robots, 150 iterations: 0 % success, every episode ended at the table).
    # `eval` still counts any contact as a failed duck.
    "table_terminates": False,
    # Duck robots see the command "forward at 0.5 m/s" (the duck clip's speed) until past the
    # goal and are paid Table I's tracking terms for it: exp(-0.8 |x_goal - x|) alone grows
    # too slowly within PPO's horizon (gamma 0.99: 2 s), and they crawled at 0.1 m/s (measured,
    # duck_only as above, table term on: 1.2-1.6 m short of the goal after 10 s)
    "duck_cmd_vx": 0.5,
}
# Table I's -1e-4 on ||qdd||^2 and ||tau||^2, times dt, outweighs the tracking reward ~100x
# at the start, and a negative per-step reward teaches the robot to end episodes early
# (measured: done rate 0.2 -> 0.7 per step). legged_gym's weights for the two:
CPU_PENALTIES = {"dof_acc": -2.5e-7, "torque": -1e-5,
                 # not in the paper: -3 x dt per step touching the table, more than the duck
                 # reward can pay (2 x dt x exp(-0.8 |x_goal - x|) <= 2 x dt)
                 "table": -3.0}


def _experiment(weights, iterations=1000):
    """The six configurations of Sec. III: tasks present by weight; styles of absent tasks off."""
    def make() -> TrainConfig:
        import env_aow
        cfg = TrainConfig(task_weights=weights, iterations=iterations)
        used = {s for w, t in zip(weights, TASK_STYLES) if w > 0 for s in TASK_STYLES[t]}
        cfg.clips = {s: c for s, c in DEFAULT_CLIPS.items() if s in used}
        cfg.ppo.actor_hidden = cfg.ppo.critic_hidden = CPU_HIDDEN
        # std 0.5: tracks as well as 1.0 after 160 iterations and keeps the discriminator
        # from scoring every policy transition -1 from the first update (measured)
        cfg.ppo.init_std = 0.5
        # [512, 256] instead of [1024, 512]: 4x cheaper; 2 updates at 1e-4 per iteration
        # saturate D less than 20 at 1e-3 (measured: d_policy -0.94 vs -0.99 after 150 it.)
        cfg.disc.hidden, cfg.disc.n_updates, cfg.disc.learning_rate = (512, 256), 2, 1e-4
        cfg.disc.buffer_capacity = 50_000
        # instance noise 1.0 on D's normalised inputs: the walk clips hold the legs still
        # (leg qd std 0.016 rad/s), so without it D told any exploring policy apart at once
        # and scored every transition -1: a flat style reward (measured, walk_only, 64
        # robots, 150 it.: disc/walk/d_policy -0.96 without, -0.59 with it; README)
        cfg.disc.input_noise = 1.0
        # task terms are weight x dt (legged_gym); the style reward gets the same footing:
        # weight 2 x dt, so a perfect style (D = 1) is worth 2 x 0.02 x 1.31 = 0.05 a step
        # (1 x dt from the start, the paper's unweighted sum: walk 0.303 m/s, stand-up 78 %;
        # measured, README)
        cfg.disc.style_weight = 2.0 * env_aow.AowEnv.DT
        cfg.env = {**CPU_ENV, "weights": {**env_aow.EnvConfig().weights, **CPU_PENALTIES}}
        if weights[0] == 0:            # single-skill baselines: no walking before the task
            cfg.env["walk_prefix_s"] = (0.0, 0.0)
        return cfg
    return make


def _smoke() -> TrainConfig:
    """A few iterations in seconds: the end-to-end test of the program."""
    cfg = _experiment((1.0, 1.0, 5.0))()
    cfg.preset, cfg.run_name, cfg.iterations, cfg.num_envs, cfg.save_every = "smoke", "smoke", 3, 8, 2
    cfg.ppo.num_steps, cfg.ppo.num_minibatches = 8, 2
    cfg.ppo.actor_hidden = cfg.ppo.critic_hidden = (32, 32)
    cfg.disc.hidden, cfg.disc.batch_size, cfg.disc.n_updates = (32, 32), 32, 1
    cfg.env = {**cfg.env, "num_workers": 1, "actuator_model": False}
    return cfg


# `paper`: 1400 iterations. At 1000 the stand-up was still being learned (2.1 -> 3.3 s
# standing per evaluation episode, sit-down success 52 % -> 100 % over the last 400; README).
# (`late_style_weight`, half the style weight for 100 more iterations, was tried three
# times: walk 0.107-0.208 m/s, stand-up 47-100 %; not reliable, so not the default; README)
_paper = _experiment((1.0, 1.0, 5.0), iterations=1400)


def _no_sit_prior() -> TrainConfig:
    """`paper` with a data-free sit-down: the baseline of Sec. III-B's gentle sit-down."""
    cfg = _paper()
    del cfg.clips["sit"]
    return cfg


PRESETS = {"paper": _paper, "no_sit_prior": _no_sit_prior, "smoke": _smoke,
           # the six configurations of Sec. III (task weights walk, duck, stand-up)
           "standup_only": _experiment((0.0, 0.0, 1.0)), "duck_only": _experiment((0.0, 1.0, 0.0)),
           "walk_only": _experiment((1.0, 0.0, 0.0)), "walk_standup": _experiment((1.0, 0.0, 5.0)),
           "walk_duck": _experiment((1.0, 1.0, 0.0)), "all": _experiment((1.0, 1.0, 5.0))}


class ConfigError(ValueError):
    """A configuration that cannot work; raised before any training."""


# ======================================== Algorithm 1
def style_weight_at(cfg: TrainConfig, it: int) -> float:
    """The style reward weight of iteration it (0-based): disc.style_weight, or the second
    entry of late_style_weight from its iteration on."""
    if cfg.late_style_weight and it >= cfg.late_style_weight[0]:
        return float(cfg.late_style_weight[1])
    return cfg.disc.style_weight


def learn(env, samplers: list, cfg: TrainConfig, run_dir: Path, resume: bool = False,
          progress: bool = True):
    """Train `env` with Multi-AMP. samplers[i](K) -> (phi_s, phi_s') from M^i, or None (data-free).

    Returns (agent, discs, metrics of the last iteration). Writes metrics.csv, TensorBoard events and
    checkpoints into run_dir.
    """
    random.seed(cfg.seed), np.random.seed(cfg.seed), torch.manual_seed(cfg.seed)
    cfg.ppo.seed = cfg.seed                   # PPO seeds its own init and sampling stream
    device = torch.device(cfg.device)
    run_dir.mkdir(parents=True, exist_ok=True)
    names = list(env.STYLE_NAMES)
    # Alg. 1 lines 1-2, 5: initialise the policy pi, the value function V and R (PPO's roll-out storage)
    agent = PPO(env.num_obs, env.num_actions, env.num_envs, cfg.ppo, device)
    # Alg. 1 lines 3-4: n style buffers B^i and n discriminators D^i; none for a data-free style (II-D)
    disc_cfg = replace(cfg.disc)         # its style_weight follows cfg.late_style_weight
    discs = MultiStyleDiscriminators(names, samplers, env.phi_dim, disc_cfg, device)
    ckpt_path = run_dir / "checkpoint.pt"
    start = load_checkpoint(ckpt_path, agent, discs, samplers) if resume else 0
    logger = Logger(run_dir, keep_until=start if resume else None)
    from tqdm import tqdm           # the bar: iteration, rate, ETA, steps/s, mean reward
    bar = tqdm(total=cfg.iterations, initial=start, disable=not progress, desc="multiamp")
    obs = env.reset().to(device)                                            # (N, O)
    it, metrics = start, {}
    interrupted, restore_sigint = catch_sigint()
    try:
        # Alg. 1 line 6: while not done
        for it in range(start, cfg.iterations):
            t0, stats = time.time(), RolloutStats(names)
            disc_cfg.style_weight = style_weight_at(cfg, it)
            # Alg. 1 lines 7-18: roll out every robot for T steps with pi
            for _ in range(cfg.ppo.num_steps):
                with torch.no_grad():
                    act = agent.act(obs)
                next_obs, r_task, dones, extras = env.step(act.actions.cpu())
                phi = extras["phi"].to(device)                              # (N, P)
                phi_next = extras["phi_next"].to(device)                    # (N, P) before reset
                style = extras["style"].to(device)                          # (N,) d, from c_s
                switched = extras["style_switched"].to(device)              # (N,)
                # Alg. 1 lines 11-14: if M^d is not empty, d_t = D^d(phi(s_t), phi(s_t+1))
                # and r_style by Eq. 2; 0 for data-free styles and on the switching step
                r_style = discs.reward(phi, phi_next, style, switched)      # (N,)
                # Alg. 1 line 16: store d_t in B^d
                discs.store(phi, phi_next, style, switched)
                # Sec. II: r_t = r_task + r_style (with style_weight_at(cfg, it) inside discs.reward)
                r_task = r_task.to(device)
                # (not in the paper) where a walking prefix hands over to the next skill, the
                # walk's returns end, bootstrapped with V(s_t) like a time-out; the env goes on
                ends, time_outs = dones, extras["time_outs"]       # dones stay the env's for stats
                if cfg.cut_prefix_returns and "prefix_ends" in extras:
                    ends, time_outs = ends | extras["prefix_ends"], time_outs | extras["prefix_ends"]
                agent.store(obs, act, r_task + r_style, ends.to(device), time_outs.to(device))
                stats.add(r_task, r_style, style, dones, extras)
                obs = next_obs.to(device)
            agent.finish_rollout(obs)
            # Alg. 1 lines 19-24: n_updates updates of every D^d on K samples of M^d and B^d
            disc_metrics = discs.update()
            # Alg. 1 line 25: update V and pi (standard PPO step using R)
            ppo_metrics = agent.update()
            steps = cfg.ppo.num_steps * env.num_envs
            metrics = {"iteration": it + 1, "time/steps_per_s": steps / (time.time() - t0),
                       "time/total_steps": (it + 1) * steps,
                       **stats.summary(), **disc_metrics, **ppo_metrics}
            logger.write(metrics)
            bar.update(1)
            bar.set_postfix(steps_s=f"{metrics['time/steps_per_s']:.0f}",
                            reward=f"{metrics['train/reward']:.3f}")
            # checkpoints only between iterations: nothing of a half-done one is saved
            if (it + 1) % cfg.save_every == 0 or it + 1 == cfg.iterations or interrupted():
                save_checkpoint(ckpt_path, agent, discs, cfg, it + 1, samplers)
            if interrupted():
                print(f"\ninterrupted: checkpoint at iteration {it + 1} written to {ckpt_path}; "
                      f"continue with --resume", file=sys.stderr)
                break
    except BaseException:              # a crash or a second Ctrl-C inside an iteration
        print(f"\nstopped inside iteration {it + 1}: {ckpt_path} keeps the last checkpoint", file=sys.stderr)
        raise
    finally:
        bar.close()
        logger.close()
        restore_sigint()
    return agent, discs, metrics


class RolloutStats:
    """Sums over one roll-out, turned into the per-iteration metrics listed in the README.

    Task reward terms are normalised by the number of robot-steps that RECEIVE them (the
    paper's Fig. 5 normalisation), so a term of a task with few robots is not diluted.
    """

    def __init__(self, style_names):
        self.names, self.sum, self.count = style_names, defaultdict(float), defaultdict(float)
        self.episode = defaultdict(list)

    def add(self, r_task, r_style, style, dones, extras):
        n, masks = r_task.shape[0], extras.get("rew_masks", {})
        terms = [("train/reward", (r_task + r_style).sum(), n), ("train/task_reward", r_task.sum(), n),
                 ("train/style_reward", r_style.sum(), n)]
        for i, name in enumerate(self.names):
            mask = style == i
            terms += [(f"style/{name}/rollout_reward", r_style[mask].sum(), mask.sum()),
                      (f"style/{name}/share", mask.sum(), n)]
        terms += [(f"rew/{term}", value.sum(), n if masks.get(term) is None else masks[term].sum())
                  for term, value in extras.get("rew_terms", {}).items()]
        terms += [("env/blowups", extras.get("blowups", 0), 1), ("train/done_rate", dones.sum(), n),
                  ("train/time_out_rate", extras["time_outs"].sum(), n)]
        for key, total, count in terms:
            self.sum[key] += float(total)
            self.count[key] += float(count)
        for key, values in extras.get("episode", {}).items():
            values = torch.as_tensor(values, dtype=torch.float32).reshape(-1)
            self.episode[f"episode/{key}"].extend(values.tolist())

    def summary(self) -> dict:
        out = {k: self.sum[k] / self.count[k] for k in self.sum if self.count[k] > 0}
        return {**out, "env/blowups": self.sum["env/blowups"],          # a count, not a mean
                **{k: float(np.mean(v)) for k, v in self.episode.items() if v}}


class Logger:
    """Every metric, every iteration, to metrics.csv and TensorBoard events (run_dir/tb)."""

    def __init__(self, run_dir: Path, keep_until=None):    # resume: drop rows after keep_until
        from torch.utils.tensorboard import SummaryWriter
        self.path, self.rows, self.keys = run_dir / "metrics.csv", [], []
        if keep_until is not None:
            if self.path.exists():
                with open(self.path) as f:
                    reader = csv.DictReader(f)
                    rows = [{k: float(v) for k, v in r.items() if v != ""} for r in reader]
                    self.keys = list(reader.fieldnames or [])
                self.rows = [r for r in rows if r.get("iteration", 0) <= keep_until]
            self._rewrite()
        self.tb = SummaryWriter(str(run_dir / "tb"))
        self.close = self.tb.close

    def _rewrite(self):               # the whole table: a metric first seen late adds a column
        tmp = self.path.with_suffix(".tmp")
        with open(tmp, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=self.keys)
            w.writeheader()
            w.writerows(self.rows)
        os.replace(tmp, self.path)

    def write(self, metrics: dict):
        self.rows.append(dict(metrics))
        new = [k for k in metrics if k not in self.keys]
        if new or not self.path.exists():     # a new column: rewrite; else append one row
            self.keys += new
            self._rewrite()
        else:
            with open(self.path, "a", newline="") as f:
                csv.DictWriter(f, fieldnames=self.keys).writerow(metrics)
        for k, v in metrics.items():
            if k != "iteration":
                self.tb.add_scalar(k, v, int(metrics["iteration"]))


def catch_sigint():
    """First Ctrl-C: finish the iteration, checkpoint, exit. A second one stops at once."""
    hit, previous = {"n": 0}, signal.getsignal(signal.SIGINT)

    def handler(signum, frame):
        hit["n"] += 1
        if hit["n"] > 1:
            signal.signal(signal.SIGINT, previous)
            raise KeyboardInterrupt
        print("\nCtrl-C: finishing this iteration, then writing a checkpoint", file=sys.stderr)
    try:
        signal.signal(signal.SIGINT, handler)
    except ValueError:          # not the main thread (e.g. inside some test runners)
        return (lambda: False), (lambda: None)
    return (lambda: hit["n"] > 0), (lambda: signal.signal(signal.SIGINT, previous))


# ========== Checkpoints: written atomically (temporary file, then rename), everything to resume
def save_checkpoint(path: Path, agent, discs, cfg: TrainConfig, iteration: int, samplers=()):
    """Everything to resume but the simulation, whose episodes restart from a reset."""
    state = {"iteration": iteration,
             "ppo": agent.state_dict(),            # policy, value, optimiser, lr, obs normaliser
             "discs": discs.state_dict(),          # every D^i, its normaliser, optimiser, buffer
             "config": asdict(cfg),
             "rng": {"torch": torch.get_rng_state(), "numpy": np.random.get_state(),
                     "python": random.getstate(),
                     "samplers": [s.state_dict() if hasattr(s, "state_dict") else None for s in samplers]}}
    tmp = path.with_name(path.name + ".tmp")
    torch.save(state, tmp)
    os.replace(tmp, path)


def load_checkpoint(path: Path, agent, discs, samplers=()) -> int:
    """Restore agent and discriminators and the RNG streams; returns the iteration."""
    if not path.exists():
        raise ConfigError(f"--resume: no checkpoint at {path}")
    state = torch.load(path, map_location=agent.device, weights_only=False)
    agent.load_state_dict(state["ppo"])
    discs.load_state_dict(state["discs"])
    for sampler, s in zip(samplers, state["rng"].get("samplers", [])):
        if s is not None:
            sampler.load_state_dict(s)
    torch.set_rng_state(state["rng"]["torch"].cpu())
    np.random.set_state(state["rng"]["numpy"])
    random.setstate(state["rng"]["python"])
    return int(state["iteration"])


def config_from_dict(d: dict) -> TrainConfig:
    tup = lambda sub: {k: tuple(v) if isinstance(v, list) else v for k, v in sub.items()}  # noqa: E731
    return TrainConfig(**{**tup(d), "ppo": PPOConfig(**tup(d["ppo"])), "disc": DiscConfig(**tup(d["disc"]))})


# ========== The wheeled ANYmal: environment, motion data M^i, checks before any training
def load_style_data(cfg: TrainConfig, style_names, dt: float, phi_dim: int) -> list:
    """One MotionSampler per style with clips, None for data-free styles (Sec. II-D)."""
    import motion_data
    if unknown := set(cfg.clips) - set(style_names):
        raise ConfigError(f"clips given for unknown style(s) {sorted(unknown)}; "
                          f"the styles are {list(style_names)}")
    samplers = []
    for i, name in enumerate(style_names):
        if not (patterns := cfg.clips.get(name)):
            samplers.append(None)                   # data-free (Sec. II-D)
            continue
        # patterns are relative to the repository (absolute ones are taken as they are)
        files = sorted({Path(p) for pat in patterns for p in glob.glob(str(ROOT / pat))})
        if not files:
            raise ConfigError(f"style {name!r}: no motion file matches {list(patterns)} under "
                              f"{ROOT}; run `make data` or fix TrainConfig.clips")
        try:
            clips = [motion_data.load_clip(f) for f in files]
            sampler = motion_data.MotionSampler(clips, dt=dt, seed=cfg.seed + i)
        except ValueError as e:           # MotionFileError names file, field and frame
            raise ConfigError(f"style {name!r}: {e}") from e
        if (width := sampler.phi_s.shape[1]) != phi_dim:
            raise ConfigError(f"style {name!r}: phi of {files[0].name} has {width} columns, "
                              f"the environment's phi has {phi_dim}")
        samplers.append(sampler)
    return samplers


def check_tasks(cfg: TrainConfig, task_names, style_names):
    """A weight per task, every style with data used by a task; env_aow.check_config checks the rest."""
    if len(cfg.task_weights) != len(task_names):
        raise ConfigError(f"task_weights has {len(cfg.task_weights)} entries, the tasks are "
                          f"{list(task_names)}: give one weight each")
    used = {s for w, t in zip(cfg.task_weights, task_names) if w > 0 for s in TASK_STYLES.get(t, ())}
    for style in cfg.clips:
        if style in style_names and cfg.clips[style] and style not in used:
            raise ConfigError(f"style {style!r} has motion data but no task with weight > 0 "
                              f"uses it (task_weights {tuple(cfg.task_weights)})")


def build_aow(cfg: TrainConfig, **env_overrides):
    """The batched AoW environment and its samplers, after every check that can fail."""
    from env_aow import AowEnv, EnvConfig, check_config
    check_tasks(cfg, AowEnv.TASK_NAMES, AowEnv.STYLE_NAMES)
    try:                              # an unknown or impossible env setting, named
        env_cfg = EnvConfig(**{"num_envs": cfg.num_envs, "seed": cfg.seed,
                               "task_weights": tuple(cfg.task_weights), **cfg.env, **env_overrides})
        check_config(env_cfg)
    except (ValueError, TypeError) as e:
        raise ConfigError(str(e)) from e
    samplers = load_style_data(cfg, AowEnv.STYLE_NAMES, AowEnv.DT, AowEnv.PHI_DIM)
    env = AowEnv(env_cfg)
    task = AowEnv.TASK_NAMES.index("standup")
    if cfg.standup_rsi > 0 and cfg.task_weights[task] > 0:
        # Reference-state init (not in the paper, which starts every stand-up on four wheels):
        # some episodes begin upright on the hind wheels, so balancing, two-wheel driving and
        # the sit-down are practised before the stand-up itself is found.
        import motion_data
        clip = motion_data.load_clip(ROOT / "data" / "standup.json")
        g = motion_data.phi_of_frames(clip.frames)[:, motion_data.PHI_SLICES["gravity_b"]]
        # standing: base x axis within 15 deg of vertical, i.e. gravity along -x_base
        upright = clip.frames[-g[:, 0] > math.cos(math.radians(15.0))]
        env.set_init_frames(task, upright, cfg.standup_rsi)
    return env, samplers


# ========== Evaluation: did it learn the skills? Fixed-seed episodes, one table, eval.json
def load_agent(path: Path):
    state = torch.load(path, map_location="cpu", weights_only=False)
    return state, config_from_dict(state["config"])


def policy_in_env(state, cfg: TrainConfig, **env_overrides):
    """A fresh AoW environment and the checkpoint's policy in evaluation mode."""
    import env_aow
    env = env_aow.AowEnv(env_aow.EnvConfig(**{**cfg.env, "pushes": False, **env_overrides}))
    agent = PPO(env.num_obs, env.num_actions, env.num_envs, cfg.ppo)
    agent.load_state_dict(state["ppo"])
    agent.eval_mode()
    return env, agent


def run_episodes(agent, env, max_steps: int):
    """Every robot's FIRST episode under the deterministic policy; per-step state records.

    Returns (states: dict key -> (T, N) or (T, N, k) arrays, alive: (T, N) bool with the
    steps each robot was still in its first episode, fell: (N,) bool).
    """
    obs = env.reset()
    alive, fell = torch.ones(env.num_envs, dtype=torch.bool), torch.zeros(env.num_envs, dtype=torch.bool)
    records, alive_t = defaultdict(list), []
    for _ in range(max_steps):
        obs, _, dones, extras = env.step(agent.act_inference(obs))
        alive_t.append(alive.clone())
        for key, value in extras["state"].items():
            records[key].append(torch.as_tensor(value).clone())
        records["style"].append(extras["style"].clone())
        fell |= alive & dones & ~extras["time_outs"]
        alive &= ~dones
        if not alive.any():
            break
    return ({k: torch.stack(v).numpy() for k, v in records.items()},
            torch.stack(alive_t).numpy(), fell.numpy())


def standup_metrics(s: dict, alive: np.ndarray, fell: np.ndarray, dt: float):
    """Stand-up and sit-down rows of the table from the records of run_episodes.

    s: key -> (T, N) per-step state of env_aow (phase -1 walk, 0 stand, 1 drive, 2 sit);
    alive: (T, N) steps of each robot's first episode; fell: (N,) it ended by a failure.
    """
    N = alive.shape[1]
    last = s["phase"][np.maximum(alive.sum(0) - 1, 0), np.arange(N)]       # (N,) at its end
    standing = s["standing"] & alive & (s["phase"] < 2)                    # (T, N) before sit
    stood, drive = standing.any(0), standing & (s["phase"] == 1)
    nan = float("nan")
    stand = {"stand_rate": float(stood.mean()),
             # a switch ends in the new skill: it stood and did not fall before the sit command
             "success_rate": float((stood & ~(fell & (last < 2))).mean()),
             "stand_duration_s": float(standing.sum(0).mean() * dt),
             "two_wheel_tracking_error_m_s": float(s["nav_error"][drive].mean()) if drive.any() else nan}
    # sit-down: back on four wheels (front contact, trunk within 30 deg of level) at the end
    # of an episode that did not fall; touchdown = the front wheels' first contact after the
    # sit command, peaks over +-0.1 s around it while the robot is still in that episode
    sat = stood & ~fell & (s["phase"][-1] == 2) & s["front_contact"][-1] \
        & (s["alpha"][-1] > math.radians(60.0))
    sitting = (s["phase"] == 2) & alive
    touch = sitting[1:] & s["front_contact"][1:] & ~s["front_contact"][:-1]    # (T-1, N)
    vz, knee = [], []
    for i in np.flatnonzero(stood & touch.any(0)):
        k = int(np.argmax(touch[:, i])) + 1
        w = slice(max(k - 5, 0), k + 6)
        vz.append(np.abs(s["base_vz"][w, i][alive[w, i]]).max())
        knee.append(np.abs(s["knee_torque"][w, i][alive[w, i]]).max())
    sit = {"success_rate": float(sat.sum() / stood.sum()) if stood.any() else nan,
           "peak_vertical_speed_m_s": float(np.mean(vz)) if vz else nan,
           "peak_knee_torque_Nm": float(np.mean(knee)) if knee else nan}
    return stand, sit


def mean_or_nan(x: np.ndarray) -> float:
    return float(x.mean()) if x.size else float("nan")


def evaluate(path: Path, episodes: int = 32, seed: int = 12345) -> dict:
    """The skills table of the README, written to <run>/eval.json beside the checkpoint."""
    from env_aow import AowEnv
    state, cfg = load_agent(path)
    weight = dict(zip(AowEnv.TASK_NAMES, cfg.task_weights))
    table = {"checkpoint": str(path), "iteration": state["iteration"], "robots": episodes}

    def episodes_of(task: str, **overrides):         # every robot on `task`
        weights = tuple(float(t == task) for t in AowEnv.TASK_NAMES)
        env, agent = policy_in_env(state, cfg, num_envs=episodes, seed=seed, task_weights=weights, **overrides)
        try:
            return run_episodes(agent, env, int(env.cfg.episode_s / env.dt) + 1), env.dt
        finally:
            env.close()

    if weight["walk"] > 0:
        (s, alive, fell), dt = episodes_of("walk")
        settled = alive.copy()
        settled[: int(1.0 / dt)] = False            # the first second starts from rest
        back = s["command"][..., 0] < 0                      # (T, N) commanded backwards
        table["walk"] = {"lin_vel_error_m_s": float(s["lin_vel_error"][settled].mean()),
                         "ang_vel_error_rad_s": float(s["ang_vel_error"][settled].mean()),
                         "fall_rate": float(fell.mean()),
                         # the same error split by the sign of the commanded vx
                         "lin_vel_error_forward_m_s": mean_or_nan(s["lin_vel_error"][settled & ~back]),
                         "lin_vel_error_backward_m_s": mean_or_nan(s["lin_vel_error"][settled & back]),
                         # the walk clips drive at 0.639 m (data/README.md): lower is a crouch
                         "mean_base_height_m": float(s["base_height"][settled].mean())}
    if weight["duck"] > 0:
        for name, prefix in (("duck", 0.0), ("switch_walk_to_duck", 2.0)):
            (s, alive, fell), dt = episodes_of("duck", walk_prefix_s=(prefix, prefix))
            touched = (s["table_contact"] & alive).any(0)
            reached = ((s["goal_dx"] <= 0.0) & alive).any(0)
            table[name] = {"success_rate": float((reached & ~touched & ~fell).mean()),
                           "touched_table": float(touched.mean()), "fall_rate": float(fell.mean()),
                           # how deep it crouched: the lowest base height, mean over robots
                           "lowest_base_m": float(np.where(alive, s["base_height"], np.inf)
                                                  .min(0).mean())}
    if weight["standup"] > 0:
        # the sit command at 5 s for every robot, so a 2 s walk still leaves 3 s to stand
        for name, prefix in (("standup", 0.0), ("switch_walk_to_stand", 2.0)):
            records, dt = episodes_of("standup", walk_prefix_s=(prefix, prefix), sit_time_s=(5.0, 5.0))
            table[name], sit = standup_metrics(*records, dt)
            if name == "standup":
                table["sitdown"] = sit
                table["switch_stand_to_sit"] = {"success_rate": sit["success_rate"]}
    (path.parent / "eval.json").write_text(json.dumps(table, indent=2))
    return table


def format_eval(table: dict) -> str:
    lines = [f"evaluation of {table['checkpoint']} (iteration {table['iteration']}, "
             f"{table['robots']} robots per skill, fixed seed)"]
    lines += [f"  {skill:22s} " + ", ".join(f"{k} {v:.3f}" for k, v in values.items())
              for skill, values in table.items() if isinstance(values, dict)]
    return "\n".join(lines)


# ========== make play: a scripted tour of the skills as a GIF, learning-curve plots, TorchScript
PLOTS = (("train/reward", "train/task_reward", "train/style_reward"),
         ("episode/stand_duration_s", "episode/length_s"), ("disc/walk/d_data", "disc/walk/d_policy",
         "disc/duck/d_data", "disc/duck/d_policy", "disc/sit/d_data", "disc/sit/d_policy"),
         ("rew/lin_vel", "rew/ang_vel", "rew/duck", "rew/alpha", "rew/track_lin", "rew/sit_down"))


def plot_curves(run_dir: Path) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    with open(run_dir / "metrics.csv") as f:
        rows = list(csv.DictReader(f))
    fig, axes = plt.subplots(1, len(PLOTS), figsize=(5 * len(PLOTS), 3.5))
    for ax, keys in zip(axes, PLOTS):
        for key in keys:
            pts = [(float(r["iteration"]), float(r[key])) for r in rows if r.get(key)]
            if pts:
                ax.plot(*zip(*pts), label=key)
        ax.set_xlabel("iteration")
        ax.legend(fontsize=7)
    fig.tight_layout()
    out = run_dir / "curves.png"
    fig.savefig(out, dpi=80)
    plt.close(fig)
    return out


def play_command(args) -> int:
    from PIL import Image
    run_dir = Path(args.runs_dir) / args.run_name
    path = Path(args.checkpoint) if args.checkpoint else run_dir / "checkpoint.pt"
    if not path.exists():
        raise ConfigError(f"no checkpoint at {path}; train first (`make train`)")
    state, cfg = load_agent(path)
    # Robot 0 walks, then ducks under its table; robot 1 walks, stands up, drives on two
    # wheels and sits down: every selector change of the paper's showcase.
    env, agent = policy_in_env(state, cfg, num_envs=2, seed=7, task_weights=(0.0, 1.0, 1.0),
                               walk_prefix_s=(2.0, 2.0), sit_time_s=(5.0, 5.0))
    frames, obs = [], env.reset()
    finished = torch.zeros(env.num_envs, dtype=torch.bool)
    try:
        for t in range(int(env.cfg.episode_s / env.dt)):
            obs, _, dones, extras = env.step(agent.act_inference(obs))
            if t % 3 == 0:                                        # ~17 frames per second
                frames.append(np.concatenate(env.render([0, 1]), axis=1))
            finished |= dones
            if finished.all():                                    # both episodes have ended
                break
    finally:
        env.close()
    gif = run_dir / "play.gif"
    images = [Image.fromarray(f) for f in frames]
    images[0].save(gif, save_all=True, append_images=images[1:], duration=60, loop=0)
    export_actor(agent, str(run_dir / "policy.pt"))
    curves = plot_curves(run_dir) if (run_dir / "metrics.csv").exists() else None
    print(f"wrote {gif} ({len(frames)} frames), {run_dir / 'policy.pt'} (TorchScript)"
          + (f", {curves}" if curves else ""))
    return 0


# ======================================== Command line
CLI_FIELDS = ("preset", "num_envs", "iterations", "seed", "device", "run_name", "save_every")


def apply_setting(cfg: TrainConfig, item: str) -> None:
    """--set KEY=VALUE: KEY a TrainConfig field, ppo.<field>, disc.<field> or env.<EnvConfig
    field>; VALUE in JSON (true, 0.5, [1, 0, 5]), else taken as a string."""
    from env_aow import EnvConfig
    key, sep, text = item.partition("=")
    try:
        value = json.loads(text)
    except json.JSONDecodeError:
        value = text
    value = tuple(value) if isinstance(value, list) else value
    head, _, name = key.partition(".")
    target = {"ppo": cfg.ppo, "disc": cfg.disc}.get(head) if name else cfg
    known = {f.name for f in fields(EnvConfig if head == "env" else target or cfg)} if sep else set()
    if not sep or (name or key) not in known or (head not in ("ppo", "disc", "env") and name):
        raise ConfigError(f"--set {item!r}: expected KEY=VALUE with KEY a field of TrainConfig, "
                          f"ppo.<PPOConfig field>, disc.<DiscConfig field> or env.<EnvConfig field>")
    if head == "env":
        cfg.env = {**cfg.env, name: value}
    else:
        setattr(target, name or key, value)


def config_from_args(args) -> TrainConfig:
    args.preset = args.preset or "paper"
    if args.preset not in PRESETS:
        raise ConfigError(f"unknown preset {args.preset!r}; choose one of {sorted(PRESETS)}")
    cfg = PRESETS[args.preset]()
    cfg.preset = cfg.run_name = args.preset          # --run-name, if given, overrides it below
    for name in CLI_FIELDS[1:]:
        if getattr(args, name) is not None:
            setattr(cfg, name, getattr(args, name))
    for item in getattr(args, "set", None) or ():
        apply_setting(cfg, item)
    check_settings(cfg)
    if cfg.device.startswith("cuda") and not torch.cuda.is_available():
        raise ConfigError(f"--device {cfg.device}: no CUDA device here; use --device cpu")
    return cfg


def check_settings(cfg: TrainConfig) -> None:
    if cfg.iterations < 1 or cfg.num_envs < 1 or cfg.save_every < 1:
        raise ConfigError("iterations, num_envs and save_every must be >= 1")
    late = cfg.late_style_weight
    if late and not (len(late) == 2 and all(isinstance(x, (int, float)) for x in late)
                     and late[0] >= 0 and late[1] >= 0):
        raise ConfigError(f"late_style_weight {late!r}: expected [iteration >= 0, weight >= 0] or []")


def train_command(args) -> int:
    cfg = config_from_args(args)
    run_dir = Path(args.runs_dir) / cfg.run_name
    if args.resume:
        if not (run_dir / "checkpoint.pt").exists():
            raise ConfigError(f"--resume: no checkpoint at {run_dir / 'checkpoint.pt'}")
        _, saved = load_agent(run_dir / "checkpoint.pt")
        # the saved settings, with the command line's on top: --iterations, --device and
        # --save-every may change; --set changes a setting from the saved iteration on
        # (fine-tuning), said aloud and recorded in config.json
        cfg = replace(saved, **{n: getattr(args, n) for n in CLI_FIELDS
                                if n != "run_name" and getattr(args, n) is not None})
        for item in args.set or ():
            apply_setting(cfg, item)
            print(f"multiamp: --resume with --set {item}", file=sys.stderr)
        for name in ("num_envs", "seed", "preset"):      # these cannot change mid-run
            if getattr(cfg, name) != getattr(saved, name):
                raise ConfigError(f"--resume: {name} is {getattr(saved, name)!r} in {run_dir}; "
                                  f"it cannot change mid-run")
        check_settings(cfg)
    elif (run_dir / "checkpoint.pt").exists() and not args.overwrite:
        raise ConfigError(f"{run_dir} already holds a run: continue it with --resume, "
                          f"or start over with --overwrite or another --run-name")
    env, samplers = build_aow(cfg)
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "config.json").write_text(json.dumps(asdict(cfg), indent=2))
    print(f"multiamp: preset {cfg.preset}, {env.num_envs} robots, {cfg.iterations} iterations "
          f"-> {run_dir}", file=sys.stderr)
    try:
        agent, _, metrics = learn(env, samplers, cfg, run_dir, resume=args.resume)
    finally:
        env.close()
    if metrics.get("iteration") == cfg.iterations and not args.no_eval:
        print(format_eval(evaluate(run_dir / "checkpoint.pt", episodes=args.eval_robots)))
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="multiamp.py", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    t = sub.add_parser("train", help="train a preset (Algorithm 1)")
    by_name = {f.name: f for f in fields(TrainConfig)}
    for f in map(by_name.get, CLI_FIELDS):
        t.add_argument("--" + f.name.replace("_", "-"), type=type(f.default), default=None,
                       help=f"{f.metadata['help']} (default: the preset's; {f.default!r} in `paper`)")
    t.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="any other setting, repeatable: env.table_terminates=false, ppo.learning_rate=3e-4")
    t.add_argument("--resume", action="store_true", help="continue runs/<run-name> where it stopped (with --set: "
                                                           "that setting changed from here on)")
    t.add_argument("--overwrite", action="store_true", help="start over in an existing run folder")
    t.add_argument("--no-eval", action="store_true", help="skip the evaluation at the end")
    t.add_argument("--eval-robots", type=int, default=32, help="robots per skill in the evaluation")
    t.add_argument("--runs-dir", default=str(ROOT / "runs"), help="where run folders go")
    e = sub.add_parser("eval", help="fixed-seed episodes of every skill -> table, eval.json")
    e.add_argument("--checkpoint", required=True)
    e.add_argument("--robots", type=int, default=32, help="robots per skill")
    p = sub.add_parser("play", help="scripted selector changes -> play.gif, plots, TorchScript")
    p.add_argument("--run-name", default="paper")
    p.add_argument("--checkpoint", default=None, help="default: runs/<run-name>/checkpoint.pt")
    p.add_argument("--runs-dir", default=str(ROOT / "runs"))
    args = parser.parse_args(argv)
    torch.set_num_threads(1)          # the cores belong to the simulation workers
    try:
        if args.command == "train":
            return train_command(args)
        if args.command == "eval":
            print(format_eval(evaluate(Path(args.checkpoint), episodes=args.robots)))
            return 0
        return play_command(args)
    except ConfigError as err:
        print(f"multiamp: configuration error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
