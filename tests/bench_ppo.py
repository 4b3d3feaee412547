"""ppo.py against stable-baselines3's PPO on public MuJoCo tasks, at matched settings.

`make bench-ppo` (which installs tests/requirements-bench.txt first) runs, for each task and
seed, ppo.py COPIED ALONE into a temporary folder and imported from there, as a user who
copies the file would, and stable-baselines3 2.9's PPO; then prints one table (mean return
of the episodes that end in the last 100k steps: mean over seeds, min-max, wall time) and
writes a learning-curve PNG.

Matched settings (stable-baselines3's MuJoCo defaults where they differ from ppo.py's):
8 environments, roll-outs of 256 steps (2048 samples), 10 epochs of mini-batches of 64,
Adam at a fixed 3e-4, gamma 0.99, GAE lambda 0.95, clip 0.2, no entropy bonus, value
coefficient 0.5, gradient norm 0.5, two hidden layers of 64, observation normalisation,
initial action std 1. Actions are clipped to the action space before the env sees them,
as stable-baselines3 does. Everything else stays each library's own (that is what the
benchmark measures): for ppo.py rsl_rl's ELU, default initialisation, clipped value loss,
advantages normalised per roll-out and a time-out bootstrap with V(s_t); for
stable-baselines3 tanh, orthogonal initialisation, an unclipped value loss, advantages
normalised per mini-batch and V(terminal observation).

Shell: python tests/bench_ppo.py [--tasks HalfCheetah-v5 Ant-v5] [--seeds 1 2 3]
           [--steps 1000000] [--algos ppo sb3] [--set FIELD=VALUE ...] [--jobs 2]
           [--out runs/bench_ppo] [--tag NAME] [--sb3-style] [--report]  (results/bench_ppo: the kept ones)
--set changes one PPOConfig field of ppo.py's runs (an ablation); --tag names the result
files of such a variant; --sb3-style runs ppo.py with ppo.SB3_STYLE (stable-baselines3's
choices), labelled so in the table. One run is one subprocess on one thread; --jobs of them at once.
"""
from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
NUM_ENVS, NUM_STEPS, MINIBATCH = 8, 256, 64
MATCHED = dict(num_steps=NUM_STEPS, num_epochs=10, num_minibatches=NUM_ENVS * NUM_STEPS // MINIBATCH,
               learning_rate=3e-4, schedule="fixed", gamma=0.99, lam=0.95, clip_param=0.2,
               value_coef=0.5, entropy_coef=0.0, max_grad_norm=0.5, init_std=1.0,
               actor_hidden=(64, 64), critic_hidden=(64, 64), normalize_obs=True)
LAST = 100_000                                 # the return is averaged over this many last steps


def sb3_style() -> dict:
    """ppo.SB3_STYLE of the repository; the parent process only (each run imports a copy)."""
    sys.path.insert(0, str(ROOT))
    from ppo import SB3_STYLE
    return SB3_STYLE


def copied_ppo():
    """ppo.py copied alone into a fresh folder and imported from there."""
    folder = Path(tempfile.mkdtemp(prefix="ppo_copy_"))
    shutil.copy(ROOT / "ppo.py", folder / "ppo.py")
    sys.path.insert(0, str(folder))
    import ppo
    assert Path(ppo.__file__).parent == folder, ppo.__file__       # the copy, not the repository's
    return ppo


