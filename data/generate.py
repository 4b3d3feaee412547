"""The motion data of the three skills, made in our own simulator: `make data`.

Paper: Vollenweider et al., "Advanced Skills through Multiple Adversarial Motion Priors in
Reinforcement Learning" (arXiv:2203.14912). Sec. III names one source per prior; each one
is followed here with what this project has, so the clips fit the robot that learns from them:
  - walk (Sec. III: "another RL controller"): the walk teacher (preset walk_teacher: the walk
    task alone, no style data), driven in env_aow.py at a grid of commands that includes
    turning and recorded by its mean action at 50 Hz, one file per command, clips off their
    command left out;
  - duck (Sec. III: "trajectory optimisation, tracked by MPC"): data/duck.py, a trajectory
    optimised on a kinematic leg model, tracked in env_aow.py by a fixed-gain controller and
    recorded;
  - stand-up / sit-down (Sec. III-B: the reversed stand-up recording of a data-free policy):
    the stand-up teacher (preset standup_teacher: data-free, no reference-state init)
    recorded from rest until it has stood, refused if it falls or kneels;
    sitdown = motion_data.reverse(standup).
The teachers live in data/policies/<name>/ (TorchScript actor, policy.json): `make teachers`
trains them, `generate.py ship` copies them there from runs/ and `generate.py score` (the last
step of `make data`) evaluates them, their style rows against the clips just recorded.
Each clip also gets a strip of five frames rendered headless (data/strips/).

Shell: python data/generate.py [all|walk|duck|standup|strips|score|ship [--teacher NAME]]

Left out: uneven ground (the env's ground is a plane).
Imports: numpy, pybullet, matplotlib (PNG writing), the standard library and the project's
motion_data, env_aow (which brings torch), ppo (the teachers' policies), data/duck.py and,
lazily, evaluate (the teachers' env settings, export and score).

Dimensions: F frames, C = 57 frame columns, J = 16 joints, L = 12 leg joints.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
import motion_data as md  # noqa: E402  (the project root is on the path only from here on)
import clip_physics  # noqa: E402
import env_aow  # noqa: E402
from env_aow import WHEEL_RADIUS, duck_table, rot_matrix  # noqa: E402  (r: the env's own)
from ppo import CheckpointError, load_policy  # noqa: E402  (the teachers' policies)
sys.path.insert(0, str(ROOT / "data"))
import duck  # noqa: E402  (data/duck.py: the duck's optimisation and tracking)

DATA, STRIPS, URDF = ROOT / "data", ROOT / "data" / "strips", ROOT / "robot" / "aow.urdf"
TEACHERS = DATA / "policies"                 # walk_teacher/, standup_teacher/: policy.pt, policy.json
TEACHER_NAMES = ("walk_teacher", "standup_teacher")


@dataclass
class GenSettings:
    """How the teachers' clips are made (the duck's: duck.DuckSettings); each default names its source."""
    dt: float = 0.02
    """recording step (s): one policy step of env_aow.py (legged_gym 0.005 x 4)."""
    walk_settle_s: float = 2.5
    """s driven before recording, from rest: the start-up transient (chosen)."""
    walk_record_s: float = 4.0
    """s recorded per walk clip (chosen: a few seconds each)."""
    teacher_walk_commands: tuple = tuple((vx, yaw) for vx in (-0.8, -0.4, 0.0, 0.4, 0.8, 1.0)
                                         for yaw in (-0.8, -0.4, 0.0, 0.4, 0.8))
    """(vx m/s, yaw rad/s) recorded from the walk teacher: forward, backward and standing
    still crossed with turning both ways, inside the env's command ranges (chosen)."""
    walk_tol_vx: float = 0.1
    """m/s, largest |mean base vx - command| of a kept teacher clip (chosen: half the walk
    target's 0.2)."""
    walk_tol_yaw: float = 0.1
    """rad/s, largest |mean yaw rate - command| of a kept teacher clip (chosen, as walk_tol_vx)."""
    walk_support: int = 2
    """wheels on the ground (centre within 5 mm of one radius) in every frame of a kept walk
    clip: a gait, not a hop (chosen; the teacher's transient at vx 0.4, yaw -0.4 had none)."""
    standup_hold_s: float = 0.4
    """s the stand-up teacher must have stood on its hind wheels when the recording ends (chosen)."""
    standup_max_s: float = 10.0
    """s the stand-up teacher is given to stand (chosen)."""
    standup_hop_m: float = 0.05
    """m both hind wheels may leave the ground in a stand-up recording: a roll onto them, not a
    hop, whose reversal no sit-down can follow (README D23)."""
    standup_max_turn_deg: float = 20.0
    """degrees the stand-up's heading may change from its first frame: the sit-down, its
    reversal, starts where a robot told to sit with no yaw command can be (chosen)."""
    standup_max_yaw_rate: float = 1.0
    """rad/s about the vertical, at most, in a stand-up recording (chosen, as the turn)."""


