"""What simulation and training cost on this CPU: `make bench` and `make bench ARGS=train`.

Paper: Vollenweider et al., arXiv:2203.14912, simulate 4096 robots of Sec. III on a GPU; here
256 robots share 2 CPU cores, so what one sample costs decides how long `make train` takes.
  - `python bench.py [robots ...] [--terrain]`: policy steps per second of the batched env
    (env_aow.AowEnv) at random actions, and where a worker's time goes (stepSimulation, the
    leg PD loop, the state read, rewards, observations and resets).
  - `python bench.py physics`: the robot at 200 Hz x 4 and 100 Hz x 2 physics steps per policy
    step: standing still on four wheels, a drop from 0.3 m, rolling at 1 m/s.
  - `python bench.py train [--iterations K] [--late IT] [--robots N]`: K iterations of
    Algorithm 1 (multiamp.iteration) from iteration 0 and K from iteration IT (its schedule:
    the drive model, the joint-velocity termination and the terrain on), each split into each
    worker's Bullet stepping and Python around it, the main process's roll-out work (act,
    style reward, storage, waiting for the workers), the discriminator and PPO updates, and
    the ratio of the wall time to Bullet's own stepping. Untrained networks: the late rows
    show the late settings' cost, not a trained policy's episodes.
Timers wrap the measured functions for the bench only: training itself carries none.
Imports: numpy, torch and the project's files.
"""
from __future__ import annotations

import argparse
import sys
import time
from collections import defaultdict

import numpy as np
import torch


def env_bench(sizes=(64, 256), steps=100, action_std=0.5, **settings):
    """Policy steps/s, random actions, all cores, EnvConfig's defaults and settings. step_share:
    CPU time in stepSimulation / in World.step. The CPU-time rate: the wall-clock rate with the
    cores to ourselves."""
    from env_aow import NUM_ACTIONS, AowEnv, env_config
    for n in sizes:
        env = AowEnv(env_config(num_envs=n, **settings))
        gen, _ = torch.Generator().manual_seed(0), env.reset()
        act = lambda: action_std * torch.randn(n, NUM_ACTIONS, generator=gen)  # noqa: E731
        for _ in range(10):                                              # warm-up, first resets
            env.step(act())
        start, t0 = env._call("timing"), time.perf_counter()
        dones = sum(int(env.step(act())[2].sum()) for _ in range(steps))
        rate, end = n * steps / (time.perf_counter() - t0), env._call("timing")
        sim, busy, pd, read = ([stop[key] - begin[key] for stop, begin in zip(end, start)]
                               for key in ("sim_s", "busy_s", "pd_s", "read_s"))
        cpu_rate = n * steps / max(sum(busy[i] for i in worlds) for worlds in env.worlds_of_worker)
        share = lambda x: sum(x) / sum(busy)                            # noqa: E731
        print(f"robots={n} workers={env.cfg.sim.num_workers} worlds={len(env.robots_of_world)} "
              f"{settings or ''}: policy steps/s {rate:.0f} (CPU-time rate {cpu_rate:.0f}), step_share "
              f"{share(sim):.3f}, dones per robot-step {dones / (n * steps):.4f}\n  worker time: "
              f"stepSimulation {share(sim):.0%}, leg PD reads/writes {share(pd) - share(sim):.0%}, state "
              f"read {share(read):.0%}, rewards/obs/resets {1 - share(pd) - share(read):.0%}")
        env.close()
    print(f"bench: policy_steps_per_s={rate:.1f} step_share={sum(sim) / sum(busy):.3f} robots={n} "
          f"workers={env.cfg.sim.num_workers}")


# the main process's parts of an iteration, and the methods whose wall time each sums
MAIN_PARTS = {"act": ("agent", "act"), "style_reward": ("discs", "reward"), "store_B": ("discs", "store"),
              "store_R": ("agent", "store"), "env_step": ("env", "step"), "disc_update": ("discs", "update"),
              "ppo_update": ("agent", "update")}


