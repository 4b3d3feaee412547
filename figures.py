"""Learning curves from runs' metrics.csv: a run's curves.png, and the paper's Fig. 6; the
drawing of Fig. 5's view (its frames come from viewer.py sit_strip).

Paper: Vollenweider et al., arXiv:2203.14912, Sec. III and Fig. 6: the stand-up reward
r_stand, the two-wheel angular-velocity tracking reward and the maximum stand duration over
training, for the stand-up alone (model 1), walk and stand-up (model 4) and all three tasks
(model 6); "the multi-task policies take about 300 epochs longer" to reach the maximum task
rewards. Each reward is normalised by the robots receiving it (multiamp.RolloutStats logs
rew/<term> so), so that a task with fewer robots is not diluted.

`python evaluate.py fig6 RUN... --out FILE.png` draws it: one line per preset, the mean over
its runs (seeds), a band from the lowest to the highest; and prints, per run, the first
iteration at which r_stand reaches 90 % of its final value (reach_iteration).
Its own file because evaluate.py scores policies; this reads what training logged.
Imports: numpy, matplotlib and PIL (inside the drawing functions), the standard library, aow_config.
"""
from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from aow_config import REWARD_TERMS

# a run's curves.png: one panel per group of metrics.csv columns
PLOTS = (("train/reward", "train/task_reward", "train/style_reward"),
         ("episode/stand_duration_s", "episode/length_s"), ("disc/walk/d_data", "disc/walk/d_policy",
         "disc/duck/d_data", "disc/duck/d_policy", "disc/sit/d_data", "disc/sit/d_policy"),
         ("rew/lin_vel", "rew/ang_vel", "rew/duck", "rew/alpha", "rew/track_lin", "rew/sit_down"))
# Fig. 6's panels: name -> the metrics.csv columns summed. r_stand: Table II's stand-up terms
# (REWARD_TERMS' "standing_up" rows); the maximum stand duration over the iteration's episodes
STAND_TERMS = tuple(f"rew/{name}" for name, row in REWARD_TERMS.items() if row[1] == "standing_up")
FIG6 = {"r_stand": STAND_TERMS, "r_stand track ang vel": ("rew/track_ang",),
        "max stand duration (s)": ("episode/stand_duration_max_s",)}


def fig5(rows: list, times: tuple, out: Path) -> Path:
    """Fig. 5's view -> out (PNG): a row of frames per policy, rows = [(label, frames, path,
    rate)]: frame k at times[k] s after the sit command, path (n, 2) the base's pixels from
    the command on at rate steps per s, drawn in red up to each frame's time."""
    from PIL import Image, ImageDraw
    strips = []
    for label, frames, path, rate in rows:
        drawn = []
        for t, frame in zip(times, frames):
            image = Image.fromarray(frame)
            draw = ImageDraw.Draw(image)
            upto = [tuple(map(float, p)) for p in path[: round(t * rate) + 1]]
            if len(upto) > 1:
                draw.line(upto, fill=RED, width=2)
            x, y = upto[-1]
            draw.ellipse([x - 3, y - 3, x + 3, y + 3], fill=RED)
            draw.text((4, 4), f"{label}, +{t:.1f} s", fill=(0, 0, 0))
            drawn.append(np.asarray(image))
        strips.append(np.concatenate(drawn, axis=1))
    Image.fromarray(np.concatenate(strips, axis=0)).save(out)
    return Path(out)


RED = (220, 30, 30)


class FigureError(ValueError):
    """A run folder without the metrics a figure needs."""


def read_metrics(run_dir: Path) -> list:
    path = Path(run_dir) / "metrics.csv"
    if not path.is_file():
        raise FigureError(f"{path} not found")
    with open(path) as f:
        return list(csv.DictReader(f))


def curve_points(rows: list, *keys: str) -> np.ndarray:
    """(iteration, sum of keys) of every metrics.csv row that logged each key. -> (n, 2)"""
    return np.array([(float(r["iteration"]), sum(float(r[k]) for k in keys)) for r in rows
                     if all(r.get(k) for k in keys)]).reshape(-1, 2)


def plot_curves(run_dir: Path) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    rows = read_metrics(run_dir)
    fig, axes = plt.subplots(1, len(PLOTS), figsize=(5 * len(PLOTS), 3.5))
    for ax, keys in zip(axes, PLOTS):
        for key in keys:
            pts = curve_points(rows, key)
            if len(pts):
                ax.plot(pts[:, 0], pts[:, 1], label=key)
        ax.set_xlabel("iteration")
        if ax.lines:                                   # a data-free run logs no disc/* columns
            ax.legend(fontsize=7)
        else:
            ax.set_title("not logged by this run", fontsize=7)
    fig.tight_layout()
    out = Path(run_dir) / "curves.png"
    fig.savefig(out, dpi=80)
    plt.close(fig)
    return out


def reach_iteration(curve: np.ndarray, share: float = 0.9, last: int = 100, smooth: int = 10) -> int:
    """The first iteration at which a reward curve (iteration, value) reaches share of its final
    value, the mean of its last `last` iterations: the "about 300 epochs" of Sec. III. The
    curve is first averaged over `smooth` iterations back, so one lucky iteration does not count."""
    if len(curve) < last:
        raise FigureError(f"a curve of {len(curve)} iterations: reach_iteration needs {last} at least")
    final = curve[-last:, 1].mean()
    n = len(curve)                     # the first smooth - 1 iterations: the mean of what there is
    trailing = np.convolve(curve[:, 1], np.ones(smooth))[:n] / np.minimum(np.arange(1, n + 1), smooth)
    return int(curve[np.argmax(trailing >= share * final), 0])


