"""Is a recorded clip motion our wheeled robot can make? motion_data.check_clip asks whether
a file is well formed; check_physics asks whether its motion obeys the robot's drives and
wheels, so that a student that moves like its data is possible at all (the paper's data, Sec.
III, come from a policy, a trajectory optimisation and a reversed recording of the same robot):

  - no leg joint pinned at one speed (a solver's clamp, not a motor);
  - wheels on the ground roll: their contact points do not slide along the rolling direction;
  - yaw, tilt and heading rates the robot reaches;
  - phi within the range the env produces (env.disturb's joint-velocity limits, base height).

Robot-specific (robot/aow.urdf), so motion_data.load_clip does not apply it (a clip of
another robot loads, and fails here); `python motion_data.py check`, data/generate.py and
data/duck.py do, before a clip is written. Each failure is a MotionFileError naming the
clip, the frame and the check. data/README.md's "Physics" table says what each guards against.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from motion_data import (FRAME_SLICES, JOINT_NAMES, LEG_JOINTS, LEGS, QUAT, WHEEL_JOINTS, Clip,
                         MotionFileError, pose_only_message, quat_rotate_inverse)


@dataclass
class PhysicsLimits:
    # A clamp: Bullet's per-body speed cap held joints at exactly 7.5 rad/s for whole
    # recordings. A leg joint follows a PD target against a changing load, so its speed varies
    # at every 20 ms frame; one speed held within 1e-3 rad/s for 0.2 s while it moves (above
    # 1 rad/s) is a limiter, not a motor. The wheels are velocity motors that may hold their
    # target exactly (the duck's do); a capped wheel shows as slip, the rolling check below.
    pinned_tol: float = 1e-3              # rad/s: "the same speed"
    pinned_frames: int = 10               # frames in a row (0.2 s at 50 Hz)
    pinned_min_speed: float = 1.0         # rad/s: a joint at rest is not pinned
    # Rolling contact: a wheel on flat ground touches it below its centre, and that point
    # moves along the wheel's rolling direction at v_centre - r omega x z (Bullet's friction
    # of 1.0 holds it there). A wheel within 1 cm of the ground counts as on it (Bullet's
    # contact sinks it about 2 mm). Allowed: 0.1 m/s plus 10 % of the wheel's speed, for the
    # 20 ms central differences of the wheel positions and the soft contact; the capped walk
    # at 1 m/s slipped 0.23 m/s (23 %) in all of its 200 frames. Sliding counts when it lasts
    # slip_frames in a row: a skid-steered turn's wheel slides sideways and, as the contact
    # catches and lets go, along its rolling direction for a few frames (the capped teacher's
    # turns at 0.4 m/s or slower: at most 7 in a row where no wheel sat at the cap).
    wheel_radius: float = 0.1             # m, robot/aow.urdf
    contact_height: float = 0.01          # m above the radius
    slip_abs: float = 0.1                 # m/s
    slip_rel: float = 0.1                 # share of the contact point's rolling speed
    slip_frames: int = 10                 # frames in a row (0.2 s at 50 Hz)
    # Rates the robot makes: the walk's yaw commands reach 1 rad/s; 2 rad/s is twice that.
    # The stand-up pitches 90 degrees in about 0.5 s (3 rad/s); 8 rad/s about a horizontal axis
    # is a throw. Heading: the yaw the quaternions imply between frames, held to the same limit,
    # so a spin hidden from the velocity columns is caught too.
    max_yaw_rate: float = 2.0             # rad/s about the world's vertical
    max_tilt_rate: float = 8.0            # rad/s about a horizontal axis
    # phi in the env's range: a student state beyond these ends its episode (Sec. III-C's
    # joint-velocity termination at `paper`'s limits, env.disturb), or is not a pose of the
    # robot (base 0.12 m: the trunk on the ground; 1.17 m: upright on a stretched hind leg).
    max_leg_speed: float = 11.25          # rad/s, env.disturb.leg_vel_limit of `paper`
    max_wheel_speed: float = 30.0         # rad/s, env.disturb.wheel_vel_limit, the URDF's
    base_height: tuple = (0.12, 1.17)     # m above the ground


PHYSICS = PhysicsLimits()


def _rotations(quat: np.ndarray) -> np.ndarray:
    """World-from-base rotation matrices of xyzw quaternions. (F, 4) -> (F, 3, 3)"""
    return np.stack([_rotate(quat, e) for e in np.eye(3)], -1)               # column i: R e_i


def _rotate(quat: np.ndarray, v: np.ndarray) -> np.ndarray:
    """R(q) v: the inverse rotation of the conjugate. (F, 4), (3,) -> (F, 3)"""
    conj = quat * np.array([-1.0, -1.0, -1.0, 1.0])
    return quat_rotate_inverse(conj, np.broadcast_to(v, quat.shape[:-1] + (3,)))


def heading_and_yaw_rate(frames: np.ndarray):
    """The heading (rad, unwrapped) of the base's lateral axis, which a pitch onto the hind
    wheels leaves as it is, and the yaw rate about the world's vertical. (F, 57) -> (F,), (F,)"""
    rot = _rotations(frames[:, QUAT])
    ang_w = np.einsum("fij,fj->fi", rot, frames[:, FRAME_SLICES["ang_vel_b"]])
    return _heading(rot), ang_w[:, 2]


