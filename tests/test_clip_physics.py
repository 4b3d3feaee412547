"""clip_physics.check_physics and the stand-up recorder's heading check, on hand-made clips.

The good clip: the robot rolls straight ahead at 0.5 m/s, base 0.5 m up, level, legs still,
every wheel on the ground and spinning at v / r = 0.5 / 0.1 = 5 rad/s, so that the point under
each wheel stands still. Each test breaks one thing and expects the check that names it, at
the frame where it starts.
"""
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "data"))
import generate as gen  # noqa: E402
import motion_data as md  # noqa: E402
import clip_physics  # noqa: E402

S = md.FRAME_SLICES
QD = S["joint_vel"].start                     # column of joint 0's velocity
F, H, V = 40, 0.02, 0.5                       # frames, s, m/s


def rolling_clip(frames: int = F) -> md.Clip:
    f = np.zeros((frames, md.FRAME_DIM))
    t = np.arange(frames) * H
    f[:, 0], f[:, 2], f[:, 6] = V * t, 0.5, 1.0                # x = v t, z 0.5 m, quaternion w = 1
    f[:, S["lin_vel_b"].start] = V
    f[:, QD + md.WHEEL_JOINTS] = V / 0.1                       # 5 rad/s: rolling without slip
    f[:, S["joint_pos"].start + md.WHEEL_JOINTS] = V / 0.1 * t[:, None]
    # wheel centres 0.4 m below the base, 0.1 m (a radius) above the ground
    f[:, S["wheel_pos_b"]] = np.tile([[0.4, 0.3, -0.4], [0.4, -0.3, -0.4],
                                      [-0.4, 0.3, -0.4], [-0.4, -0.3, -0.4]], (frames, 1, 1)).reshape(frames, 12)
    return md.Clip("hand.json", f, H, "Clamp")


def refused(clip, check: str, frame: int) -> str:
    with pytest.raises(md.MotionFileError) as e:
        clip_physics.check_physics(clip)
    assert (e.value.field, e.value.frame) == (check, frame), str(e.value)
    assert str(e.value).startswith(f"hand.json: {check}, frame {frame}: ")
    return str(e.value)


def test_the_rolling_clip_passes():
    assert clip_physics.check_physics(rolling_clip()).name == "hand.json"


def knee(c: md.Clip, frames: slice, speed) -> md.Clip:
    """RF_KFE at speed, its wheel slower by as much: the wheel's spin about the axle, the sum
    HFE + KFE + WHEEL of rates about the same axis, stays 5 rad/s, rolling without slip."""
    c.frames[frames, QD + 6] = speed
    c.frames[frames, QD + 7] = V / 0.1 - c.frames[frames, QD + 6]
    return c


def test_a_leg_joint_held_at_one_speed_is_a_clamp_and_a_varying_one_is_not():
    c = knee(rolling_clip(), slice(5, 15), 3.0)                 # frames 5 .. 14: 10 frames
    assert "RF_KFE held at 3.0000 rad/s for 10 frames" in refused(c, "pinned joint", 5)
    clip_physics.check_physics(knee(c, slice(5, 15), 3.0 + 0.002 * np.arange(10)))   # 2e-3 > 1e-3 apart: a motor
    clip_physics.check_physics(knee(rolling_clip(), slice(5, 14), 3.0))   # 9 frames: short of 10
    c = knee(rolling_clip(), slice(5, 15), 3.0 + 0.002 * np.arange(10))
    c.frames[5:15, QD + 7] = V / 0.1          # the knee turns the wheel with it: 0.5 - 0.1 x 8
    assert "RF wheel slides -0.30 m/s" in refused(c, "rolling", 5)   # = -0.3 m/s, it slides
    c = rolling_clip()
    c.frames[:, QD + 3] = V / 0.1             # a wheel at its motor's target all along: fine
    clip_physics.check_physics(c)


