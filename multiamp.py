"""Multi-AMP training program: Algorithm 1 of the paper, top to bottom.

Paper: Vollenweider et al., "Advanced Skills through Multiple Adversarial Motion Priors in
Reinforcement Learning" (arXiv:2203.14912).
  - Algorithm 1 (Sec. II-C): roll out the policy, add the style reward of the ACTIVE style to
    the task reward, file each transition into that style's buffer B^d, run n_updates updates
    of every discriminator, then one PPO update: `learn()` and `rollout()`, commented with the
    algorithm's line numbers as typeset (its end-lines are numbered too).
  - Sec. II-D: data-free styles get style reward 0 (they have no discriminator).
  - Sec. III: the styles and tasks (walk, duck, stand-up weighted [1, 1, 5]) and the six
    experiment configurations; Sec. III-B: the sit-down style uses the reversed stand-up.

The one file that wires the concept files together: env_aow.py (the robot), ppo.py,
discriminator.py (D^i, B^i, Eq. 1-2) and motion_data.py (phi, M^i). The loop knows only the
VecEnv interface (reset, step -> obs, rewards, dones, extras) plus extras["phi"],
["phi_next"], ["style"], ["style_switched"], ["time_outs"] and, optional, ["prefix_ends"],
so it trains the test environments in tests/ as well as the wheeled ANYmal. Using a trained
policy (evaluation, GIF, plots, export) is evaluate.py's.

Settings: TrainConfig and the presets are train_config.py's; a preset's schedule is applied
between iterations here (apply_schedule). Commands: `train` (a preset, then evaluate.py's
table) and `show` (every setting that would run, and its source).
Left out: the learned actuator network (env_aow.py has a simple drive model instead),
multi-GPU simulation.
Imports: numpy, torch, tqdm and the project's concept files (evaluate.py after training).
"""
from __future__ import annotations

import argparse
import contextlib
import glob
import json
import math
import os
import random
import re
import shutil
import signal
import sys
import time
from collections import defaultdict
from dataclasses import asdict, fields
from pathlib import Path

import numpy as np
import torch

from discriminator import MultiStyleDiscriminators
from ppo import PPO
from run_files import (FIXED_ON_RESUME, Logger, RunLock, check_checkpoint_fits, keep_checkpoint,  # noqa: F401
                       load_checkpoint, read_checkpoint, save_checkpoint, write_atomically)
from train_config import (PRESETS, TASK_STYLES, ConfigError, TrainConfig,  # noqa: F401 (the interface)
                          all_settings, apply_setting, build_config, preset_chain, check_settings, config_from_dict,
                          full_env, parse_setting, setting_default, show)

ROOT = Path(__file__).resolve().parent

class NonFiniteError(RuntimeError):
    """A NaN or inf in training; the run stops before it can reach a checkpoint."""


# ======================================== Algorithm 1
def apply_schedule(env, cfg: TrainConfig, it: int) -> dict:
    """Before iteration it (not in the paper): every setting the schedule names takes its value
    of it, the preset's own before its first entry. -> the values as numbers, for the log"""
    if not cfg.schedule or not hasattr(env, "configure"):
        return {}
    settings = all_settings(cfg)
    values = {key: settings[key] for changes in cfg.schedule.values() for key in changes}
    from aow_config import scheduled
    values.update(scheduled(cfg.schedule, it))
    env.configure({key[4:]: value for key, value in values.items()})
    out = {}
    for key, value in values.items():
        items = enumerate(value) if isinstance(value, (list, tuple)) else [(None, value)]
        out.update({f"schedule/{key}" + (f"/{i}" if i is not None else ""): float(x) for i, x in items})
    return out