def run_ppo(task: str, seed: int, steps: int, overrides: dict) -> list:
    """ppo.py on task; -> [(step at which an episode ended, its return), ...]"""
    import gymnasium as gym
    import torch
    ppo = copied_ppo()
    torch.manual_seed(seed)
    envs = gym.vector.SyncVectorEnv([lambda: gym.make(task)] * NUM_ENVS,
                                    autoreset_mode=gym.vector.AutoresetMode.SAME_STEP)
    envs = gym.wrappers.vector.RecordEpisodeStatistics(envs)
    low, high = envs.single_action_space.low, envs.single_action_space.high
    cfg = ppo.PPOConfig(**{**MATCHED, **overrides, "seed": seed})
    agent = ppo.PPO(envs.single_observation_space.shape[0], envs.single_action_space.shape[0], NUM_ENVS, cfg)
    obs, _ = envs.reset(seed=seed)
    episodes, step = [], 0
    while step < steps:
        for _ in range(NUM_STEPS):
            obs_t = torch.as_tensor(obs, dtype=torch.float32)
            act = agent.act(obs_t)
            obs, reward, terminated, truncated, info = envs.step(np.clip(act.actions.numpy(), low, high))
            step += NUM_ENVS
            agent.store(obs_t, act, torch.as_tensor(reward, dtype=torch.float32),
                        torch.as_tensor(terminated | truncated), torch.as_tensor(truncated & ~terminated))
            if "episode" in info:
                episodes += [(step, float(r)) for r in info["episode"]["r"][info["_episode"]]]
        agent.finish_rollout(torch.as_tensor(obs, dtype=torch.float32))
        agent.update()
    return episodes


def run_sb3(task: str, seed: int, steps: int) -> list:
    """stable-baselines3's PPO on task; -> [(step at which an episode ended, its return), ...]"""
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    class Episodes(BaseCallback):
        def __init__(self):
            super().__init__()
            self.episodes = []

        def _on_step(self) -> bool:
            self.episodes += [(self.num_timesteps, float(i["episode"]["r"])) for i in self.locals["infos"]
                              if "episode" in i]
            return True
    envs = VecNormalize(make_vec_env(task, n_envs=NUM_ENVS, seed=seed), norm_obs=True, norm_reward=False)
    model = PPO("MlpPolicy", envs, n_steps=NUM_STEPS, batch_size=MINIBATCH, n_epochs=10, learning_rate=3e-4,
                gamma=0.99, gae_lambda=0.95, clip_range=0.2, ent_coef=0.0, vf_coef=0.5, max_grad_norm=0.5,
                policy_kwargs=dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), log_std_init=0.0),
                seed=seed, device="cpu", verbose=0)
    callback = Episodes()
    model.learn(total_timesteps=steps, callback=callback)
    return callback.episodes


def one_run(args) -> int:
    """The child process: one algorithm, task and seed -> a JSON file."""
    import torch
    torch.set_num_threads(1)
    overrides = dict(parse(item) for item in args.set or ())
    start = time.time()
    episodes = (run_ppo(args.tasks[0], args.seeds[0], args.steps, overrides) if args.algos[0] == "ppo"
                else run_sb3(args.tasks[0], args.seeds[0], args.steps))
    Path(args.result).write_text(json.dumps({"task": args.tasks[0], "algo": args.algos[0], "seed": args.seeds[0],
                                             "steps": args.steps, "set": args.set or [], "wall_s": time.time() - start,
                                             "episodes": episodes}))
    return 0


def parse(item: str):
    """FIELD=VALUE, VALUE in JSON (false, 1e-8, [64, 64]) or else a string (tanh)."""
    key, _, text = item.partition("=")
    try:
        value = json.loads(text)
    except json.JSONDecodeError:
        value = text
    return key, tuple(value) if isinstance(value, list) else value


def read_results(paths) -> list:
    """Result files, each labelled for the table: sb3, ppo or ppo:<its --set items>."""
    results = [json.loads(Path(p).read_text()) for p in paths]
    for r in results:
        r["label"] = r["algo"] if r["algo"] == "sb3" or not r["set"] else "ppo:" + ",".join(r["set"])
        if r["algo"] == "ppo" and dict(parse(item) for item in r["set"]) == sb3_style():
            r["label"] = "ppo:SB3_STYLE"
    return results


def last_return(result: dict) -> float:
    """Mean return of the episodes that ended in the last LAST steps of the run."""
    tail = [r for step, r in result["episodes"] if step > result["steps"] - LAST]
    return float(np.mean(tail)) if tail else float("nan")