S = GenSettings()


# =========================================================================================
# The teachers: trained policies (data/policies/<name>/policy.pt) driven in the simulator
# =========================================================================================
class RecordError(RuntimeError):
    """A teacher that is missing, falls, kneels or cannot do what a clip asks."""


def load_teacher(name: str):
    """(act: raw obs -> mean action, the teacher run's settings) of data/policies/<name>/;
    every teacher is recorded by its mean action, deterministically."""
    act, config, _ = load_policy(teacher_policy(name), env_aow.NUM_OBS, env_aow.NUM_ACTIONS)
    return act, config


def teacher_policy(name: str) -> Path:
    """data/policies/<name>/policy.pt, or a RecordError naming it."""
    path = TEACHERS / name / "policy.pt"
    if not path.is_file():
        raise RecordError(f"{path}: no such teacher; `make teachers` trains and ships it")
    return path


def teacher_env(config: dict, task: int, **overrides):
    """One robot of `task` in-process, with the teacher's own settings and nothing random:
    no reset noise, pushes or randomised dynamics, one seed."""
    import evaluate
    weights = tuple(float(i == task) for i in range(env_aow.NUM_TASKS))
    return evaluate.env_for(config, num_envs=1, num_workers=0, seed=0, task_weights=weights,
                            reset_joint_noise=0.0, reset_vel_noise=0.0, randomize_friction=False,
                            randomize_payload=False, timed_pushes=False, **overrides)


def drive(act, env, steps: int, keep_from: int = 0):
    """steps policy steps; -> frames of the states from keep_from on (F, C), per-step state
    records (dict of (steps,) arrays), the step at which the robot fell (None: it did not)."""
    obs, frames, records = env.reset(), [], {}
    for k in range(steps):
        if k >= keep_from:
            frames.append(env.frames()[0])
        obs, _, dones, extras = env.step(act(obs))
        for key in ("standing", "leg_contact"):
            records.setdefault(key, []).append(bool(extras["state"][key][0]))
        if bool(dones[0]) and not bool(extras["time_outs"][0]):
            return np.array(frames), records, k
    return np.array(frames), records, None


# =========================================================================================
# Walk: the walk teacher at each commanded velocity, recorded after the transient
# =========================================================================================
def walk_name(vx: float, yaw: float) -> str:
    return f"walk_vx{vx:+.1f}_yaw{yaw:+.1f}.json"


def record_walk_teacher(act, config, s: GenSettings = S):
    """One recording per (vx, yaw) of s.teacher_walk_commands after s.walk_settle_s of driving.
    -> kept [(Clip, (vx, yaw))], left out [((vx, yaw), why)]"""
    settle, record = int(round(s.walk_settle_s / s.dt)), int(round(s.walk_record_s / s.dt))
    kept, left_out = [], []
    for vx, yaw in s.teacher_walk_commands:
        env = teacher_env(config, env_aow.TASK_WALK, cmd_vx=(vx, vx), cmd_vy=(0.0, 0.0), cmd_yaw=(yaw, yaw),
                          episode_s=s.walk_settle_s + s.walk_record_s + 1.0)
        try:
            frames, _, fell = drive(act, env, settle + record, keep_from=settle)
        finally:
            env.close()
        if fell is not None:
            left_out.append(((vx, yaw), f"fell at {fell * s.dt:.2f} s"))
            continue
        got = (frames[:, 23].mean(), frames[:, 28].mean())             # base vx, yaw rate (base frame)
        if abs(got[0] - vx) > s.walk_tol_vx or abs(got[1] - yaw) > s.walk_tol_yaw:
            left_out.append(((vx, yaw), f"drove vx {got[0]:+.2f} m/s, yaw {got[1]:+.2f} rad/s"))
            continue
        clip = md.Clip(walk_name(vx, yaw), frames, s.dt, "Clamp")
        try:
            clip_physics.check_physics(clip)
        except md.MotionFileError as err:       # motion the robot cannot make: not data
            left_out.append(((vx, yaw), str(err)))
            continue
        down = (np.abs(wheel_heights(frames) - WHEEL_RADIUS) < 0.005).sum(1)     # (F,)
        if down.min() < s.walk_support:
            left_out.append(((vx, yaw), f"{down.min()} wheels on the ground at {np.argmin(down) * s.dt:.2f} s "
                                        f"of the recording (fewer than {s.walk_support})"))
            continue
        kept.append((clip, (vx, yaw)))
    return kept, left_out