def learn(env, samplers: list, cfg: TrainConfig, run_dir: Path, resume: bool = False,
          progress: bool = True):
    """Train `env` with Multi-AMP. samplers[i](K) -> (phi_s, phi_s') from M^i, or None (data-free).

    Returns (agent, discs, metrics of the last iteration). Writes config.json (once a resumed
    checkpoint has loaded), metrics.csv, TensorBoard events and checkpoints into run_dir.
    """
    random.seed(cfg.seed), np.random.seed(cfg.seed), torch.manual_seed(cfg.seed)
    cfg.ppo.seed = cfg.seed                   # PPO seeds its own init and sampling stream
    device = torch.device(cfg.device)
    run_dir.mkdir(parents=True, exist_ok=True)
    names = list(env.STYLE_NAMES)
    # Alg. 1 lines 1-2, 5: initialise the policy pi, the value function V and R (PPO's roll-out storage)
    agent = PPO(env.num_obs, env.num_actions, env.num_envs, cfg.ppo, device)
    # Alg. 1 lines 3-4: n style buffers B^i and n discriminators D^i; none for a data-free style (II-D)
    discs = MultiStyleDiscriminators(names, samplers, env.phi_dim, cfg.disc, device)
    ckpt_path = run_dir / "checkpoint.pt"
    start = load_checkpoint(ckpt_path, agent, discs, samplers) if resume else 0
    write_atomically(run_dir / "config.json", lambda tmp: tmp.write_text(json.dumps(asdict(cfg), indent=2)))
    logger = Logger(run_dir, keep_until=start if resume else None)
    from tqdm import tqdm           # the bar: iteration, rate, ETA, steps/s, mean reward
    bar = tqdm(total=cfg.iterations, initial=start, disable=not progress, desc="multiamp")
    apply_schedule(env, cfg, start)         # the first episodes too (the drive model is drawn at reset)
    obs = env.reset().to(device)                                            # (N, O)
    interrupted, restore_signals = catch_stop_signals()
    try:
        metrics = train_loop(env, agent, discs, obs, cfg, start, ckpt_path, samplers, logger, bar, interrupted)
    finally:
        bar.close()
        logger.close()
        restore_signals()
    return agent, discs, metrics


def train_loop(env, agent, discs, obs, cfg: TrainConfig, start: int, ckpt_path: Path, samplers, logger,
               bar, interrupted) -> dict:
    """Alg. 1 line 6, while not done: iterations from start, each logged; a checkpoint every
    save_every, at the end and when a stop signal came. -> the last iteration's metrics"""
    it, metrics, saved = start, {}, start
    try:
        for it in range(start, cfg.iterations):
            obs, metrics = iteration(env, agent, discs, obs, cfg, it)
            logger.write(metrics)
            bar.update(1)
            bar.set_postfix(steps_s=f"{metrics['time/steps_per_s']:.0f}",
                            reward=f"{metrics['train/reward']:.3f}")
            # checkpoints only between iterations: nothing of a half-done one is saved
            if (it + 1) % cfg.save_every == 0 or it + 1 == cfg.iterations or interrupted():
                save_checkpoint(ckpt_path, agent, discs, cfg, it + 1, samplers)
                saved = it + 1
                keep_checkpoint(ckpt_path, cfg, saved)
            if interrupted():
                print(f"\ninterrupted by {interrupted()}: checkpoint at iteration {it + 1} written to "
                      f"{ckpt_path}; continue with --resume", file=sys.stderr)
                return {**metrics, "stopped_by": interrupted()}
    except BaseException as err:       # a crash, a NaN, a dead worker or a second Ctrl-C
        say_where_it_stopped(err, it, ckpt_path, saved)
        raise
    return metrics


def iteration(env, agent, discs, obs, cfg: TrainConfig, it: int):
    """Alg. 1 lines 7-26, once: roll out, update the D^i, update pi and V. -> (obs, metrics)"""
    t0, stats = time.time(), RolloutStats(list(env.STYLE_NAMES))
    # not in the paper: the preset's schedule (Sec. III-C's measures phased in), and the terrain
    # curriculum's state for the log
    curricula = apply_schedule(env, cfg, it)
    curricula.update(env.curriculum_metrics() if hasattr(env, "curriculum_metrics") else {})
    # Alg. 1 lines 7-18: roll out every robot for T steps with pi
    obs = rollout(env, agent, discs, obs, cfg, stats, it)
    with every_core():       # the workers wait while the learners update: the cores are theirs
        # Alg. 1 lines 19-25: n_updates updates of every D^d on K samples of M^d and B^d
        disc_metrics = discs.update()
        # Alg. 1 line 26: update V and pi (standard PPO step using R)
        ppo_metrics = agent.update()
    check_learners(it, agent, discs, {**disc_metrics, **ppo_metrics})
    steps = cfg.ppo.num_steps * env.num_envs
    return obs, {"iteration": it + 1, "time/steps_per_s": steps / (time.time() - t0),
                 "time/total_steps": (it + 1) * steps, **stats.summary(), **disc_metrics, **ppo_metrics,
                 **curricula}


