"""Motion data for Multi-AMP: the style descriptor phi(s), motion clip files, resampling,
time reversal and the sampler of motion transitions M^i.

Paper: Vollenweider et al., "Advanced Skills through Multiple Adversarial Motion Priors
in Reinforcement Learning" (arXiv:2203.14912).
  - Sec. II-A: each discriminator D^i sees pairs (phi(s), phi(s')) from its motion data M^i.
  - Sec. III:  phi(s) = (xdot_base, x_z, e_base, q, qdot, x_ee,base) in R^50.
  - Sec. III-B: the sit-down prior is the stand-up recording played backwards.

phi is defined ONCE, here. The environment (env_aow.py) imports `phi` from this file, so
motion data and simulated robots are described by the very same function.

What else lives here, top to bottom:
  - the motion file (JSON, the public quadruped convention: LoopMode, FrameDuration,
    MotionWeight, Frames) and its validation: `load_clip`, `save_clip`, `check_clip`;
    nothing is ever silently repaired. data/README.md documents the format;
  - interpolation in time (linear, slerp for the quaternion): `frame_at`, `resample`;
  - time reversal with consistent velocities, and the velocities implied by the positions:
    `reverse`, `finite_difference_velocities`;
  - `MotionSampler`: K transitions (phi(s), phi(s')) of one style, s' one policy step later;
  - a shell entry point: `python motion_data.py check FILE...`, `... reverse IN OUT`.

Left out on purpose: retargeting. The public 19-column files (root pose and 12 leg angles
of another quadruped) are read and validated as pose-only clips, but phi and the sampler
refuse them: they carry no velocities and no wheels, and their legs come in another order.
Also left out: the public loaders' cycle offsets (EnableCycleOffsetPosition/Rotation):
phi sees neither the horizontal position nor the heading, so a looping clip needs none.

Imports: numpy and the standard library; torch only inside MotionSampler, which hands the
batches to the trainer (imported there, so the shell commands start quickly).

Dimensions used in shape comments:
  F  frames of a clip            P = 50 phi columns
  J = 16 joints (12 leg + 4 wheel)   C = 57 frame columns (see FRAME_* below)
  K  transitions drawn at once   M  precomputed start times of a sampler (all clips)
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

# ---------------------------------------------------------------------------------------
# Joint order, used everywhere in the project (robot/README.md repeats it):
# per leg LF, RF, LH, RH: HAA, HFE, KFE, WHEEL  ->  joint j of leg l has index 4 l + j.
# ---------------------------------------------------------------------------------------
LEGS = ("LF", "RF", "LH", "RH")
JOINT_NAMES = tuple(f"{leg}_{j}" for leg in LEGS for j in ("HAA", "HFE", "KFE", "WHEEL"))
NUM_JOINTS = 16
LEG_JOINTS = np.array([0, 1, 2, 4, 5, 6, 8, 9, 10, 12, 13, 14])   # the 12 non-wheel joints
WHEEL_JOINTS = np.array([3, 7, 11, 15])

# ---------------------------------------------------------------------------------------
# phi(s): 50 numbers, in the order of the paper's formula (xdot_base, x_z, e_base, q, qdot,
# x_ee,base). "base frame" means expressed in the trunk's body axes (x forward, z up).
#   cols  0- 2  base linear velocity, base frame                      (m/s)
#   cols  3- 5  base angular velocity, base frame                     (rad/s)
#   col   6     base height above the ground under it                 (m)
#   cols  7- 9  gravity direction in the base frame, unit vector       (upright: 0, 0, -1)
#   cols 10-21  the 12 leg joint positions, joint order without wheels (rad)
#   cols 22-37  all 16 joint velocities, joint order                   (rad/s)
#   cols 38-49  the 4 wheel centres in the base frame, LF RF LH RH xyz (m)
# ---------------------------------------------------------------------------------------
PHI_DIM = 50
PHI_SLICES = {
    "lin_vel_b": slice(0, 3), "ang_vel_b": slice(3, 6), "height": slice(6, 7),
    "gravity_b": slice(7, 10), "leg_pos": slice(10, 22), "joint_vel": slice(22, 38),
    "wheel_pos_b": slice(38, 50),
}

# ---------------------------------------------------------------------------------------
# A motion-clip frame: 57 numbers (data/README.md documents the same table).
#   cols  0- 2  root (base) position, world frame                     (m)
#   cols  3- 6  root orientation quaternion x, y, z, w (world from base)
#   cols  7-22  all 16 joint positions, joint order (wheel angles too) (rad)
#   cols 23-25  base linear velocity, base frame                      (m/s)
#   cols 26-28  base angular velocity, base frame                     (rad/s)
#   cols 29-44  all 16 joint velocities, joint order                  (rad/s)
#   cols 45-56  the 4 wheel centres in the base frame, LF RF LH RH xyz (m)
# ---------------------------------------------------------------------------------------
FRAME_DIM = 57
FRAME_SLICES = {
    "root_pos": slice(0, 3), "root_quat": slice(3, 7), "joint_pos": slice(7, 23),
    "lin_vel_b": slice(23, 26), "ang_vel_b": slice(26, 29), "joint_vel": slice(29, 45),
    "wheel_pos_b": slice(45, 57),
}


def quat_rotate_inverse(quat_xyzw: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate world vectors v into the frame of quat (world-from-body): R(q)^T v.

    quat (..., 4) xyzw, v (..., 3) -> (..., 3)
    """
    q_vec, q_w = quat_xyzw[..., :3], quat_xyzw[..., 3:4]
    # R^T v = v (2 w^2 - 1) - 2 w (q_vec x v) + 2 q_vec (q_vec . v)
    a = v * (2.0 * q_w**2 - 1.0)
    qx, qy, qz, vx, vy, vz = q_vec[..., 0], q_vec[..., 1], q_vec[..., 2], v[..., 0], v[..., 1], v[..., 2]
    b = np.stack([qy * vz - qz * vy, qz * vx - qx * vz, qx * vy - qy * vx], -1) * (2.0 * q_w)  # q x v
    c = q_vec * (2.0 * np.sum(q_vec * v, axis=-1, keepdims=True))
    return a - b + c