def timed(owner, name: str, seconds: dict, part: str):
    """Wrap owner.name so that each call adds its wall seconds to seconds[part]."""
    inner = getattr(owner, name)

    def wrapper(*args, **kwargs):
        t0 = time.perf_counter()
        try:
            return inner(*args, **kwargs)
        finally:
            seconds[part] += time.perf_counter() - t0
    setattr(owner, name, wrapper)


def worker_seconds(env) -> np.ndarray:
    """(workers, 2): each worker's CPU seconds so far in stepSimulation and in the rest of World.step."""
    timing = env._call("timing")
    out = []
    for worlds in env.worlds_of_worker:
        sim = sum(timing[i]["sim_s"] for i in worlds)
        out.append((sim, sum(timing[i]["busy_s"] for i in worlds) - sim))
    return np.array(out)


def split_row(it: int, wall: float, seconds: dict, workers: np.ndarray) -> dict:
    """One iteration's split (s), and wall / Bullet's mean stepping per worker."""
    row = {"iteration": it, "wall": wall}
    for k, (bullet, python) in enumerate(workers):
        row[f"w{k}_bullet"], row[f"w{k}_python"] = bullet, python
    # the roll-out's own work: act, style reward and storage; env_step is the wait for the workers
    row.update({part: seconds[part] for part in MAIN_PARTS})
    row["updates_share"] = (seconds["disc_update"] + seconds["ppo_update"]) / wall
    row["wall_per_bullet"] = wall / max(workers[:, 0].mean(), 1e-9)
    return row


def train_split(iterations: int = 3, late: int = 1300, robots: int = None, preset: str = "paper") -> list:
    """K iterations of `preset` from 0 and K from `late`, each split (split_row). -> the rows"""
    import multiamp
    from discriminator import MultiStyleDiscriminators
    from ppo import PPO
    cfg = multiamp.build_config(preset, flags={"num_envs": robots})[0]
    env, samplers = multiamp.build_aow(cfg)
    agent = PPO(env.num_obs, env.num_actions, env.num_envs, cfg.ppo)
    discs = MultiStyleDiscriminators(list(env.STYLE_NAMES), samplers, env.phi_dim, cfg.disc)
    seconds, rows = defaultdict(float), []
    owners = {"agent": agent, "discs": discs, "env": env}
    for part, (owner, name) in MAIN_PARTS.items():
        timed(owners[owner], name, seconds, part)
    try:
        for start in (0, late):
            multiamp.apply_schedule(env, cfg, start)
            obs = env.reset()
            for it in range(start, start + iterations):
                seconds.clear()
                before, t0 = worker_seconds(env), time.perf_counter()
                obs, _ = multiamp.iteration(env, agent, discs, obs, cfg, it)
                rows.append(split_row(it + 1, time.perf_counter() - t0, seconds, worker_seconds(env) - before))
    finally:
        env.close()
    return rows


def format_split(rows: list) -> str:
    keys = list(rows[0])
    lines = ["  ".join(f"{k:>13s}" for k in keys)]
    lines += ["  ".join(f"{r[k]:13d}" if k == "iteration" else f"{r[k]:13.3f}" for k in keys) for r in rows]
    return "\n".join(lines)


# ---------------------------------------------------------------- the physics step, on the robot
def one_robot(substeps: int, **settings):
    """One walk robot in this process (num_workers 0), its world, no reset noise."""
    from env_aow import AowEnv, env_config
    env = AowEnv(env_config(num_envs=1, num_workers=0, task_weights=(1.0, 0.0, 0.0), substeps=substeps,
                            reset_joint_noise=0.0, reset_vel_noise=0.0, **settings))
    env.reset()
    return env, env.worlds[0]