def make_walk(s: GenSettings = S) -> list:
    """Record the walk teacher of data/policies/ and write data/walk_*.json (earlier walk files
    are removed first; clips off their command are left out and said)."""
    recorded, left_out = record_walk_teacher(*load_teacher("walk_teacher"), s)
    if not recorded:
        raise RecordError(f"walk: no command was followed within +-{s.walk_tol_vx} m/s, "
                          f"+-{s.walk_tol_yaw} rad/s: {left_out}")
    for old in DATA.glob("walk_*.json"):
        old.unlink()
    paths = []
    for clip, (vx, yaw) in recorded:
        paths.append(md.save_clip(clip, DATA / clip.name))
        f = clip.frames
        print(f"walk  vx {vx:+.1f} yaw {yaw:+.1f}: {clip.num_frames} frames, base vx "
              f"{f[:, 23].mean():+.3f} +- {f[:, 23].std():.3f} m/s, yaw rate {f[:, 28].mean():+.3f} rad/s, "
              f"height {f[:, 2].mean():.3f} m")
    for (vx, yaw), why in left_out:
        print(f"walk  vx {vx:+.1f} yaw {yaw:+.1f}: left out, {why}")
    return paths


# =========================================================================================
# Stand-up: the stand-up teacher's recording; the sit-down is its reversal
# =========================================================================================
def record_standup(act, config, s: GenSettings = S) -> md.Clip:
    """From rest on four wheels until the robot has stood on its hind wheels for
    s.standup_hold_s, one recording; RecordError if it falls, kneels (a thigh or shank on
    the ground) or does not stand within s.standup_max_s."""
    import evaluate
    steps = int(round(s.standup_max_s / s.dt))
    env = teacher_env(config, env_aow.TASK_STANDUP, walk_prefix_s=(0.0, 0.0), nav_vx=(0.0, 0.0),
                      nav_yaw=(0.0, 0.0), sit_time_s=(s.standup_max_s + 1.0,) * 2,
                      episode_s=s.standup_max_s + 2.0 + evaluate.env_config(config).tasks.sit_buffer_s)
    try:
        frames, rec, fell = drive(act, env, steps)
    finally:
        env.close()
    if fell is not None:
        raise RecordError(f"stand-up teacher: the robot fell at {fell * s.dt:.2f} s")
    standing, hold = np.array(rec["standing"]), int(round(s.standup_hold_s / s.dt))
    # the first step that ends `hold` standing steps in a row
    runs = np.convolve(standing, np.ones(hold), "valid") >= hold
    if not runs.any():
        raise RecordError(f"stand-up teacher: did not stand for {s.standup_hold_s} s within {s.standup_max_s} s")
    end = int(np.argmax(runs)) + hold                     # frames[k] is the state before step k
    if any(rec["leg_contact"][:end]):
        raise RecordError(f"stand-up teacher: a thigh or shank touched the ground at "
                          f"{rec['leg_contact'].index(True) * s.dt:.2f} s (kneeling)")
    if (lift := hind_lift(frames[:end + 1])).max() > s.standup_hop_m:
        raise RecordError(f"stand-up teacher: both hind wheels {lift.max():.3f} m off the ground at "
                          f"{np.argmax(lift) * s.dt:.2f} s, above {s.standup_hop_m} m (a hop)")
    clip = md.Clip("standup.json", frames[:end + 1], s.dt, "Clamp")
    check_heading(clip, s)
    try:
        return clip_physics.check_physics(clip)
    except md.MotionFileError as err:
        raise RecordError(f"stand-up teacher: {err}") from None