def phi(base_height: np.ndarray, base_quat: np.ndarray, lin_vel_b: np.ndarray,
        ang_vel_b: np.ndarray, joint_pos: np.ndarray, joint_vel: np.ndarray,
        wheel_pos_b: np.ndarray) -> np.ndarray:
    """The style descriptor phi(s) of Sec. III, for a batch of robot states.

    base_height (...,) m above the ground; base_quat (..., 4) xyzw world-from-base;
    lin_vel_b, ang_vel_b (..., 3) in the base frame; joint_pos, joint_vel (..., 16) in
    the joint order; wheel_pos_b (..., 12) wheel centres in the base frame.
    Returns (..., 50), columns as in PHI_SLICES.
    """
    # e_base = R(q)^T (0, 0, -1): the direction of gravity seen from the trunk
    down = np.broadcast_to(np.array([0.0, 0.0, -1.0]), base_quat.shape[:-1] + (3,))
    gravity_b = quat_rotate_inverse(base_quat, down)
    return np.concatenate([
        lin_vel_b, ang_vel_b, np.asarray(base_height)[..., None], gravity_b,
        joint_pos[..., LEG_JOINTS], joint_vel, wheel_pos_b,
    ], axis=-1).astype(np.float32)


def phi_of_frames(frames: np.ndarray, ground_height: float = 0.0) -> np.ndarray:
    """phi of every frame of a clip on flat ground at ground_height. (F, 57) -> (F, 50)"""
    frames = np.asarray(frames)
    if frames.ndim != 2 or frames.shape[1] != FRAME_DIM:
        # without this, a 19-column pose-only table would slice into empty velocity columns
        raise ValueError(pose_only_message("frames") if frames.shape[-1] == PUBLIC_DIM else
                         f"phi_of_frames expects (F, {FRAME_DIM}) frames, got {frames.shape}")
    s = FRAME_SLICES
    return phi(frames[:, 2] - ground_height, frames[:, s["root_quat"]],
               frames[:, s["lin_vel_b"]], frames[:, s["ang_vel_b"]],
               frames[:, s["joint_pos"]], frames[:, s["joint_vel"]],
               frames[:, s["wheel_pos_b"]])


# ---------------------------------------------------------------------------------------
# Settings
# ---------------------------------------------------------------------------------------
@dataclass
class MotionSettings:
    dt: float = 0.02
    """time (s) from s to s' of a motion transition = the policy step: legged_gym's physics
    dt 0.005 x decimation 4 (the paper's policy runs at the same 50 Hz)."""
    grid_dt: float = 0.005
    """spacing (s) of the start times whose phi the sampler precomputes: legged_gym's physics
    dt, a quarter of a policy step, so no instant of a clip is more than 2.5 ms from a start."""
    quat_norm_tol: float = 1e-3
    """largest accepted ||q| - 1| of a frame's quaternion. motion_imitation's dog_pace and
    dog_trot files are within 8e-6, so 1e-3 only catches quaternions that are really wrong."""
    default_weight: float = 1.0
    """MotionWeight of a file that names none. AMP_for_hardware's files carry a weight,
    motion_imitation's do not; 1.0 makes such clips count equally."""
    # Plausible ranges (check_clip). They catch wrong units, swapped columns and garbage, not
    # physics: whether a clip is something the robot can do is tests/test_data.py's question.
    # A value outside is refused, never clipped. Our clips: data/README.md, "Clips".
    frame_duration_range: tuple = (1e-3, 1.0)
    """FrameDuration (s), inclusive. Our clips are at 50 Hz (0.02 s), the public files at 60 Hz;
    1 ms (1 kHz) is finer than motion capture or our 5 ms physics step, so less is a unit slip
    (0.02 divided by 1000 once too often); over 1 s a frame spans 50 policy steps, too coarse
    to interpolate a motion, and milliseconds written as seconds (20) land there."""
    base_height_range: tuple = (-1.0, 5.0)
    """Base z (m, column 2), inclusive: the height above the ground the sampler's phi takes it
    as. The robot's own span is 0.12 m (trunk flat on the ground: the URDF's box is 0.24 m
    high) to 1.17 m (upright on a stretched hind leg: base-to-wheel offsets 1.07 m, see
    max_wheel_reach, + wheel radius 0.1); a recording on a box or a step raises z by the
    ground's height, one into a pit lowers it: 4 m up and 1 m down allowed. Beyond is a
    mistake: millimetres (640), 1e30."""
    max_lin_speed: float = 20.0
    """Largest |base linear velocity| (m/s, columns 23-25). Our clips reach 1.15 m/s; a free
    fall through the whole height range ends at sqrt(2 g 6 m) = 10.9 m/s; 20 leaves a factor
    near 2, and km/h or mm/s for m/s land beyond it."""
    max_ang_speed: float = 50.0
    """Largest |base angular velocity| (rad/s, columns 26-28). Our clips reach 1.47 rad/s, a
    back flip in 0.5 s is 12.6 rad/s; deg/s for rad/s multiplies by 57 and lands beyond 50."""
    max_joint_speed: float = 100.0
    """Largest |joint velocity| (rad/s, columns 29-44, wheels included): Bullet caps every joint
    speed at 100 rad/s (btMultiBody's maxCoordinateVelocity; env_aow.py's BLOWUP_LIMITS note
    it), so a faster joint is no state of our simulated robot. Our clips reach 12.1 (wheels)."""
    max_leg_angle: float = 2 * math.pi
    """Largest |leg joint position| (rad; the 12 HAA/HFE/KFE columns, all 12 angles of a public
    file): one turn either way. The URDF's limits are tighter (HAA +-0.72, HFE/KFE +-3.14),
    tests/test_data.py checks our clips against them; motion_data does not read the URDF.
    Degrees for radians land beyond. Wheel angles are unwrapped (they grow while driving, 61.5
    rad in walk_vx+1.0), so they have no bound."""
    max_wheel_reach: float = 1.5
    """Largest distance (m) of a wheel centre from the base origin (columns 45-56). The URDF's
    offsets from base to hip, thigh, shank and wheel add up to 1.07 m, the farthest any wheel
    can be; 1.5 leaves room for a changed leg. Our clips reach 0.96 m (standup.json)."""