def run_label(run_dir: Path) -> tuple:
    """(preset, seed) of a run, from its config.json."""
    path = Path(run_dir) / "config.json"
    if not path.is_file():
        raise FigureError(f"{path} not found: fig6 groups runs by their preset")
    config = json.loads(path.read_text())
    return config["preset"], config["seed"]


def fig6(run_dirs: list, out: Path) -> str:
    """Fig. 6 of the runs -> out (PNG); -> the reach table as text."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    groups, lines = {}, ["run                  preset         seed  r_stand reaches 90 % of its final at"]
    for run in map(Path, run_dirs):
        preset, seed = run_label(run)
        rows = read_metrics(run)
        curves = {name: curve_points(rows, *keys) for name, keys in FIG6.items()}
        if not len(curves["r_stand"]):
            raise FigureError(f"{run}: no stand-up reward logged (a run without the stand-up task?)")
        groups.setdefault(preset, []).append(curves)
        lines.append(f"{run.name:20s} {preset:14s} {seed:4d}  {reach_iteration(curves['r_stand'])}")
    fig, axes = plt.subplots(1, len(FIG6), figsize=(5 * len(FIG6), 3.5))
    for preset, runs in groups.items():
        for ax, name in zip(axes, FIG6):
            band(ax, [c[name] for c in runs if len(c[name])], f"{preset} ({len(runs)})")
    for ax, name in zip(axes, FIG6):
        ax.set(xlabel="iteration", title=name)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out, dpi=80)
    plt.close(fig)
    return "\n".join(lines + [f"wrote {out}"])


# the README's seeds table: a row per metric of eval.json -> (its keys, the better side, its
# target or None, x 100 for a rate); the 8 skill targets are the rows with a target but D's
SEEDS_ROWS = {
    "walk: velocity error m/s (< 0.2)": (("walk", "lin_vel_error_m_s"), "low", 0.2, 1),
    "walk: yaw-rate error rad/s (< 0.25)": (("walk", "ang_vel_error_rad_s"), "low", 0.25, 1),
    "walk: robots that fell % (none)": (("walk", "fall_rate"), "low", 0.0, 100),
    "duck % (>= 90)": (("duck", "success_rate"), "high", 0.9, 100),
    "walk -> duck % (>= 90)": (("switch_walk_to_duck", "success_rate"), "high", 0.9, 100),
    "stand-up % (>= 90)": (("standup", "success_rate"), "high", 0.9, 100),
    "walk -> stand % (>= 90)": (("switch_walk_to_stand", "success_rate"), "high", 0.9, 100),
    "sit-down % (>= 90)": (("sitdown", "success_rate"), "high", 0.9, 100),
    "sit-down touchdown m/s": (("sitdown", "peak_vertical_speed_m_s"), "low", None, 1),
    "sit-down front-wheel force N": (("sitdown", "peak_front_wheel_force_N"), "low", None, 1),
    "sit-down knee torque Nm": (("sitdown", "peak_knee_torque_Nm"), "low", None, 1),
    "sit-down hind knees first %": (("sitdown", "knee_first_rate"), "high", None, 100),
    "sit-down ended by the joint limits %": (("sitdown", "ended_by_joint_limit"), "low", None, 100),
    **{f"D accuracy, last 500, {s} (<= 0.9)": (("disc_accuracy", s), "low", 0.9, 1) for s in ("walk", "duck", "sit")},
    **{f"style distance, {s}": (("style", s, "nn_distance"), "low", None, 1) for s in ("walk", "duck", "sit")},
    **{f"{push} pushes: {skill} %": (("robustness", f"{push}_pushes", skill), "high", None, 100)
       for push in ("random", "timed") for skill in ("standup", "sitdown")},
}


def number(x: float) -> str:
    """3 significant digits, whole numbers from 1000 on (no exponent)."""
    return f"{x:.0f}" if abs(x) >= 1000 else f"{x:.3g}"


def seeds_table(evals: dict) -> str:
    """A markdown table of eval.json tables {column name: table}: a column per run, then the
    mean and the worst; * marks a missed target. Rows no run has are left out."""
    def value(table, keys):
        for key in keys:
            table = table.get(key) if isinstance(table, dict) else None
        return None if table is None or (isinstance(table, float) and np.isnan(table)) else float(table)
    lines = ["| metric (target) | " + " | ".join(evals) + " | mean | worst |",
             "| --- |" + " --- |" * (len(evals) + 2)]
    met = np.zeros(len(evals), int)
    for label, (keys, better, target, scale) in SEEDS_ROWS.items():
        values = [value(table, keys) for table in evals.values()]
        have = [v for v in values if v is not None]
        if not have:
            continue
        ok = lambda v: target is None or (v <= target if better == "low" else v >= target)   # noqa: E731
        cell = lambda v: "" if v is None else number(v * scale) + ("" if ok(v) else "*")     # noqa: E731
        if target is not None and not label.startswith("D "):
            met += [v is not None and ok(v) for v in values]
        worst = max(have) if better == "low" else min(have)
        lines.append(f"| {label} | " + " | ".join(map(cell, values)) + f" | {number(np.mean(have) * scale)} | {cell(worst)} |")
    lines.append("| skill targets met | " + " | ".join(f"{m} of 8" for m in met) + f" | {met.mean():.3g} | {met.min()} of 8 |")
    return "\n".join(lines)


def band(ax, curves: list, label: str) -> None:
    """The mean of curves over their common iterations, between their lowest and highest."""
    if not curves:
        return
    n = min(len(c) for c in curves)
    values = np.stack([c[:n, 1] for c in curves])                       # (runs, n)
    x = curves[0][:n, 0]
    line, = ax.plot(x, values.mean(0), label=label)
    ax.fill_between(x, values.min(0), values.max(0), color=line.get_color(), alpha=0.25)