def report(results: list, out: Path) -> str:
    """The table (one row per task and algorithm) and curves.png beside the JSON files."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    rows, groups = ["| task | algorithm | seeds | return, last 100k steps: mean (min-max) | wall time per run |",
                    "| --- | --- | --- | --- | --- |"], {}
    for r in results:
        groups.setdefault((r["task"], r["label"]), []).append(r)
    tasks = sorted({task for task, _ in groups})
    fig, axes = plt.subplots(1, len(tasks), figsize=(6 * len(tasks), 4), squeeze=False)
    for colour, ((task, label), runs) in enumerate(sorted(groups.items())):
        ret = [last_return(r) for r in runs]
        rows.append(f"| {task} | {label} | {len(runs)} | {np.mean(ret):.0f} ({min(ret):.0f}-{max(ret):.0f}) "
                    f"| {np.median([r['wall_s'] for r in runs]) / 60:.1f} min |")
        ax = axes[0, tasks.index(task)]
        for i, r in enumerate(runs):
            if not r["episodes"]:                                       # too short to end an episode
                continue
            steps, returns = np.array(r["episodes"]).T
            w = min(20, len(returns))                                   # a running mean of 20 episodes
            ax.plot(steps[w - 1:], np.convolve(returns, np.ones(w) / w, "valid"), color=f"C{colour % 10}",
                    alpha=0.8, label=label if i == 0 else None)
        ax.set_title(task)
        ax.set_xlabel("environment steps")
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "curves.png", dpi=80)
    return "\n".join(rows)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--tasks", nargs="+", default=["HalfCheetah-v5", "Ant-v5"])
    parser.add_argument("--seeds", nargs="+", type=int, default=[1, 2, 3])
    parser.add_argument("--steps", type=int, default=1_000_000)
    parser.add_argument("--algos", nargs="+", default=["ppo", "sb3"], choices=["ppo", "sb3"])
    parser.add_argument("--set", action="append", metavar="FIELD=VALUE", help="a PPOConfig field of ppo.py's runs")
    parser.add_argument("--tag", default=None, help="name of this ppo.py variant in the files and the table")
    parser.add_argument("--sb3-style", action="store_true", help="ppo.py with ppo.SB3_STYLE (tag sb3_style)")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--out", default=str(ROOT / "runs" / "bench_ppo"))  # results/: what the docs keep
    parser.add_argument("--report", action="store_true", help="only the table and curves of the result "
                        "files already in --out (runs nothing)")
    parser.add_argument("--result", default=None, help=argparse.SUPPRESS)      # child process only
    args = parser.parse_args()
    if args.result:
        return one_run(args)
    if args.sb3_style:
        text = lambda v: v if isinstance(v, str) else json.dumps(v)       # noqa: E731  tanh, true, 1e-05
        args.set = [f"{k}={text(v)}" for k, v in sb3_style().items()] + (args.set or [])
        args.tag = args.tag or "sb3_style"
    out = Path(args.out)
    if args.report:
        results = read_results(sorted(out.glob("*.json")))
        print(report(results, out) if results else f"no result files in {out}")
        return 0
    out.mkdir(parents=True, exist_ok=True)
    jobs = []
    for task in args.tasks:
        for algo in args.algos:
            name = algo if algo == "sb3" or not (args.tag or args.set) else f"ppo-{args.tag or '_'.join(args.set)}"
            for seed in args.seeds:
                path = out / f"{task}_{name}_{seed}.json"
                cmd = [sys.executable, __file__, "--tasks", task, "--seeds", str(seed), "--steps", str(args.steps),
                       "--algos", algo, "--result", str(path)] + [a for s in args.set or () for a in ("--set", s)]
                jobs.append((cmd, path))

    def run(job):
        cmd, path = job
        if not path.exists():
            subprocess.run(cmd, check=True)
        print(f"done: {path.name}", file=sys.stderr)
    with ThreadPoolExecutor(args.jobs) as pool:
        list(pool.map(run, jobs))
    print(report(read_results(path for _, path in jobs), out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