SETTINGS = MotionSettings()
LOOP_MODES = ("Wrap", "Clamp")

# The public layout (motion_imitation, dog_*.txt): root position 3, quaternion xyzw 4, then
# 12 leg angles, legs FR FL RR RL, each abduction, hip, knee. Root pose columns match ours.
PUBLIC_DIM = 19
LAYOUT_DIMS = {"aow": FRAME_DIM, "public": PUBLIC_DIM}
LAYOUT_NAMES = {"aow": "our AoW frame, see FRAME_SLICES",
                "public": "public pose-only layout: root pos 3, quat 4, 12 leg angles"}
QUAT = FRAME_SLICES["root_quat"]                           # the same columns in both layouts
VELOCITY_KEYS = ("lin_vel_b", "ang_vel_b", "joint_vel")    # every velocity column of a frame


def pose_only_message(name: str) -> str:
    return (f"{name}: a pose-only clip (public 19-column layout) cannot describe our robot: "
            f"it has no velocities (phi needs base and joint velocities), no wheels (phi needs "
            f"the wheel positions) and its legs come in the order FR FL RR RL with 12 joints, "
            f"not LF RF LH RH with 16. Record or convert the motion into the 57-column frame.")


class MotionFileError(ValueError):
    """A motion file, or a clip about to be saved, breaks the format.

    The message reads "FILE: FIELD[, frame K]: what is wrong"; the parts are also kept as
    attributes (file, field, frame) for code that wants them.
    """

    def __init__(self, file: str, field: str, problem: str, frame: int | None = None):
        self.file, self.field, self.frame = str(file), field, frame
        where = field if frame is None else f"{field}, frame {frame}"
        super().__init__(f"{file}: {where}: {problem}")


@dataclass
class Clip:
    """One motion clip. Frame k sits at time t_k = k * frame_duration, k = 0 .. F-1."""
    name: str                  # the file it came from (or a label); errors name it
    frames: np.ndarray         # (F, C) float64; C = 57 (layout "aow") or 19 ("public")
    frame_duration: float      # s between frames
    loop_mode: str = "Wrap"    # "Wrap": the clip repeats; "Clamp": it holds its ends
    weight: float = 1.0        # MotionWeight: relative share of this clip in the samples
    layout: str = "aow"        # "public" = pose only: loadable, not usable for phi

    @property
    def num_frames(self) -> int:
        return int(self.frames.shape[0])

    @property
    def duration(self) -> float:
        # F frames span F - 1 intervals: T = (F - 1) * FrameDuration (not F * FrameDuration)
        return (self.num_frames - 1) * self.frame_duration

    @property
    def pose_only(self) -> bool:
        return self.layout == "public"


# ---------------------------------------------------------------------------------------
# Validation, loading, saving
# ---------------------------------------------------------------------------------------
def _is_number(x) -> bool:
    return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, bool)


def _outside(f: str, values: np.ndarray, lo: float | None, hi: float, what, unit: str,
             setting: str) -> None:
    """Raise MotionFileError at the first frame k where values (F, n) leave [lo, hi]; lo None:
    only the upper bound (for norms). what(i) names column i ("base height (column 2)")."""
    bad = ~((values <= hi) if lo is None else (values >= lo) & (values <= hi))
    if bad.any():
        k, i = (int(x) for x in np.argwhere(bad)[0])
        allowed = (f"above {hi:g}" if lo is None else f"outside +-{hi:g}" if lo == -hi
                   else f"outside [{lo:g}, {hi:g}]")
        raise MotionFileError(f, "Frames", f"{what(i)} is {values[k, i]:g} {unit}, {allowed} "
                              f"{unit} (MotionSettings.{setting})", frame=k)