def _heading(rot: np.ndarray) -> np.ndarray:
    """The unwrapped heading (rad) of the base's lateral axis of rotations (F, 3, 3). -> (F,)"""
    return np.unwrap(np.arctan2(-rot[:, 0, 1], rot[:, 1, 1]))


def _first(f: str, bad: np.ndarray, check: str, problem) -> None:
    """Raise at the first frame where bad (F,) or (F, n) holds; problem(k, i) says what."""
    if bad.any():
        k, i = (tuple(int(x) for x in np.argwhere(bad)[0]) + (0,))[:2]
        raise MotionFileError(f, check, problem(k, i), frame=k)


def check_physics(clip: Clip, lim: PhysicsLimits = PHYSICS) -> Clip:
    """Raise MotionFileError "FILE: CHECK, frame K: ..." on the first frame our robot cannot
    make: a pinned joint, a slipping wheel, a spin, phi outside the env's range."""
    if clip.pose_only:
        raise MotionFileError(clip.name, "physics", pose_only_message("the clip"))
    f, fr, h = clip.name, clip.frames, clip.frame_duration
    s = FRAME_SLICES
    qd, rot = fr[:, s["joint_vel"]], _rotations(fr[:, QUAT])                # (F, J), (F, 3, 3)
    ang_w = np.einsum("fij,fj->fi", rot, fr[:, s["ang_vel_b"]])             # (F, 3)
    _check_env_range(f, fr, qd, lim)
    _check_pinned(f, qd, lim)
    _check_rates(f, fr, rot, ang_w, h, lim)
    _check_rolling(f, fr, rot, ang_w, qd, h, lim)
    return clip


def _check_env_range(f, fr, qd, lim):
    legs, wheels, height = np.abs(qd[:, LEG_JOINTS]), np.abs(qd[:, WHEEL_JOINTS]), fr[:, 2]
    _first(f, legs > lim.max_leg_speed, "leg speed", lambda k, i: f"{JOINT_NAMES[LEG_JOINTS[i]]} at "
           f"{legs[k, i]:.2f} rad/s, above {lim.max_leg_speed:g} (a student ends its episode there)")
    _first(f, wheels > lim.max_wheel_speed, "wheel speed", lambda k, i: f"{LEGS[i]} wheel at "
           f"{wheels[k, i]:.2f} rad/s, above {lim.max_wheel_speed:g}")
    lo, hi = lim.base_height
    _first(f, (height < lo) | (height > hi), "base height", lambda k, i: f"{height[k]:.3f} m, "
           f"outside the robot's [{lo:g}, {hi:g}] m")


def _runs(bad: np.ndarray, n: int) -> np.ndarray:
    """(F, n_cols) booleans -> True at frame k where bad holds at k .. k + n - 1. (F - n + 1, n_cols)"""
    return np.stack([np.convolve(col, np.ones(n, int), "valid") >= n for col in bad.T.astype(int)], 1)