@contextlib.contextmanager
def every_core():
    """torch on every core inside (the roll-out leaves them to the workers: one thread). The
    updates give the same numbers on 1 and 2 threads (EXPERIMENTS.md#iteration-split)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(os.cpu_count() or 1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


def say_where_it_stopped(err: BaseException, it: int, ckpt_path: Path, saved: int) -> None:
    """Add the iteration and the last checkpoint to a one-line error, or print them."""
    kept = f"stopped in iteration {it + 1}; " + (f"{ckpt_path} keeps iteration {saved}" if saved
                                                 else "no checkpoint was written")
    if isinstance(err, RuntimeError) and len(err.args) == 1 and isinstance(err.args[0], str):
        err.args = (f"{err.args[0]} ({kept})",)         # the one line train_command prints
    elif isinstance(err, KeyboardInterrupt) and not err.args:
        err.args = (kept,)                              # the one line main prints
    elif isinstance(err, OSError) and err.strerror:
        err.strerror = f"{err.strerror}; {kept}"
    else:
        print(f"\n{kept}", file=sys.stderr)


def rollout(env, agent, discs, obs, cfg: TrainConfig, stats: "RolloutStats", it: int):
    """Alg. 1 lines 7-18: T steps of every robot under pi, each scored by its active style's
    D^d and filed into B^d; the roll-out goes to PPO's storage R. Returns the last obs."""
    device = agent.device
    for _ in range(cfg.ppo.num_steps):
        with torch.no_grad():
            act = agent.act(obs)
        check_finite(it, actions=act.actions)
        next_obs, r_task, dones, extras = env.step(act.actions.cpu())
        check_finite(it, task_reward=r_task, observations=next_obs, phi=extras["phi"],
                     phi_next=extras["phi_next"])
        phi = extras["phi"].to(device)                              # (N, P)
        phi_next = extras["phi_next"].to(device)                    # (N, P) before reset
        style = extras["style"].to(device)                          # (N,) d, from c_s (line 9)
        switched = extras["style_switched"].to(device)              # (N,)
        # Alg. 1 lines 10-15: if M^d is not empty, d_t = D^d(phi(s_t), phi(s_t+1)) and
        # r_style by Eq. 2 (times disc.style_weight); 0 for data-free styles and switch steps
        r_style = discs.reward(phi, phi_next, style, switched)      # (N,)
        check_finite(it, style_reward=r_style)
        # Alg. 1 line 16: store d_t in B^d
        discs.store(phi, phi_next, style, switched)
        # Sec. II: r_t = r_task + r_style
        r_task = r_task.to(device)
        # (not in the paper) where a walking prefix hands over to the next skill, the
        # walk's returns end, bootstrapped with V(s_t) like a time-out; the env goes on
        ends, time_outs = dones, extras["time_outs"]       # dones stay the env's for stats
        if cfg.cut_prefix_returns and "prefix_ends" in extras:
            ends, time_outs = ends | extras["prefix_ends"], time_outs | extras["prefix_ends"]
        # Alg. 1 line 16: ... and tau in R
        agent.store(obs, act, r_task + r_style, ends.to(device), time_outs.to(device))
        stats.add(r_task, r_style, style, dones, extras)
        obs = next_obs.to(device)
    agent.finish_rollout(obs)
    return obs