def check_clip(clip: Clip, settings: MotionSettings = SETTINGS) -> Clip:
    """Raise MotionFileError on the first thing wrong with clip; return clip when valid.

    The one definition of a valid clip: load_clip, save_clip, the `check` command and
    MotionSampler (with its own dt in settings) all call this, so a clip that passes `check`
    is one training takes. The only exception is by design: a pose-only clip (public layout)
    is valid here and refused by phi and the sampler (see pose_only_message).
    """
    _check_header(clip, settings)
    _check_table(clip, settings)
    _check_ranges(clip, settings)
    return clip


def _check_header(clip: Clip, st: MotionSettings) -> None:
    """Layout, FrameDuration, LoopMode and MotionWeight."""
    f, fd, w = clip.name, clip.frame_duration, clip.weight
    if clip.layout not in LAYOUT_DIMS:
        raise MotionFileError(f, "layout", f"unknown layout {clip.layout!r}; one of {tuple(LAYOUT_DIMS)}")
    if not _is_number(fd) or not math.isfinite(fd) or fd <= 0:
        raise MotionFileError(f, "FrameDuration", f"must be a number of seconds > 0, got {fd!r}")
    lo, hi = st.frame_duration_range
    if not lo <= fd <= hi:
        raise MotionFileError(f, "FrameDuration", f"is {fd:g} s, outside [{lo:g}, {hi:g}] s "
                              f"(MotionSettings.frame_duration_range; a unit slip?)")
    if clip.loop_mode not in LOOP_MODES:
        raise MotionFileError(f, "LoopMode", f"must be 'Wrap' or 'Clamp', got {clip.loop_mode!r}")
    # > 0: a weight-0 clip would never be drawn, and a style whose clips all weigh 0 has no
    # data at all; leave such a clip out of TrainConfig.clips instead
    if not _is_number(w) or not math.isfinite(w) or w <= 0:
        raise MotionFileError(f, "MotionWeight", f"must be a finite number > 0, got {w!r}")


def _check_table(clip: Clip, st: MotionSettings) -> None:
    """The frames' shape, duration (one transition at least), finiteness, unit quaternions."""
    f, fd, frames = clip.name, clip.frame_duration, np.asarray(clip.frames)
    if frames.ndim != 2:
        raise MotionFileError(f, "Frames", f"must be a table of rows, got shape {frames.shape}")
    if frames.shape[0] < 2:
        raise MotionFileError(f, "Frames", f"has {frames.shape[0]} frame(s); a clip needs at "
                              f"least 2 (it lasts (F - 1) * FrameDuration)")
    cols = LAYOUT_DIMS[clip.layout]
    if frames.shape[1] != cols:
        raise MotionFileError(f, "Frames", f"has {frames.shape[1]} columns, expected {cols} "
                              f"({LAYOUT_NAMES[clip.layout]})", frame=0)
    F = frames.shape[0]
    T = (F - 1) * fd
    # s' lies dt after s: a shorter Clamp clip holds no transition; a shorter Wrap cycle would
    # put s' in a later cycle. 1e-12: (F - 1) * FrameDuration in float64 may miss dt by an ulp
    if T < st.dt - 1e-12:
        raise MotionFileError(f, "Frames", f"{F} frames of FrameDuration {fd:g} s last "
                              f"(F - 1) * FrameDuration = {T:g} s, shorter than one policy "
                              f"step dt = {st.dt:g} s (MotionSettings.dt): no transition "
                              f"(s, s') fits in the clip")
    bad = ~np.isfinite(frames)
    if bad.any():
        k, c = np.argwhere(bad)[0]
        raise MotionFileError(f, "Frames", f"column {c} is {frames[k, c]} (NaN or inf)", frame=int(k))
    norm = np.linalg.norm(frames[:, QUAT], axis=1)                        # (F,)
    off = np.abs(norm - 1.0) > st.quat_norm_tol
    if off.any():
        k = int(np.argmax(off))
        raise MotionFileError(f, "Frames", f"quaternion (columns 3-6, x y z w) has norm "
                              f"{norm[k]:.6f}, not 1 within {st.quat_norm_tol:g} "
                              f"(quaternions are not renormalised)", frame=k)


def _check_ranges(clip: Clip, st: MotionSettings) -> None:
    """Plausible ranges, MotionSettings says why each; root x, y have none (a clip may travel)."""
    f, frames = clip.name, np.asarray(clip.frames)
    F = frames.shape[0]
    _outside(f, frames[:, 2:3], *st.base_height_range, lambda i: "base height (column 2)",
             "m", "base_height_range")
    if clip.pose_only:           # columns 7-18: the 12 leg angles; no wheels, no velocities
        legs = 7 + np.arange(12)
        _outside(f, frames[:, legs], -st.max_leg_angle, st.max_leg_angle,
                 lambda i: f"leg angle (column {legs[i]})", "rad", "max_leg_angle")
        return
    s = FRAME_SLICES
    legs = s["joint_pos"].start + LEG_JOINTS                               # (12,) columns
    _outside(f, frames[:, legs], -st.max_leg_angle, st.max_leg_angle,
             lambda i: f"{JOINT_NAMES[LEG_JOINTS[i]]} position (column {legs[i]})", "rad",
             "max_leg_angle")
    for key, limit, what, unit, setting in (
            ("lin_vel_b", st.max_lin_speed, "base linear speed", "m/s", "max_lin_speed"),
            ("ang_vel_b", st.max_ang_speed, "base angular speed", "rad/s", "max_ang_speed")):
        speed = np.linalg.norm(frames[:, s[key]], axis=1, keepdims=True)  # (F, 1)
        cols = f"|columns {s[key].start}-{s[key].stop - 1}|"
        _outside(f, speed, None, limit, lambda i: f"{what} {cols}", unit, setting)
    qd0 = s["joint_vel"].start
    _outside(f, frames[:, s["joint_vel"]], -st.max_joint_speed, st.max_joint_speed,
             lambda i: f"{JOINT_NAMES[i]} velocity (column {qd0 + i})", "rad/s", "max_joint_speed")
    reach = np.linalg.norm(frames[:, s["wheel_pos_b"]].reshape(F, 4, 3), axis=2)  # (F, 4)
    w0 = s["wheel_pos_b"].start
    _outside(f, reach, None, st.max_wheel_reach,
             lambda i: f"{LEGS[i]} wheel centre's distance from the base |columns "
                       f"{w0 + 3 * i}-{w0 + 3 * i + 2}|", "m", "max_wheel_reach")