def check_heading(clip: md.Clip, s: GenSettings = S):
    """RecordError if the stand-up turns by more than s.standup_max_turn_deg from its first
    frame or yaws faster than s.standup_max_yaw_rate (the heading of the base's lateral axis,
    which the pitch onto the hind wheels leaves as it is)."""
    turn, yaw_rate = clip_physics.heading_and_yaw_rate(clip.frames)
    turn = np.degrees(turn - turn[0])
    if abs(turn[k := int(np.argmax(np.abs(turn)))]) > s.standup_max_turn_deg:
        raise RecordError(f"stand-up teacher: {clip.name}, frame {k}: the heading turned {turn[k]:+.0f} "
                          f"degrees, more than {s.standup_max_turn_deg:g}")
    if abs(yaw_rate[k := int(np.argmax(np.abs(yaw_rate)))]) > s.standup_max_yaw_rate:
        raise RecordError(f"stand-up teacher: {clip.name}, frame {k}: yaw rate {yaw_rate[k]:+.2f} rad/s, "
                          f"beyond +-{s.standup_max_yaw_rate:g}")


def wheel_heights(f: np.ndarray) -> np.ndarray:
    """World heights of the four wheel centres (LF, RF, LH, RH) of frames on the plane. (F, 4)"""
    return f[:, 2:3] + np.einsum("fij,fkj->fki", rot_matrix(f[:, 3:7]), f[:, 45:57].reshape(-1, 4, 3))[..., 2]


def hind_lift(f: np.ndarray) -> np.ndarray:
    """The lower hind wheel's gap to the plane per frame (m), as env_aow's hop check. (F,)"""
    return wheel_heights(f)[:, 2:].min(1) - WHEEL_RADIUS


def make_standup(s: GenSettings = S):
    """data/standup.json, recorded from the stand-up teacher, and data/sitdown.json =
    motion_data.reverse(standup)."""
    clip = record_standup(*load_teacher("standup_teacher"), s)
    md.save_clip(clip, DATA / "standup.json")
    sit = md.reverse(md.load_clip(DATA / "standup.json"))
    sit.name = "sitdown.json"
    md.save_clip(sit, DATA / "sitdown.json")
    f = clip.frames
    print(f"standup (the stand-up teacher): {clip.num_frames} frames, base height {f[0, 2]:.3f} -> "
          f"{f[-1, 2]:.3f} m, lowest front wheel centre {wheel_heights(f)[:, :2].min():.3f} m, hind wheels "
          f"at most {hind_lift(f).max():.3f} m off the ground; sitdown = its reversal")


# =========================================================================================
# Strips: five frames of each clip, rendered headless, side by side (data/strips/*.png)
# =========================================================================================
def place(cid, body, frame):
    """Put a pybullet robot into a frame's pose (root pose and the 16 joints)."""
    import pybullet as pb
    sl = md.FRAME_SLICES
    pb.resetBasePositionAndOrientation(body, frame[sl["root_pos"]].tolist(), frame[sl["root_quat"]].tolist(),
                                       physicsClientId=cid)
    for j, v in enumerate(frame[sl["joint_pos"]]):
        pb.resetJointState(body, j, float(v), physicsClientId=cid)


def render_strip(clip: md.Clip, path: Path, table: bool, n: int = 5, width: int = 200, height: int = 150):
    """n frames evenly spread over the clip, seen from the robot's left, one PNG."""
    import pybullet as pb
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    cid = pb.connect(pb.DIRECT)
    try:
        pb.createMultiBody(0, pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=cid), physicsClientId=cid)
        body = pb.loadURDF(str(URDF), physicsClientId=cid)
        if table:             # the env's duck table (EnvConfig defaults) duck.S.table_dist ahead
            size, clearance = env_aow.Tasks().table_size, env_aow.Tasks().table_clearance
            duck_table(cid, size, [duck.S.table_dist + size[0] / 2, 0.0, clearance + size[2] / 2],
                       rgba=[0.6, 0.5, 0.4, 1])
        images = []
        for k in np.linspace(0, clip.num_frames - 1, n).round().astype(int):
            f = clip.frames[k]
            place(cid, body, f)
            target = [f[0], f[1], 0.55]
            view = pb.computeViewMatrixFromYawPitchRoll(target, 2.7, 0.0, -8.0, 0.0, 2, physicsClientId=cid)
            proj = pb.computeProjectionMatrixFOV(50, width / height, 0.05, 20, physicsClientId=cid)
            img = pb.getCameraImage(width, height, view, proj, renderer=pb.ER_TINY_RENDERER, physicsClientId=cid)[2]
            images.append(np.asarray(img, dtype=np.uint8).reshape(height, width, 4)[..., :3])
            images.append(np.full((height, 2, 3), 255, np.uint8))           # a white seam
    finally:
        pb.disconnect(cid)
    path.parent.mkdir(parents=True, exist_ok=True)
    plt.imsave(path, np.concatenate(images[:-1], 1))
    return path