def check_finite(it: int, **tensors) -> None:
    """NonFiniteError naming the quantity and the robots (rows) where a tensor is NaN or inf."""
    for name, x in tensors.items():
        bad = ~torch.isfinite(x.reshape(x.shape[0], -1)).all(1) if x.dim() else ~torch.isfinite(x)
        if bad.any():
            rows = torch.nonzero(bad.reshape(-1)).flatten().tolist()
            more = f" and {len(rows) - 10} more" if len(rows) > 10 else ""
            raise NonFiniteError(f"iteration {it + 1}: {name.replace('_', ' ')} is not finite for "
                                 f"robots {rows[:10]}{more}")


def check_learners(it: int, agent, discs, metrics: dict) -> None:
    """After the updates: every loss and diagnostic, every weight of pi, V and each D^i finite."""
    for key, value in metrics.items():
        if not math.isfinite(value):
            raise NonFiniteError(f"iteration {it + 1}: {key} is {value}")
    nets = [("policy/value", agent.actor_critic)] + [(f"discriminator {n}", d) for n, d in
                                                     zip(discs.names, discs.discs) if d is not None]
    for net, module in nets:
        for name, p in module.named_parameters():
            if not torch.isfinite(p).all():
                raise NonFiniteError(f"iteration {it + 1}: {net} weights {name} are not finite")


class RolloutStats:
    """Sums over one roll-out, turned into the per-iteration metrics listed in the README.

    Task reward terms are normalised by the number of robot-steps that RECEIVE them (the
    paper's Fig. 6 normalisation), so a term of a task with few robots is not diluted.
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
        # the walk task's (task 0) own tracking: rew/lin_vel and rew/ang_vel also count duck and prefix steps
        state, task = extras.get("state", {}), extras.get("task")
        walkers = 0 if task is None else (task == 0).sum()
        terms += [(f"walk/{key}", state[key].sum(), walkers) for key in ("lin_vel_error", "ang_vel_error")
                  if key in state]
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
        out.update({k: float(np.mean(v)) for k, v in self.episode.items() if v})
        if stood := self.episode.get("episode/stand_duration_s"):        # Fig. 6: the longest stand
            out["episode/stand_duration_max_s"] = float(max(stood))
        return {**out, "env/blowups": self.sum["env/blowups"]}          # a count, not a mean


def catch_stop_signals():
    """First Ctrl-C or SIGTERM: finish the iteration, checkpoint, exit. A second stops at once.
    Returns (interrupted() -> the signal's name or "", restore())."""
    hit, stops = [], (signal.SIGINT, signal.SIGTERM)
    previous = {sig: signal.getsignal(sig) for sig in stops}

    def handler(signum, frame):
        hit.append(signal.Signals(signum).name)
        if len(hit) > 1:
            for sig in stops:
                signal.signal(sig, previous[sig])
            raise KeyboardInterrupt
        print(f"\n{hit[0]}: finishing this iteration, then writing a checkpoint", file=sys.stderr)

    def restore():
        for sig in stops:
            signal.signal(sig, previous[sig])
    try:
        for sig in stops:
            signal.signal(sig, handler)
    except ValueError:          # not the main thread (e.g. inside some test runners)
        return (lambda: ""), (lambda: None)
    return (lambda: hit[0] if hit else ""), restore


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


def build_aow(cfg: TrainConfig):
    """The batched AoW environment and its samplers, after every check that can fail."""
    from aow_config import check_config, env_config, regrouped, scheduled, with_settings
    from env_aow import AowEnv
    check_tasks(cfg, AowEnv.TASK_NAMES, AowEnv.STYLE_NAMES)
    try:                              # an unknown or impossible env setting, named
        env_cfg = env_config(**cfg.env, num_envs=cfg.num_envs, seed=cfg.seed, task_weights=tuple(cfg.task_weights))
        check_config(env_cfg)
        ends = [it for it in cfg.schedule] + [v["until"] for c in cfg.schedule.values() for v in c.values()
                                              if isinstance(v, dict)]
        for it in sorted(ends):        # the settings at each entry and at each ramp's end
            changes = {key[4:]: value for key, value in scheduled(cfg.schedule, it).items()}
            check_config(with_settings(env_cfg, **regrouped(changes)))
    except (ValueError, TypeError) as e:
        raise ConfigError(str(e)) from e
    samplers = load_style_data(cfg, AowEnv.STYLE_NAMES, AowEnv.DT, AowEnv.PHI_DIM)
    task = AowEnv.TASK_NAMES.index("standup")
    upright = standing_frames() if cfg.standup_rsi > 0 and cfg.task_weights[task] > 0 else None
    env = AowEnv(env_cfg)
    if upright is not None:
        # Reference-state init (not in the paper, which starts every stand-up on four wheels):
        # some episodes begin upright on the hind wheels, so balancing, two-wheel driving and
        # the sit-down are practised before the stand-up itself is found.
        env.set_init_frames(task, upright, cfg.standup_rsi)
    return env, samplers


def standing_frames(path: Path = ROOT / "data" / "standup.json"):
    """The frames of the stand-up clip with the base x axis within 15 deg of vertical (gravity
    along -x_base). (F, C)"""
    import motion_data
    try:
        clip = motion_data.load_clip(path)
    except (OSError, ValueError) as e:      # MotionFileError names file, field and frame
        raise ConfigError(f"standup_rsi: {e}") from None
    g = motion_data.phi_of_frames(clip.frames)[:, motion_data.PHI_SLICES["gravity_b"]]
    upright = clip.frames[-g[:, 0] > math.cos(math.radians(15.0))]
    if not len(upright):
        raise ConfigError(f"standup_rsi: {path} has no frame standing within 15 deg of vertical")
    return upright


# ======================================== Command line
CLI_FIELDS = ("preset", "num_envs", "iterations", "seed", "device", "run_name", "save_every")


RUN_FILES = ("checkpoint.pt", "checkpoint.pt.tmp", "kept", "config.json", "metrics.csv", "metrics.tmp", "tb",
             "eval.json", "play.gif", "curves.png", "policy.pt")


def run_folder(args) -> Path:
    """runs/<run-name>, the name one plain folder name (nothing outside runs/ can be written)."""
    if Path(args.runs_dir).exists() and not Path(args.runs_dir).is_dir():
        raise ConfigError(f"--runs-dir {args.runs_dir}: is a file, not a folder")
    name = args.run_name if args.run_name is not None else ("paper" if args.preset is None else args.preset)
    if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._-]*", name):
        raise ConfigError(f"--run-name {name!r}: one folder name under {args.runs_dir} "
                          f"(letters, digits, '.', '_', '-'; not starting with '.' or '-')")
    return Path(args.runs_dir) / name