def _read_json(path) -> dict:
    """A motion file's JSON object with its three keys and a list of rows; MotionFileError else."""
    f = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as e:                 # missing, a folder, no permission: field "file"
        raise MotionFileError(f, "file", f"cannot be read ({e.strerror})") from None
    except UnicodeDecodeError as e:      # JSON text is UTF-8 (RFC 8259)
        raise MotionFileError(f, "JSON", f"not UTF-8 text (byte {e.start}), so not a JSON "
                              f"motion file") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise MotionFileError(f, "JSON", f"invalid JSON at line {e.lineno}, column "
                              f"{e.colno}: {e.msg}") from None
    if not isinstance(data, dict):
        raise MotionFileError(f, "JSON", "the file must hold one JSON object {...}")
    for key in ("LoopMode", "FrameDuration", "Frames"):
        if key not in data:
            raise MotionFileError(f, key, "missing key (needed: LoopMode, FrameDuration, "
                                  "Frames; optional: MotionWeight)")
    if not isinstance(data["Frames"], list):
        raise MotionFileError(f, "Frames", f"must be a list of rows, got {type(data['Frames']).__name__}")
    return data


def _check_rows(f: str, rows: list, layout: str) -> None:
    """Every row a list of len(layout) numbers of float64 range; MotionFileError naming the frame."""
    cols = LAYOUT_DIMS[layout]
    for k, row in enumerate(rows):
        if not isinstance(row, list):
            raise MotionFileError(f, "Frames", f"must be a list of numbers, got "
                                  f"{type(row).__name__}", frame=k)
        if len(row) != cols:
            ragged = k > 0 and len(row) != len(rows[0])
            extra = f"; rows of ragged length, frame 0 has {len(rows[0])}" if ragged else ""
            raise MotionFileError(f, "Frames", f"has {len(row)} columns, expected {cols} "
                                  f"({LAYOUT_NAMES[layout]}){extra}", frame=k)
        for c, x in enumerate(row):
            if not _is_number(x) or (isinstance(x, int) and abs(x) > 1e308):
                raise MotionFileError(f, "Frames", f"column {c} is {x!r}, not a number "
                                      f"(of float64 range)", frame=k)


def load_clip(path, layout: str = "auto", settings: MotionSettings = SETTINGS) -> Clip:
    """Read and validate one motion file. layout: "aow" (57 columns), "public" (19 columns,
    pose only) or "auto" (decided by the first row's length). Raises MotionFileError."""
    f = str(path)
    if layout not in ("auto", *LAYOUT_DIMS):
        raise ValueError(f"layout must be 'auto', 'aow' or 'public', got {layout!r}")
    data = _read_json(path)
    rows = data["Frames"]
    if layout == "auto":
        # a first row of any other length is reported against our own 57 columns
        first_len = len(rows[0]) if rows and isinstance(rows[0], list) else None
        layout = "public" if first_len == PUBLIC_DIM else "aow"
    cols = LAYOUT_DIMS[layout]
    _check_rows(f, rows, layout)
    clip = Clip(name=f, frames=np.array(rows, dtype=np.float64).reshape(len(rows), cols),
                frame_duration=data["FrameDuration"], loop_mode=data["LoopMode"],
                weight=data.get("MotionWeight", settings.default_weight), layout=layout)
    check_clip(clip, settings)
    clip.frame_duration, clip.weight = float(clip.frame_duration), float(clip.weight)
    return clip


def save_clip(clip: Clip, path) -> Path:
    """Validate clip and write it as a motion file, one frame per line. Numbers are written
    with repr, the shortest text that reads back to the same float64: the round trip is exact."""
    check_clip(clip)
    rows = ",\n".join("  [" + ", ".join(repr(x) for x in row) + "]"
                      for row in np.asarray(clip.frames, dtype=np.float64).tolist())
    text = ("{\n"
            f'"LoopMode": {json.dumps(clip.loop_mode)},\n'
            f'"FrameDuration": {float(clip.frame_duration)!r},\n'
            f'"MotionWeight": {float(clip.weight)!r},\n'
            f'"Frames": [\n{rows}\n]\n}}\n')
    path = Path(path)
    # a missing folder is refused, not created: a mistyped path should not make folders
    if not path.parent.is_dir():
        raise MotionFileError(path, "file", f"cannot be written: the folder {str(path.parent)!r} "
                              f"does not exist (it is not created; make it first)")
    try:
        path.write_text(text)
    except OSError as e:
        raise MotionFileError(path, "file", f"cannot be written ({e.strerror})") from None
    return path