def _check_pinned(f, qd, lim):
    """A leg joint at one speed, within pinned_tol, for pinned_frames frames in a row."""
    speed = np.abs(qd[:, LEG_JOINTS])
    same = (np.abs(np.diff(speed, axis=0)) <= lim.pinned_tol) & (speed[1:] >= lim.pinned_min_speed)
    # a run of n frames is n - 1 equal steps in a row
    _first(f, _runs(same, lim.pinned_frames - 1), "pinned joint", lambda k, i: f"{JOINT_NAMES[LEG_JOINTS[i]]} "
           f"held at {speed[k, i]:.4f} rad/s for {lim.pinned_frames} frames (a speed cap, not a motor)")


def _check_rates(f, fr, rot, ang_w, h, lim):
    tilt = np.linalg.norm(ang_w[:, :2], axis=1)
    _first(f, np.abs(ang_w[:, 2]) > lim.max_yaw_rate, "yaw rate", lambda k, i: f"{ang_w[k, 2]:+.2f} "
           f"rad/s about the vertical, beyond +-{lim.max_yaw_rate:g}")
    _first(f, tilt > lim.max_tilt_rate, "tilt rate", lambda k, i: f"{tilt[k]:.2f} rad/s about a "
           f"horizontal axis, above {lim.max_tilt_rate:g}")
    # the heading's change per frame over h: the yaw rate the quaternions imply
    psi = _heading(rot)
    turn = np.abs(np.diff(psi)) / h
    _first(f, turn > lim.max_yaw_rate, "heading", lambda k, i: f"turns {np.degrees(psi[k + 1] - psi[k]):+.1f} "
           f"degrees in {h:g} s to the next frame, faster than {lim.max_yaw_rate:g} rad/s")


def _check_rolling(f, fr, rot, ang_w, qd, h, lim):
    """A wheel on the ground: the contact point under it does not slide along its rolling
    direction. URDF: HAA turns about the base x axis, HFE, KFE and the wheel about the leg's
    y axis, which HAA tilts; so the wheel's angular velocity is the base's + qd_HAA x_base +
    (qd_HFE + qd_KFE + qd_WHEEL) y_leg."""
    F, r = len(fr), lim.wheel_radius
    wheel_b = fr[:, FRAME_SLICES["wheel_pos_b"]].reshape(F, 4, 3)
    centre = fr[:, None, :3] + np.einsum("fij,fwj->fwi", rot, wheel_b)       # (F, 4, 3) world
    v_centre = np.gradient(centre, h, axis=0)
    haa = fr[:, FRAME_SLICES["joint_pos"]][:, 4 * np.arange(4)]              # (F, 4)
    y_leg = np.einsum("fij,fwj->fwi", rot, np.stack([np.zeros_like(haa), np.cos(haa), np.sin(haa)], -1))
    spin = qd.reshape(F, 4, 4)[..., 1:].sum(-1)                              # HFE + KFE + WHEEL
    omega = ang_w[:, None] + qd.reshape(F, 4, 4)[..., :1] * rot[:, None, :, 0] + spin[..., None] * y_leg
    # v_contact = v_centre + omega x (-r z) = v_centre - r (omega_y, -omega_x, 0)
    v_contact = v_centre - r * np.stack([omega[..., 1], -omega[..., 0], np.zeros_like(spin)], -1)
    roll = np.cross(y_leg, np.array([0.0, 0.0, 1.0]))                        # rolling direction
    roll /= np.maximum(np.linalg.norm(roll, axis=-1, keepdims=True), 1e-9)
    slip = np.sum(v_contact * roll, -1)                                      # (F, 4)
    rolling = np.abs(np.sum(v_centre * roll, -1))
    down = centre[..., 2] <= r + lim.contact_height
    bad = _runs(down & (np.abs(slip) > lim.slip_abs + lim.slip_rel * rolling), lim.slip_frames)
    _first(f, bad, "rolling", lambda k, i: f"{LEGS[i]} wheel slides {slip[k, i]:+.2f} m/s along its "
           f"rolling direction at {rolling[k, i]:.2f} m/s for {lim.slip_frames} frames (allowed "
           f"{lim.slip_abs:g} m/s + {lim.slip_rel:.0%}): it does not roll")