def config_for_run(args, run_dir: Path) -> TrainConfig:
    """The settings of `train`: a preset with flags and --set, or on --resume the saved run's
    with the flags and --set on top (a --set changes it from the saved iteration on)."""
    flags = {n: getattr(args, n) for n in CLI_FIELDS[1:]}
    if not args.resume:
        held = [f for f in RUN_FILES if (run_dir / f).exists()]
        if held and not args.overwrite:
            raise ConfigError(f"{run_dir} already holds a run ({', '.join(held)}): continue it with "
                              f"--resume, or start over with --overwrite or another --run-name")
        return build_config("paper" if args.preset is None else args.preset, flags, args.set or ())[0]
    state = read_checkpoint(run_dir / "checkpoint.pt")
    saved = config_from_dict(state["config"])
    check_checkpoint_fits(saved, run_dir)
    # run_name: the folder it continues in (a branch copied from another run names its own)
    cfg, _ = build_config(saved.preset, {**flags, "preset": args.preset, "run_name": run_dir.name},
                          args.set or (), base=saved)
    before, after = all_settings(saved), all_settings(cfg)
    for key in FIXED_ON_RESUME:            # compared as JSON: a saved tuple comes back a list
        if json.dumps(before[key]) != json.dumps(after[key]):
            raise ConfigError(f"--resume: {key} is {json.dumps(before[key])} in {run_dir}; "
                              f"it cannot change mid-run")
    if cfg.iterations <= state["iteration"]:
        raise ConfigError(f"--resume: {run_dir} has done {state['iteration']} iterations; "
                          f"--iterations {cfg.iterations} must be more")
    for item in args.set or ():
        print(f"multiamp: --resume with --set {item}", file=sys.stderr)
    return cfg