def make_strips():
    for stale in STRIPS.glob("*.png"):           # a clip no longer recorded takes its strip along
        if not (DATA / f"{stale.stem}.json").is_file():
            stale.unlink()
    for path in sorted(DATA.glob("*.json")):
        out = render_strip(md.load_clip(path), STRIPS / (path.stem + ".png"), table=path.stem == "duck")
        print(f"strip {out.relative_to(ROOT)}: {out.stat().st_size // 1024} KB")


# =========================================================================================
# Shell
# =========================================================================================
def ship_teachers(runs: Path = ROOT / "runs", names=TEACHER_NAMES):
    """runs/<teacher>/checkpoint.pt -> data/policies/<teacher>/: policy.pt, policy.json. The
    training-end eval.json stays in runs/: its style row is scored against the clips of before
    `make data` records new ones from this teacher, so score_teachers writes the shipped one."""
    import evaluate
    for name in names:
        checkpoint = runs / name / "checkpoint.pt"
        if not checkpoint.is_file():
            raise RecordError(f"{checkpoint}: train it first (`make teachers`)")
        out = evaluate.export_policy(checkpoint, TEACHERS / name).parent
        stale = out / "eval.json"
        if stale.is_file():                  # the previous teacher's table: not this policy's
            stale.unlink()
            print(f"teacher {name}: removed {os.path.relpath(stale)} (the previous teacher's); "
                  f"`generate.py score` writes this one's")
        print(f"teacher {name}: {os.path.relpath(out)}")


def score_teachers(names=TEACHER_NAMES, robots: int = 32):
    """data/policies/<teacher>/eval.json: each teacher evaluated as the students are, its style
    row against the clips now in data/ (the floor of the style score, EXPERIMENTS teacher-floor)."""
    import evaluate
    for name in names:
        policy = teacher_policy(name)
        # named relative to where it is run from (the repository root under make), so the
        # committed table carries no machine's path
        table = evaluate.evaluate(Path(os.path.relpath(policy)), episodes=robots, out_dir=policy.parent)
        rows = ", ".join(f"{k} {v['nn_distance']:.3f} (AUC {v['auc']:.3f})" for k, v in table["style"].items())
        print(f"teacher {name}: {os.path.relpath(policy.parent / 'eval.json')}, style {rows}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="data/generate.py", description=__doc__.split("\n")[0])
    parser.add_argument("what", nargs="?", default="all",
                        choices=("all", "walk", "duck", "standup", "strips", "score", "ship"),
                        help="ship: copy the trained teachers of runs/ into data/policies/; "
                             "score: their eval.json against the clips in data/ (all ends with it)")
    parser.add_argument("--teacher", action="append", choices=TEACHER_NAMES,
                        help="ship or score only this teacher (repeatable; default: both)")
    args = parser.parse_args(argv)
    if args.teacher and args.what not in ("ship", "score"):
        parser.error("--teacher goes with ship or score only")
    t0 = time.perf_counter()
    try:
        if args.what == "ship":
            ship_teachers(names=args.teacher or TEACHER_NAMES)
        if args.what in ("all", "walk"):
            make_walk()
        if args.what in ("all", "duck"):
            duck.make_duck()
        if args.what in ("all", "standup"):
            make_standup()
        if args.what in ("all", "strips"):
            make_strips()
        if args.what in ("all", "score"):
            score_teachers(names=args.teacher or TEACHER_NAMES)
    except (RecordError, CheckpointError) as err:
        print(f"generate: {err}", file=sys.stderr)
        return 2
    print(f"done in {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