# ---------------------------------------------------------------------------------------
# Quaternions (x, y, z, w), beyond quat_rotate_inverse above
# ---------------------------------------------------------------------------------------
def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a b (apply b, then a). (..., 4), (..., 4) -> (..., 4)"""
    av, aw, bv, bw = a[..., :3], a[..., 3:], b[..., :3], b[..., 3:]
    # (a_v, a_w)(b_v, b_w) = (a_w b_v + b_w a_v + a_v x b_v,  a_w b_w - a_v . b_v)
    vec = aw * bv + bw * av + np.cross(av, bv)
    w = aw * bw - np.sum(av * bv, axis=-1, keepdims=True)
    return np.concatenate([vec, w], axis=-1)


def quat_conj(q: np.ndarray) -> np.ndarray:
    """The inverse rotation of a unit quaternion. (..., 4) -> (..., 4)"""
    return np.concatenate([-q[..., :3], q[..., 3:]], axis=-1)


def quat_log(q: np.ndarray) -> np.ndarray:
    """Rotation vector (axis * angle, angle in [0, pi]) of a unit quaternion. (..., 4) -> (..., 3)"""
    q = np.where(q[..., 3:] < 0, -q, q)               # q and -q: take the shorter way round
    v, w = q[..., :3], q[..., 3]
    n = np.linalg.norm(v, axis=-1)
    # angle = 2 atan2(|v|, w); for tiny |v| the ratio angle / |v| tends to 2 / w
    scale = np.where(n > 1e-12, 2.0 * np.arctan2(n, w) / np.maximum(n, 1e-12), 2.0 / w)
    return v * scale[..., None]


def quat_slerp(q0: np.ndarray, q1: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Spherical linear interpolation along the shorter arc. (..., 4), (..., 4), (...,) -> (..., 4)"""
    dot = np.sum(q0 * q1, axis=-1)
    q1 = np.where(dot[..., None] < 0, -q1, q1)        # same rotation, now on q0's side
    theta = np.arccos(np.clip(np.abs(dot), -1.0, 1.0))  # angle between q0 and q1 in R^4
    sin_t = np.sin(theta)
    tiny = sin_t < 1e-9                                # (nearly) equal: slerp -> lerp
    safe = np.where(tiny, 1.0, sin_t)
    # slerp(q0, q1; u) = [sin((1 - u) theta) q0 + sin(u theta) q1] / sin(theta)
    w0 = np.where(tiny, 1.0 - u, np.sin((1.0 - u) * theta) / safe)
    w1 = np.where(tiny, u, np.sin(u * theta) / safe)
    return w0[..., None] * q0 + w1[..., None] * q1


# ---------------------------------------------------------------------------------------
# Time: interpolation, resampling, reversal, finite differences
# ---------------------------------------------------------------------------------------
def frame_at(clip: Clip, t) -> np.ndarray:
    """The clip's frame at time t (s): linear in every column, slerp for the quaternion.

    Wrap: t is taken modulo T = (F - 1) FrameDuration. The last frame is the instant one cycle
    after the first (the public convention), so the interpolation runs from frame F-2 into
    the last frame, and at T the clip is back at frame 0. Clamp: t is held in [0, T].
    t scalar -> (C,); t (N,) -> (N, C). At a frame time the stored frame comes back exactly.
    """
    t = np.asarray(t, dtype=np.float64)
    scalar = t.ndim == 0
    t = np.atleast_1d(t)                                                   # (N,)
    F, T = clip.num_frames, clip.duration
    t = np.mod(t, T) if clip.loop_mode == "Wrap" else np.clip(t, 0.0, T)
    # continuous frame index s = t / FrameDuration in [0, F - 1]. (A known bug elsewhere uses
    # s = (t / T) * F, which runs one frame past the end and stretches every frame.)
    s = t / clip.frame_duration
    s = np.where(np.abs(s - np.round(s)) < 1e-9, np.round(s), s)          # snap onto frame times
    k0 = np.clip(np.floor(s).astype(np.int64), 0, F - 1)
    k1 = np.minimum(k0 + 1, F - 1)
    u = s - k0                                                             # (N,) in [0, 1)
    f0, f1 = clip.frames[k0], clip.frames[k1]                              # (N, C)
    # x(t) = (1 - u) x_k + u x_{k+1}: exactly x_k at u = 0
    out = (1.0 - u)[:, None] * f0 + u[:, None] * f1
    out[:, QUAT] = quat_slerp(f0[:, QUAT], f1[:, QUAT], u)
    return out[0] if scalar else out


def resample(clip: Clip, dt: float = SETTINGS.dt) -> Clip:
    """The clip at times 0, dt, 2 dt, ... <= T, as a new clip with FrameDuration dt.

    The tail shorter than dt is dropped, so a Wrap clip whose T is not a multiple of dt comes
    back with a cycle shorter by less than dt."""
    n = int(math.floor(clip.duration / dt + 1e-9))
    frames = frame_at(clip, np.arange(n + 1) * dt)                         # (n+1, C)
    return Clip(clip.name, frames, dt, clip.loop_mode, clip.weight, clip.layout)


