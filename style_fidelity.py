"""Style fidelity: does a trained policy move like its motion data?

Paper: Vollenweider et al., arXiv:2203.14912. Sec. II: each style's discriminator D^i tells
the policy's transitions (phi(s), phi(s')) from those of its motion data M^i (Eq. 1) and
rewards the policy for passing as data (Eq. 2). A discriminator trained beside the policy
cannot also measure it, so this file scores a finished policy afresh: a classifier two-sample
test (Lopez-Paz and Oquab 2017, "Revisiting Classifier Two-Sample Tests") on the same
transitions, a new MLP trained to tell policy from data on half of each sample, its ROC AUC on
the other halves (0.5: indistinguishable, 1: apart); beside it the mean distance of a policy
transition to its nearest data transition, its 95 % interval over robots, and the columns
whose means differ most. Each style is scored against motion_data.STYLE_CLIPS, the `paper`
preset's clips, whatever the run trained with, so a data-free twin meets the same data.
evaluate.py calls score() for every style with data after the skills table's episodes.

Left out: a p-value (the AUC and the distance are what the README's targets compare).
Imports: numpy, torch, motion_data.
Dimensions: n transitions, D = 2 P columns (P = 50 phi dims), T steps, N robots,
R robots scored, B bootstrap draws.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import torch

import motion_data as md

ROOT = Path(__file__).resolve().parent


# the smallest difference the score may see, per phi column group (chosen: about a sensor's
# resolution); both samples get N(0, floor^2) noise, so a data column that is nearly constant
# (the legs of the walk clips: 0.016 rad/s) cannot make every policy separable by its jitter
PHI_FLOORS = {"lin_vel_b": 0.05, "ang_vel_b": 0.1, "height": 0.01, "gravity_b": 0.02, "leg_pos": 0.05,
              "joint_vel": 0.5, "wheel_pos_b": 0.01}
STYLE_SAMPLES = 4000                    # transitions per side at most (evenly thinned)


def phi_names() -> list:
    """Names of the 2 P columns of a transition (phi(s), phi(s'))."""
    legs = [md.JOINT_NAMES[j] for j in md.LEG_JOINTS]
    one = ([f"base v{a}" for a in "xyz"] + [f"base w{a}" for a in "xyz"] + ["height"]
           + [f"gravity {a}" for a in "xyz"] + [f"{j} q" for j in legs] + [f"{j} qd" for j in md.JOINT_NAMES]
           + [f"{w} wheel {a}" for w in md.LEGS for a in "xyz"])
    return one + [f"next {n}" for n in one]


def auc(scores_pos: np.ndarray, scores_neg: np.ndarray) -> float:
    """ROC AUC = P(a positive scores above a negative), ties counted half (Mann-Whitney U)."""
    both = np.concatenate([scores_pos, scores_neg])
    values, inverse, counts = np.unique(both, return_inverse=True, return_counts=True)
    ranks = (np.cumsum(counts) - (counts - 1) / 2.0)[inverse]           # tied values share a rank
    u = ranks[: len(scores_pos)].sum() - len(scores_pos) * (len(scores_pos) + 1) / 2.0
    return float(u / (len(scores_pos) * len(scores_neg)))


def two_sample_score(x_policy: np.ndarray, x_data: np.ndarray, floors: np.ndarray, seed: int = 0,
                     steps: int = 300, robots: np.ndarray = None) -> dict:
    """x_*: (n, D) transitions, floors: (D,). A fresh MLP classifier's ROC AUC (0.5:
    indistinguishable, 1: apart); the mean distance of a policy transition to its nearest data
    transition, RMS over columns in units of max(pooled std, floor); and the columns whose
    means differ most in those units. robots (n,): which robot made each policy transition;
    adds that distance per robot and its 95 % interval over robots resampled (nn_ci)."""
    rng = np.random.default_rng(seed)
    n = min(len(x_policy), len(x_data), STYLE_SAMPLES)
    kept = np.linspace(0, len(x_policy) - 1, n).astype(int)
    x_p = x_policy[kept]
    x_d = x_data[np.linspace(0, len(x_data) - 1, n).astype(int)]
    scale = np.maximum(np.concatenate([x_p, x_d]).std(0), floors)                    # (D,)
    z_p, z_d = x_p / scale, x_d / scale
    noisy = [torch.as_tensor((z + rng.normal(size=z.shape) * floors / scale).astype(np.float32))
             for z in (z_p, z_d)]
    score = classifier_auc(*noisy, rng, seed, steps)
    zp, zd = torch.as_tensor(z_p), torch.as_tensor(z_d)
    nearest = torch.cat([torch.cdist(chunk, zd).min(1).values for chunk in zp.split(1024)])   # (n,)
    gap = np.abs(z_p.mean(0) - z_d.mean(0))                                          # (D,)
    names = phi_names()
    out = {"auc": score, "nn_distance": float(nearest.mean() / math.sqrt(z_p.shape[1])), "transitions": int(n),
           "largest_gaps": [[names[i], round(float(gap[i]), 3)] for i in np.argsort(-gap)[:3]]}
    if robots is not None:
        ids, which, counts = np.unique(robots[kept], return_inverse=True, return_counts=True)
        per = np.bincount(which, nearest.numpy() / math.sqrt(z_p.shape[1])) / counts
        out["nn_by_robot"] = [[int(r), float(m), int(c)] for r, m, c in zip(ids, per, counts)]
        out["nn_ci"] = list(nn_interval(out["nn_by_robot"]))
    return out


def classifier_auc(policy: torch.Tensor, data: torch.Tensor, rng, seed: int, steps: int) -> float:
    """An MLP trained for `steps` Adam steps to tell policy (n, D) from data (n, D) on a random
    half of each, its ROC AUC on the other halves."""
    n, gen = len(policy), torch.Generator().manual_seed(seed)
    halves = [rng.permutation(n) for _ in range(2)]
    train = [z[h[: n // 2]] for z, h in zip((policy, data), halves)]
    test = [z[h[n // 2:]] for z, h in zip((policy, data), halves)]
    mean = torch.cat(train).mean(0)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        net = torch.nn.Sequential(torch.nn.Linear(policy.shape[1], 64), torch.nn.ReLU(),
                                  torch.nn.Linear(64, 64), torch.nn.ReLU(), torch.nn.Linear(64, 1))
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    x_train, y_train = torch.cat(train) - mean, torch.cat([torch.ones(len(train[0])), torch.zeros(len(train[1]))])
    for _ in range(steps):
        idx = torch.randint(len(x_train), (256,), generator=gen)
        loss = torch.nn.functional.binary_cross_entropy_with_logits(net(x_train[idx]).squeeze(-1), y_train[idx])
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        return auc(net(test[0] - mean).squeeze(-1).numpy(), net(test[1] - mean).squeeze(-1).numpy())


def nn_interval(by_robot: list, resamples: int = 2000, seed: int = 0) -> tuple:
    """95 % percentile-bootstrap interval over robots of the nn_distance: `resamples` draws of
    as many robots, with replacement, from by_robot [[robot, mean distance, transitions], ...],
    each drawn robot counting by its transitions."""
    _, m, c = np.asarray(by_robot, dtype=float).T                                  # (R,) each
    draws = np.random.default_rng(seed).multinomial(len(m), np.full(len(m), 1.0 / len(m)), size=resamples)  # (B, R)
    return tuple(float(v) for v in np.percentile((draws @ (m * c)) / (draws @ c), [2.5, 97.5]))


def style_transitions(records: dict, alive: np.ndarray, style: int) -> np.ndarray:
    """The policy's transitions (phi(s), phi(s')) while its selector was `style`. (n, 2 P)"""
    mask = alive & (records["style"] == style)                                      # (T, N)
    return np.concatenate([records["phi"][mask], records["phi_next"][mask]], 1)


def style_robots(records: dict, alive: np.ndarray, style: int) -> np.ndarray:
    """The robot of each of style_transitions' rows. (n,)"""
    return np.nonzero(alive & (records["style"] == style))[1]


def data_transitions(style: str, dt: float) -> np.ndarray:
    """Every transition of a style's clips on the motion grid (motion_data.MotionSampler). (M, 2 P)"""
    paths = sorted(p for pattern in md.STYLE_CLIPS[style] for p in ROOT.glob(pattern))
    sampler = md.MotionSampler([md.load_clip(p) for p in paths], dt=dt)
    return np.concatenate([sampler.phi_s.numpy(), sampler.phi_s2.numpy()], 1)


def phi_floors() -> np.ndarray:
    """PHI_FLOORS as one floor per transition column. (2 P,)"""
    one = np.zeros(md.PHI_DIM)
    for group, sl in md.PHI_SLICES.items():
        one[sl] = PHI_FLOORS[group]
    return np.concatenate([one, one])


def score(name: str, style: int, records: dict, alive: np.ndarray, dt: float) -> dict:
    """two_sample_score of a policy's transitions while its selector was `style` against
    md.STYLE_CLIPS[name]. records: "style" (T, N), "phi" and "phi_next" (T, N, P) per step;
    alive (T, N): the steps that count; dt: the policy step (s)."""
    x_policy = style_transitions(records, alive, style)
    if len(x_policy) < 2:
        return {"auc": float("nan"), "nn_distance": float("nan"), "transitions": len(x_policy)}
    return two_sample_score(x_policy, data_transitions(name, dt), phi_floors(),
                            robots=style_robots(records, alive, style))