def train_command(args) -> int:
    if args.eval_robots < 1 and not args.no_eval:
        raise ConfigError(f"--eval-robots {args.eval_robots}: at least 1, or --no-eval")
    if args.preset is not None:
        preset_chain(args.preset)                  # an unknown name, '' too, before any folder
    run_dir = run_folder(args)
    cfg = config_for_run(args, run_dir)
    lock = RunLock(run_dir)
    lock.acquire()                                 # one writer: a second trainer or --overwrite stops here
    try:
        return train_locked(args, cfg, run_dir)
    finally:
        lock.release()


def train_locked(args, cfg: TrainConfig, run_dir: Path) -> int:
    """train_command's run, its folder locked: robots, Algorithm 1, the evaluation. -> exit status"""
    import env_aow
    env, samplers = build_aow(cfg)                 # every check that can fail, then the robots
    cfg.env = full_env(cfg.env)                    # config.json: every setting that runs
    if args.overwrite and not args.resume:         # the old run's files go, nothing else
        for path in (run_dir / name for name in RUN_FILES):
            if path.is_dir():
                shutil.rmtree(path)
            else:
                path.unlink(missing_ok=True)
    print(f"multiamp: preset {cfg.preset}, {env.num_envs} robots, {cfg.iterations} iterations "
          f"-> {run_dir}", file=sys.stderr)
    try:
        _, _, metrics = learn(env, samplers, cfg, run_dir, resume=args.resume)
    except (NonFiniteError, env_aow.WorkerError) as err:
        print(f"multiamp: {err}", file=sys.stderr)
        return 1
    finally:
        env.close()
    if stopped := metrics.get("stopped_by"):       # 130 (SIGINT), 143 (SIGTERM): `make train && ...` stops
        return 128 + signal.Signals[stopped].value
    if metrics.get("iteration") == cfg.iterations and not args.no_eval:
        import evaluate
        print(evaluate.format_eval(evaluate.evaluate(run_dir / "checkpoint.pt", episodes=args.eval_robots)))
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="multiamp.py", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    train = sub.add_parser("train", help="train a preset (Algorithm 1), then evaluate it")
    paper, by_name = build_config("paper")[0], {f.name: f for f in fields(TrainConfig)}
    for f in map(by_name.get, CLI_FIELDS):
        train.add_argument("--" + f.name.replace("_", "-"), type=type(f.default), default=None,
                           help=f"{f.metadata['help']} (`paper`: {getattr(paper, f.name)!r})")
    train.add_argument("--set", action="append", metavar="KEY=VALUE", help="any other setting, "
                       "repeatable: env.tasks.table_terminates=false, env.rewards.torque=-1e-5 (`show` lists them)")
    train.add_argument("--resume", action="store_true", help="continue runs/<run-name> where it "
                       "stopped (with --set: that setting changed from here on)")
    train.add_argument("--overwrite", action="store_true", help="start over in an existing run folder")
    train.add_argument("--no-eval", action="store_true", help="skip the evaluation at the end")
    train.add_argument("--eval-robots", type=int, default=32, help="robots per skill in the evaluation")
    train.add_argument("--runs-dir", default=str(ROOT / "runs"), help="where run folders go")
    show_ = sub.add_parser("show", help="print every setting a preset would run and where it comes from")
    show_.add_argument("preset", nargs="?", default="paper", help=f"one of {sorted(PRESETS)}")
    show_.add_argument("--set", action="append", metavar="KEY=VALUE", help="as for train")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)          # the cores belong to the simulation workers
    try:
        if args.command == "show":
            text = show(*build_config(args.preset, sets=args.set or ()))
            try:
                print(text)
            except BrokenPipeError:       # `show | head` closed the pipe: quiet, as cat is
                os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            return 0
        return train_command(args)
    except ConfigError as err:
        print(f"multiamp: configuration error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as err:               # a second Ctrl-C, or one in start-up or evaluation
        print(f"\nmultiamp: interrupted{f' ({err})' if err.args else ''}", file=sys.stderr)
        return 130
    except OSError as err:                         # a write that failed: read-only, a full disk
        print(f"multiamp: {err.filename or ''}: {err.strerror or err}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