def reverse(clip: Clip) -> Clip:
    """The clip played backwards (Sec. III-B: the sit-down prior is the stand-up reversed).

    Rule: reverse the frame order and negate every velocity column. For the reversed motion
    p'(t) = p(T - t), R'(t) = R(T - t):  dp'/dt = -v_w, so R'^T dp'/dt = -v_b; R'^T dR'/dt
    gives -omega_b; qdot' = -qdot. Positions (root, joints, wheel centres in the base frame)
    are only reordered. Central differences of the reversed positions then agree with the
    new velocities, and reversing twice gives the original frames bit for bit.
    LoopMode becomes Clamp: a sit-down ends seated, wrapping would jump back to standing.
    """
    frames = clip.frames[::-1].copy()                                      # (F, C)
    if not clip.pose_only:
        for key in VELOCITY_KEYS:
            frames[:, FRAME_SLICES[key]] *= -1.0
    return Clip(f"{clip.name} (reversed)", frames, clip.frame_duration, "Clamp", clip.weight,
                clip.layout)


def finite_difference_velocities(clip: Clip) -> dict[str, np.ndarray]:
    """The velocities implied by the clip's positions, keyed like FRAME_SLICES:
    lin_vel_b (F, 3), ang_vel_b (F, 3), joint_vel (F, J). Used to check recorded or reversed
    clips: compare with clip.frames[:, FRAME_SLICES[key]].

    Central differences inside, one-sided at the ends; the one-sided ones are second order
    as well (3 points), so the error is O(h^2) at every frame (first order when F = 2).
    """
    if clip.pose_only:
        raise ValueError(pose_only_message(clip.name))
    h, F, fr = clip.frame_duration, clip.num_frames, clip.frames
    s = FRAME_SLICES
    q = fr[:, QUAT]                                                        # (F, 4)
    edge = 2 if F >= 3 else 1
    # inside: (x_{k+1} - x_{k-1}) / 2h; ends: (-3 x_0 + 4 x_1 - x_2) / 2h and its mirror
    v_w = np.gradient(fr[:, s["root_pos"]], h, axis=0, edge_order=edge)    # (F, 3) world frame
    joint_vel = np.gradient(fr[:, s["joint_pos"]], h, axis=0, edge_order=edge)  # (F, J)
    # v_b = R(q)^T v_w
    lin_vel_b = quat_rotate_inverse(q, v_w)

    def rot(a, b):  # rotation vector of R_a^T R_b, i.e. from frame a to frame b, in a's axes
        return quat_log(quat_mul(quat_conj(q[a]), q[b]))

    ang_vel_b = np.empty((F, 3))
    if F == 2:
        ang_vel_b[:] = rot(0, 1) / h
    else:
        # R_{k-1}^T R_{k+1} = exp(2 h omega_b(t_k) + O(h^3))  ->  omega_b = log(.) / 2h
        ang_vel_b[1:-1] = rot(slice(0, F - 2), slice(2, F)) / (2 * h)
        # r(s) = log(R_0^T R(s)) = s omega + s^2/2 omegadot + O(s^3): (4 r(h) - r(2h)) / 2h = omega
        ang_vel_b[0] = (4 * rot(0, 1) - rot(0, 2)) / (2 * h)
        # mirrored at the end, where s = -h and -2h
        ang_vel_b[-1] = -(4 * rot(F - 1, F - 2) - rot(F - 1, F - 3)) / (2 * h)
    return {"lin_vel_b": lin_vel_b, "ang_vel_b": ang_vel_b, "joint_vel": joint_vel}


def phi_of_clip(clip: Clip, ground_height: float = 0.0) -> np.ndarray:
    """phi of every frame of a clip; refuses pose-only clips, naming the file. (F, P)"""
    if clip.pose_only:
        raise ValueError(pose_only_message(clip.name))
    return phi_of_frames(clip.frames, ground_height)


# ---------------------------------------------------------------------------------------
# The motion data M^i of one style: transitions (phi(s), phi(s')) for its discriminator
# ---------------------------------------------------------------------------------------
# this project's clips of each style with data, relative to the repository (multiamp.py's
# presets train on them, evaluate.py's style score compares with them); "stand" has none
STYLE_CLIPS = {"walk": ("data/walk_*.json",), "duck": ("data/duck.json",),
               "sit": ("data/sitdown.json",)}      # sit: the reversed stand-up recording (Sec. III-B)


def _start_times(clip: Clip, dt: float, grid_dt: float) -> np.ndarray:
    """Times t (s) from which s' at t + dt still lies in the clip. (n,)"""
    T = clip.duration
    if clip.loop_mode == "Wrap":
        n = int(math.ceil(T / grid_dt - 1e-9))           # t in [0, T); t + dt wraps round
    else:                                                # check_clip made sure T >= dt
        n = int(math.floor((T - dt) / grid_dt + 1e-9)) + 1  # t in [0, T - dt]
    return np.arange(n) * grid_dt