def still_on_four_wheels(substeps: int) -> dict:
    """2 s of zero actions from the default pose: the base's height and its sway in the last s."""
    env, w = one_robot(substeps)
    heights = [float(w.height[0]) for _ in range(100) if env.step(torch.zeros(1, 16))]
    env.close()
    return {"height_m": float(np.mean(heights[50:])), "sway_mm": 1e3 * float(np.std(heights[50:]))}


def drop(substeps: int, height_m: float = 0.3) -> dict:
    """Zero actions after a drop from height_m above the resting pose, 1.5 s: the front wheels'
    peak normal force over every physics step (the env reads contacts once a policy step), the
    lowest base and the base at the end."""
    from env_aow import FRONT_WHEELS
    env, w = one_robot(substeps)
    p, body = w.p, w.bodies[0]
    pos, quat = p.getBasePositionAndOrientation(body)
    p.resetBasePositionAndOrientation(body, [pos[0], pos[1], pos[2] + height_m], quat)
    w._read([0])
    force, low, step = [], [], p.stepSimulation

    def step_and_read():                          # each physics step's front-wheel force (N)
        step()
        force.append(sum(c[9] for c in p.getContactPoints(bodyA=body) if c[3] in FRONT_WHEELS))
    p.stepSimulation = step_and_read
    for _ in range(75):
        env.step(torch.zeros(1, 16))
        low.append(float(w.height[0]))
    env.close()
    return {"peak_front_force_N": max(force), "lowest_base_m": min(low), "base_after_m": low[-1]}


def rolling(substeps: int, speed_m_s: float = 1.0) -> dict:
    """Wheels at speed / r, legs held, 14 s: the start's pitch sway dies within ~12 s
    (tests/test_env.py), then the base's speed over the last 2 s and its slip against omega r."""
    from env_aow import WHEEL_RADIUS, WHEEL_JOINTS
    env, w = one_robot(substeps, episode_s=20.0)
    a = torch.zeros(1, 16)
    a[0, WHEEL_JOINTS] = speed_m_s / WHEEL_RADIUS / w.cfg.control.wheel_vel_scale     # 10 rad/s at 1 m/s
    xy = [w.pos[0, :2].copy() for _ in range(700) if env.step(a)]
    env.close()
    base = float(np.linalg.norm(xy[-1] - xy[-101]) / (100 * w.dt))
    return {"base_speed_m_s": base, "slip": 1.0 - base / speed_m_s}


def physics_checks(substeps=(4, 3, 2)) -> dict:
    """Each check at each physics step: {substeps: {check: value}}"""
    out = {}
    for k in substeps:
        row = {**still_on_four_wheels(k), **drop(k), **rolling(k)}
        out[k] = row
        print(f"substeps {k} ({50 * k} Hz): " + ", ".join(f"{name} {v:.4g}" for name, v in row.items()),
              flush=True)
    return out


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["train"]:
        parser = argparse.ArgumentParser(prog="bench.py train", description=__doc__.split("\n")[0])
        parser.add_argument("--iterations", type=int, default=3, help="iterations from 0 and from --late")
        parser.add_argument("--late", type=int, default=1300, help="the late iterations' first (its schedule)")
        parser.add_argument("--robots", type=int, default=None, help="robots (the preset's: 256)")
        parser.add_argument("--preset", default="paper")
        args = parser.parse_args(argv[1:])
        torch.set_num_threads(1)                  # as multiamp.py train: the cores are the workers'
        print(format_split(train_split(args.iterations, args.late, args.robots, args.preset)))
        return 0
    if argv[:1] == ["physics"]:
        physics_checks()
        return 0
    if any(a not in ("--terrain",) and not a.isdigit() for a in argv):
        print("usage: python bench.py [robots ...] [--terrain] | python bench.py train [-h]", file=sys.stderr)
        return 2
    env_bench(tuple(int(a) for a in argv if a.isdigit()) or (64, 256),
              **({"terrain": True} if "--terrain" in argv else {}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