def test_a_wheel_that_does_not_roll_at_its_contact_speed_slips():
    c = rolling_clip()
    # LH wheel at 2.5 rad/s from frame 8: its contact point moves 0.5 - 0.1 x 2.5 = 0.25 m/s,
    # over the 0.1 + 10 % x 0.5 = 0.15 m/s allowed
    c.frames[8:, QD + 11] = 2.5
    assert "LH wheel slides +0.25 m/s along its rolling direction at 0.50 m/s" in refused(c, "rolling", 8)
    c.frames[8:, QD + 11] = 4.0               # 0.5 - 0.4 = 0.1 m/s: within the 0.15
    clip_physics.check_physics(c)
    c.frames[8:17, QD + 11] = 2.5             # 9 frames in a row: a contact catching, allowed
    clip_physics.check_physics(c)
    c = rolling_clip()
    c.frames[:, QD + 11] = 0.0                # a wheel off the ground may spin as it likes:
    c.frames[:, S["wheel_pos_b"].start + 3 * 2 + 2] = -0.38    # 0.12 m up, beyond 0.1 + 0.01
    clip_physics.check_physics(c)


def test_a_spin_fails_by_its_rate_and_by_the_heading_its_quaternions_turn():
    c = rolling_clip()
    c.frames[20:, S["ang_vel_b"].start + 2] = 2.5               # 2.5 rad/s about z > 2
    assert "+2.50 rad/s about the vertical" in refused(c, "yaw rate", 20)
    c = rolling_clip()
    c.frames[20:, S["ang_vel_b"].start] = 9.0                   # 9 rad/s about x > 8
    refused(c, "tilt rate", 20)
    # quaternions turning 3 rad/s from frame 20 with the velocity columns at zero: the
    # heading turns 3 x 0.02 = 0.06 rad = 3.4 degrees a frame
    c = rolling_clip()
    yaw = 3.0 * np.clip(np.arange(F) - 20, 0, None) * H
    c.frames[:, 3:7] = np.stack([0 * yaw, 0 * yaw, np.sin(yaw / 2), np.cos(yaw / 2)], 1)
    assert "turns +3.4 degrees in 0.02 s" in refused(c, "heading", 20)


@pytest.mark.parametrize("column, value, check", [
    (QD + 1, 12.0, "leg speed"),              # LF_HFE at 12 > 11.25 rad/s
    (QD + 7, -31.0, "wheel speed"),           # RF wheel at 31 > 30 rad/s
    (2, 1.2, "base height"),                  # 1.2 m > the robot's 1.17
])
def test_phi_beyond_the_env_range_is_refused(column, value, check):
    c = rolling_clip()
    c.frames[13, column] = value
    refused(c, check, 13)


def stand_up(turn_deg: float, frames: int = 50) -> md.Clip:
    """A stand-up stand-in: the base turns turn_deg about the vertical at a steady rate."""
    c = rolling_clip(frames)
    yaw = np.radians(turn_deg) * np.arange(frames) / (frames - 1)
    c.frames[:, 3:7] = np.stack([0 * yaw, 0 * yaw, np.sin(yaw / 2), np.cos(yaw / 2)], 1)
    c.frames[:, S["ang_vel_b"].start + 2] = np.radians(turn_deg) / ((frames - 1) * H)
    return c


def test_the_recorder_refuses_a_stand_up_that_turns_or_yaws():
    gen.check_heading(stand_up(15.0))         # 15 degrees in 0.98 s: 0.27 rad/s, kept
    with pytest.raises(gen.RecordError, match=r"frame 49: the heading turned \+30 degrees, more than 20"):
        gen.check_heading(stand_up(30.0))
    # 19 degrees in 10 frames (0.18 s): within 20 degrees, but 0.33 rad / 0.18 s = 1.84 rad/s > 1
    with pytest.raises(gen.RecordError, match=r"yaw rate \+1.84 rad/s, beyond \+-1"):
        gen.check_heading(stand_up(19.0, frames=10))


def test_the_check_command_reports_physics_in_one_line(tmp_path, capsys):
    c = rolling_clip()
    c.frames[8:, QD + 11] = 2.5
    path = md.save_clip(c, tmp_path / "hand.json")
    assert md.main(["check", str(path)]) == md.EXIT_INVALID
    out = capsys.readouterr().out.strip()
    assert out.count("\n") == 0 and out.startswith("BAD  ") and "rolling, frame 8" in out