class MotionSampler:
    """Draws K transitions (phi(s), phi(s')) from one style's clips, s' being dt after s.

    A clip is chosen with probability MotionWeight / sum of weights (each > 0), then a
    start time uniformly on its grid of spacing grid_dt. phi(s) and phi(s') of every start
    time are computed once here, so a draw is only an index.
    """

    def __init__(self, clips, dt: float = SETTINGS.dt, device="cpu", seed: int = 0,
                 grid_dt: float = SETTINGS.grid_dt, settings: MotionSettings = SETTINGS):
        import torch  # only here: the rest of the file is numpy

        clips = list(clips)
        if not clips:
            raise ValueError("MotionSampler needs at least one clip")
        for clip in clips:
            check_clip(clip, replace(settings, dt=dt))   # load_clip's rules, with this dt
            if clip.pose_only:
                raise ValueError(pose_only_message(clip.name))
        weights = np.array([clip.weight for clip in clips], dtype=np.float64)
        self.clips = clips
        self.dt, self.device = dt, torch.device(device)
        frames_s, frames_s2, counts = [], [], []
        for clip in self.clips:
            t = _start_times(clip, dt, grid_dt)
            frames_s.append(frame_at(clip, t))                             # (n, C)
            frames_s2.append(frame_at(clip, t + dt))                       # (n, C)
            counts.append(len(t))
        self.frames_s = np.concatenate(frames_s)                           # (M, C)
        frames_s2 = np.concatenate(frames_s2)                              # (M, C)
        self.phi_s = torch.from_numpy(phi_of_frames(self.frames_s)).to(self.device)  # (M, P)
        self.phi_s2 = torch.from_numpy(phi_of_frames(frames_s2)).to(self.device)     # (M, P)
        self._counts = np.array(counts, dtype=np.int64)                    # rows per clip
        self._first = np.concatenate([[0], np.cumsum(self._counts)[:-1]])  # first row per clip
        w = weights / weights.max()                      # first: a sum of two 1e308 is inf
        self._p = w / w.sum()                                              # P(clip c)
        self._rng = np.random.default_rng(seed)

    def _draw(self, K: int) -> np.ndarray:
        """K row indices into the precomputed tables. (K,)"""
        c = self._rng.choice(len(self._p), size=K, p=self._p)             # clip of each draw
        offset = (self._rng.random(K) * self._counts[c]).astype(np.int64)  # uniform in the clip
        return self._first[c] + np.minimum(offset, self._counts[c] - 1)

    def sample(self, K: int):
        """K transitions of the motion data: phi_s, phi_s2, (K, P) float32 tensors each."""
        import torch
        idx = torch.from_numpy(self._draw(K)).to(self.device)             # (K,)
        return self.phi_s[idx], self.phi_s2[idx]

    __call__ = sample  # the discriminator takes the sampler as a callable K -> batch

    def state_dict(self) -> dict:
        """The random stream, so a resumed run draws the same motion batches."""
        return {"rng": self._rng.bit_generator.state}

    def load_state_dict(self, state: dict) -> None:
        self._rng.bit_generator.state = state["rng"]

    def sample_frames(self, K: int) -> np.ndarray:
        """K frames drawn like the states s above, for reference-state initialisation. (K, C)"""
        return self.frames_s[self._draw(K)].copy()


# ---------------------------------------------------------------------------------------
# Shell: python motion_data.py check FILE... | reverse IN OUT
# ---------------------------------------------------------------------------------------
# Exit statuses: a file was read but is not a valid clip; a file could not be read or written
# (missing, a folder, no permission, OUT's folder missing), 2 like argparse's usage errors.
EXIT_INVALID, EXIT_IO = 1, 2


def _exit_status(e: MotionFileError) -> int:
    return EXIT_IO if e.field == "file" else EXIT_INVALID   # "file": load_clip, save_clip


def main(argv=None) -> int:
    """Every failure is one line "BAD  FILE: FIELD[, frame K]: problem" on stdout, no
    traceback; exit status 0 all good, 1 a clip is invalid, 2 a file cannot be read/written."""
    parser = argparse.ArgumentParser(prog="motion_data.py", description="Motion clip files.")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("check", help="validate files, and our robot's clips' physics (clip_physics.py): "
                                     "one line each; exit status 1 if any is invalid, 2 if any cannot "
                                     "be read (missing, a folder)")
    p.add_argument("files", nargs="+")
    p = sub.add_parser("reverse", help="write IN played backwards (velocities negated, "
                                       "LoopMode Clamp) to OUT; OUT's folder must exist "
                                       "(it is not created); exit status as for check")
    p.add_argument("input")
    p.add_argument("output")
    args = parser.parse_args(argv)

    if args.command == "check":
        status = 0
        for f in args.files:
            try:
                c = load_clip(f)
                if not c.pose_only:     # our robot's clip: also motion it can make
                    from clip_physics import check_physics
                    check_physics(c)
            except MotionFileError as e:
                print(f"BAD  {e}")
                status = max(status, _exit_status(e))
                continue
            kind = ("public layout, pose only: phi and the sampler refuse it" if c.pose_only
                    else "AoW frame")
            print(f"OK   {f}: {c.num_frames} frames, {c.duration:.3f} s, {c.loop_mode}, "
                  f"weight {c.weight:g} ({kind})")
        return status

    try:
        out = save_clip(reverse(load_clip(args.input)), args.output)
    except MotionFileError as e:
        print(f"BAD  {e}")
        return _exit_status(e)
    print(f"OK   wrote {out}: {args.input} reversed, LoopMode Clamp")
    return 0


if __name__ == "__main__":
    sys.modules["motion_data"] = sys.modules["__main__"]   # clip_physics's import: this copy, one MotionFileError
    sys.exit(main())
