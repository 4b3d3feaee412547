"""Tests of motion_data.py: the clip format and its validation, interpolation, time reversal,
phi of hand-set frames and the transition sampler.

References used: closed forms (slerp midpoints, gravity in a pitched base), an analytic
trajectory whose velocities are known exactly (to check finite differences and reversal),
binomial statistics for the sampler, and a file in the public 19-column pose-only layout
(motion_imitation's dog_*.txt convention: root position, quaternion xyzw, 12 leg angles).
"""
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # so plain `pytest` finds the flat layout too

import motion_data as md  # noqa: E402
from motion_data import FRAME_SLICES as S  # noqa: E402


# ---------------------------------------------------------------------------------------
# An analytic clip: base moving forward while pitching and turning, joints on sines.
# Orientation R(t) = Rz(psi) Ry(theta); everything below is written out by hand, without
# the module's quaternion helpers, so the module is checked against a second derivation.
# ---------------------------------------------------------------------------------------
W = 2 * math.pi                                   # 1 Hz
J_AMP, J_FREQ = 0.3, np.linspace(0.5, 1.0, 16)    # joints: 0.3 sin(2 pi f t + phase)
J_PHASE = np.linspace(0.0, 3.0, 16)


def analytic_frames(t):
    """(F, 57) frames with exactly consistent velocities at times t (F,)."""
    F = len(t)
    pos = np.stack([0.8 * t, 0.1 * np.sin(0.5 * W * t), 0.5 + 0.05 * np.sin(W * t)], 1)
    vel_w = np.stack([0.8 + 0 * t, 0.05 * W * np.cos(0.5 * W * t), 0.05 * W * np.cos(W * t)], 1)
    th, th_d = 0.3 * np.sin(W * t), 0.3 * W * np.cos(W * t)                       # pitch
    ps, ps_d = 0.4 * t + 0.2 * np.sin(0.5 * W * t), 0.4 + 0.1 * W * np.cos(0.5 * W * t)  # yaw
    # q = q_z(psi) q_y(theta) = (-sz sy, cz sy, sz cy, cz cy) with s., c. of the half angles
    sz, cz, sy, cy = np.sin(ps / 2), np.cos(ps / 2), np.sin(th / 2), np.cos(th / 2)
    quat = np.stack([-sz * sy, cz * sy, sz * cy, cz * cy], 1)
    Rz = np.zeros((F, 3, 3))
    Rz[:, 0, 0], Rz[:, 0, 1], Rz[:, 1, 0], Rz[:, 1, 1], Rz[:, 2, 2] = (
        np.cos(ps), -np.sin(ps), np.sin(ps), np.cos(ps), 1)
    Ry = np.zeros((F, 3, 3))
    Ry[:, 0, 0], Ry[:, 0, 2], Ry[:, 2, 0], Ry[:, 2, 2], Ry[:, 1, 1] = (
        np.cos(th), np.sin(th), -np.sin(th), np.cos(th), 1)
    R = Rz @ Ry
    lin_b = np.einsum("fji,fj->fi", R, vel_w)                                      # R^T v_w
    # omega_w = psi_d z + theta_d Rz y  ->  omega_b = R^T omega_w = (-psi_d s_th, th_d, psi_d c_th)
    ang_b = np.stack([-ps_d * np.sin(th), th_d, ps_d * np.cos(th)], 1)
    arg = W * J_FREQ * t[:, None] + J_PHASE
    jp, jv = J_AMP * np.sin(arg), J_AMP * W * J_FREQ * np.cos(arg)                 # (F, 16)
    jp[:, md.WHEEL_JOINTS] += 3.0 * t[:, None]                                     # wheels roll
    jv[:, md.WHEEL_JOINTS] += 3.0
    wheel_b = np.tile([0.35, 0.25, -0.5], 4) + 0.01 * np.sin(W * t)[:, None]      # (F, 12)
    return np.concatenate([pos, quat, jp, lin_b, ang_b, jv, wheel_b], 1)


def analytic_clip(h=0.01, duration=1.0, loop="Clamp", name="analytic"):
    t = np.arange(round(duration / h) + 1) * h
    return md.Clip(name, analytic_frames(t), h, loop, 1.0)


def constant_clip(name, height=0.5, weight=1.0, F=11, h=0.02, loop="Clamp", joint_rate=0.0):
    """Standing still at `height`, leg joints moving at a constant rate (rad/s)."""
    fr = np.zeros((F, md.FRAME_DIM))
    fr[:, 2], fr[:, 6] = height, 1.0                                 # identity quaternion
    fr[:, S["joint_pos"]] = joint_rate * (np.arange(F) * h)[:, None]
    fr[:, S["joint_vel"]] = joint_rate
    return md.Clip(name, fr, h, loop, weight)


def max_vel_error(clip):
    fd = md.finite_difference_velocities(clip)
    return max(np.abs(clip.frames[:, S[k]] - fd[k]).max() for k in md.VELOCITY_KEYS)


# ---------------------------------------------------------------------------------------
# File format
# ---------------------------------------------------------------------------------------
def test_save_load_round_trip_is_exact(tmp_path):
    clip = analytic_clip(h=0.02)
    clip.frames[:, S["wheel_pos_b"]] += np.random.default_rng(0).normal(size=(51, 12))
    clip.weight, clip.loop_mode = 0.1 + 0.2, "Wrap"                 # 0.30000000000000004
    back = md.load_clip(md.save_clip(clip, tmp_path / "c.json"))
    assert np.array_equal(back.frames, clip.frames) and back.frames.dtype == np.float64
    assert (back.frame_duration, back.loop_mode, back.weight, back.layout) == (
        0.02, "Wrap", 0.30000000000000004, "aow")
    assert back.name == str(tmp_path / "c.json")


def good_json():
    fr = analytic_clip(h=0.1).frames                                 # 11 frames
    return {"LoopMode": "Clamp", "FrameDuration": 0.1, "MotionWeight": 2.0, "Frames": fr.tolist()}


def set_frame(k, c, value):
    def edit(d):
        d["Frames"][k][c] = value
    return edit


# (case, how to break a good file, substrings the error must contain besides the file name)
MALFORMED = [
    ("missing_key", lambda d: d.pop("FrameDuration"), ["FrameDuration", "missing key"]),
    ("wrong_columns", lambda d: d.update(Frames=[r[:56] for r in d["Frames"]]),
     ["Frames, frame 0", "56 columns", "expected 57"]),
    ("ragged", lambda d: d["Frames"][3].pop(), ["Frames, frame 3", "56 columns", "ragged"]),
    ("nan", set_frame(2, 10, float("nan")), ["Frames, frame 2", "column 10", "NaN"]),
    ("inf", set_frame(4, 30, float("inf")), ["Frames, frame 4", "column 30", "inf"]),
    ("not_a_number", set_frame(5, 8, "0.1"), ["Frames, frame 5", "column 8", "not a number"]),
    ("non_unit_quat", lambda d: d["Frames"][1].__setitem__(slice(3, 7), [0, 0, 0, 0.9]),
     ["Frames, frame 1", "quaternion", "0.900000"]),
    ("one_frame", lambda d: d.update(Frames=d["Frames"][:1]), ["Frames", "1 frame", "at least 2"]),
    ("zero_duration", lambda d: d.update(FrameDuration=0), ["FrameDuration", "> 0", "got 0"]),
    ("text_duration", lambda d: d.update(FrameDuration="0.1"), ["FrameDuration", "'0.1'"]),
    ("loop_mode", lambda d: d.update(LoopMode="Loop"), ["LoopMode", "'Loop'", "Wrap"]),
    ("negative_weight", lambda d: d.update(MotionWeight=-1.0), ["MotionWeight", ">= 0"]),
    ("row_not_list", lambda d: d["Frames"].__setitem__(6, 3.0), ["Frames, frame 6", "list"]),
]


@pytest.mark.parametrize("case,edit,expected", MALFORMED, ids=[m[0] for m in MALFORMED])
def test_malformed_file_names_file_field_and_frame(tmp_path, case, edit, expected):
    data = good_json()
    edit(data)
    path = tmp_path / f"bad_{case}.json"
    path.write_text(json.dumps(data))                                # NaN/inf as NaN/Infinity
    with pytest.raises(md.MotionFileError) as err:
        md.load_clip(path)
    msg = str(err.value)
    assert msg.startswith(f"{path}: ") and all(s in msg for s in expected), msg


def test_invalid_json_and_wrong_top_level(tmp_path):
    bad = tmp_path / "truncated.json"
    bad.write_text('{"LoopMode": "Wrap",\n"Frames": [[1, 2')
    with pytest.raises(md.MotionFileError, match=r"truncated\.json: JSON: invalid JSON at line 2"):
        md.load_clip(bad)
    bad.write_text("[1, 2, 3]")
    with pytest.raises(md.MotionFileError, match="truncated.json: JSON: .*one JSON object"):
        md.load_clip(bad)


def test_nothing_is_repaired(tmp_path):
    # |q| = 1.0005 is within the 1e-3 tolerance: accepted, and kept exactly as written
    data = good_json()
    data["Frames"][0][3:7] = [0.0, 0.0, 0.0, 1.0005]
    path = tmp_path / "slightly_long_quat.json"
    path.write_text(json.dumps(data))
    assert md.load_clip(path).frames[0, 6] == 1.0005
    assert md.load_clip(path).weight == 2.0
    data.pop("MotionWeight")                                          # optional: default 1.0
    path.write_text(json.dumps(data))
    assert md.load_clip(path).weight == 1.0


def test_check_command_exit_status(tmp_path):
    good = md.save_clip(analytic_clip(h=0.1), tmp_path / "good.json")
    data = good_json()
    data["LoopMode"] = "Bounce"
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(data))
    script = str(ROOT / "motion_data.py")
    ok = subprocess.run([sys.executable, script, "check", str(good)], capture_output=True, text=True)
    assert ok.returncode == 0 and ok.stdout.startswith(f"OK   {good}: 11 frames, 1.000 s"), ok.stdout
    both = subprocess.run([sys.executable, script, "check", str(good), str(bad)],
                          capture_output=True, text=True)
    lines = both.stdout.splitlines()
    assert both.returncode == 1 and len(lines) == 2
    assert lines[1].startswith(f"BAD  {bad}: LoopMode") and "'Bounce'" in lines[1]


def test_reverse_command_writes_a_valid_clamp_file(tmp_path):
    src = md.save_clip(analytic_clip(h=0.05, loop="Wrap"), tmp_path / "stand_up.json")
    out = tmp_path / "sit_down.json"
    res = subprocess.run([sys.executable, str(ROOT / "motion_data.py"), "reverse", str(src), str(out)],
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stdout + res.stderr
    clip = md.load_clip(out)
    assert clip.loop_mode == "Clamp"
    assert np.array_equal(clip.frames, md.reverse(md.load_clip(src)).frames)


def test_module_core_does_not_import_torch():
    code = f"import sys; sys.path.insert(0, {str(ROOT)!r}); import motion_data; print('torch' in sys.modules)"
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert res.stdout.strip() == "False", res.stdout + res.stderr


# ---------------------------------------------------------------------------------------
# Interpolation
# ---------------------------------------------------------------------------------------
def test_frames_come_back_exactly_at_frame_times():
    clip = analytic_clip(h=0.01)                                      # 101 frames, T = 1 s
    got = md.frame_at(clip, np.arange(101) * 0.01)                    # 0.01 k is not exact in binary
    assert np.array_equal(got, clip.frames)
    assert np.array_equal(md.frame_at(clip, 1.0), clip.frames[-1])   # Clamp: t = T is the last frame
    clip.loop_mode = "Wrap"
    assert np.array_equal(md.frame_at(clip, 1.0), clip.frames[0])    # Wrap: t = T is frame 0 again


def test_halfway_joints_are_the_mean_and_resample_keeps_frames():
    clip = analytic_clip(h=0.01)
    mid = md.frame_at(clip, (np.arange(100) + 0.5) * 0.01)           # (100, 57)
    mean = 0.5 * (clip.frames[:-1] + clip.frames[1:])
    assert np.allclose(mid[:, S["joint_pos"]], mean[:, S["joint_pos"]], rtol=0, atol=1e-12)
    assert np.allclose(mid[:, S["joint_vel"]], mean[:, S["joint_vel"]], rtol=0, atol=1e-12)
    # dt = 0.02 = 2 frames: the resampled clip is every other frame, T = 1 s -> 51 frames
    res = md.resample(clip, 0.02)
    assert res.frame_duration == 0.02 and np.array_equal(res.frames, clip.frames[::2])


def two_frame_clip(q0, q1):
    fr = np.zeros((2, md.FRAME_DIM))
    fr[0, 3:7], fr[1, 3:7] = q0, q1
    return md.Clip("two", fr, 0.1, "Clamp", 1.0)


def test_slerp_matches_closed_forms():
    # identity -> 90 deg about z: at fraction u the rotation is 90 u deg about z,
    # quaternion (0, 0, sin(45u deg), cos(45u deg)): u = 1/2 -> 22.5 deg, u = 1/4 -> 11.25 deg
    clip = two_frame_clip([0, 0, 0, 1], [0, 0, math.sin(math.pi / 4), math.cos(math.pi / 4)])
    for u, half in ((0.5, math.pi / 8), (0.25, math.pi / 16)):
        q = md.frame_at(clip, 0.1 * u)[3:7]
        assert np.allclose(q, [0, 0, math.sin(half), math.cos(half)], atol=1e-12)
    # any two unit quaternions with q0 . q1 > 0: the midpoint is (q0 + q1) / |q0 + q1|
    # (sin(theta/2)/sin(theta) = 1/(2 cos(theta/2)) and |q0 + q1| = 2 cos(theta/2))
    a, b = math.radians(40) / 2, math.radians(100) / 2
    q0 = np.array([math.sin(a), 0, 0, math.cos(a)])                   # 40 deg about x
    q1 = np.array([math.sin(b) / math.sqrt(2), math.sin(b) / math.sqrt(2), 0, math.cos(b)])
    expect = (q0 + q1) / np.linalg.norm(q0 + q1)
    assert np.allclose(md.frame_at(two_frame_clip(q0, q1), 0.05)[3:7], expect, atol=1e-12)
    # -q1 is the same rotation: slerp takes the short arc and gives the same midpoint
    assert np.allclose(md.frame_at(two_frame_clip(q0, -q1), 0.05)[3:7], expect, atol=1e-12)


def test_wrap_and_clamp_beyond_the_ends():
    fr = np.zeros((5, md.FRAME_DIM))
    fr[:, 6] = 1.0
    fr[:, 7] = [0.0, 1.0, 4.0, 9.0, 16.0]                            # LF_HAA, one value per frame
    wrap = md.Clip("w", fr, 0.1, "Wrap", 1.0)                        # T = (5 - 1) 0.1 = 0.4 s
    clamp = md.Clip("c", fr, 0.1, "Clamp", 1.0)
    q = lambda clip, t: md.frame_at(clip, t)[7]
    # t = 0.45: Wrap -> 0.05, halfway between frames 0 and 1 = 0.5; Clamp -> last frame = 16
    assert math.isclose(q(wrap, 0.45), 0.5) and q(clamp, 0.45) == 16.0
    # t = -0.05: Wrap -> 0.35, halfway between frames 3 and 4 = 12.5; Clamp -> frame 0 = 0
    assert math.isclose(q(wrap, -0.05), 12.5) and q(clamp, -0.05) == 0.0
    # three cycles on: t = 3 * 0.4 + 0.25 -> 0.25, between frames 2 and 3 at 1/2 -> 6.5
    assert math.isclose(q(wrap, 1.45), 6.5, abs_tol=1e-9)


# ---------------------------------------------------------------------------------------
# Velocities and time reversal
# ---------------------------------------------------------------------------------------
# Tolerance: the central difference errs by h^2/6 |x'''|, the 3-point one-sided one at the
# ends by h^2/3 |x'''|. The fastest signals are the pitch and a joint, 0.3 sin(2 pi t):
# |x'''| <= 0.3 (2 pi)^3 = 74.4, so with h = 0.01 the end error is about 1e-4 / 3 * 74.4
# = 2.5e-3 rad/s (measured here: 2.51e-3, at an end, in the angular velocity; inside 1.3e-3).
# TOL = 5e-3 leaves a factor 2; the velocities themselves are O(1).
TOL = 5e-3


def test_finite_differences_match_the_analytic_velocities():
    err = max_vel_error(analytic_clip(h=0.01))
    assert err < TOL, err
    # second order: halving h cuts the error by about 4 (more than 3 asserted)
    assert max_vel_error(analytic_clip(h=0.02)) > 3 * max_vel_error(analytic_clip(h=0.01))


def test_reverse_twice_is_identity_and_velocities_follow_the_reversed_positions():
    clip = analytic_clip(h=0.01, loop="Wrap")
    rev = md.reverse(clip)
    assert rev.loop_mode == "Clamp" and rev.num_frames == clip.num_frames
    assert np.array_equal(md.reverse(rev).frames, clip.frames)
    assert np.array_equal(rev.frames[:, S["wheel_pos_b"]], clip.frames[::-1, S["wheel_pos_b"]])
    assert max_vel_error(rev) < TOL
    # the bug to avoid: reversed order with the old velocities. It is off by ~2 |v| ~ 1
    stale = md.Clip("stale", clip.frames[::-1].copy(), 0.01, "Clamp", 1.0)
    assert max_vel_error(stale) > 100 * TOL


# ---------------------------------------------------------------------------------------
# phi and the sampler
# ---------------------------------------------------------------------------------------
def test_phi_of_hand_set_frames():
    fr = np.zeros((2, md.FRAME_DIM))
    fr[:, 2] = 0.55                                                   # base height on flat ground
    fr[:, S["joint_pos"]] = np.arange(16) * 0.1
    fr[:, S["lin_vel_b"]] = [1.0, 2.0, 3.0]
    fr[:, S["joint_vel"]] = -np.arange(16)
    fr[:, S["wheel_pos_b"]] = np.arange(12) + 100
    fr[0, 3:7] = [0, 0, 0, 1]                                          # identity
    # 90 deg about +y: q = (0, sin 45, 0, cos 45). It turns body x into world (cos 90, 0, -sin 90)
    # = (0, 0, -1): nose down. Gravity (0, 0, -1) in the world is thus the body's +x: (1, 0, 0)
    fr[1, 3:7] = [0, math.sin(math.pi / 4), 0, math.cos(math.pi / 4)]
    p = md.phi_of_frames(fr)
    assert p.shape == (2, 50) and p.dtype == np.float32
    assert np.allclose(p[:, 6], 0.55) and np.allclose(p[:, 0:3], [1, 2, 3])
    assert np.allclose(p[0, 7:10], [0, 0, -1], atol=1e-7)
    assert np.allclose(p[1, 7:10], [1, 0, 0], atol=1e-7)
    # leg joints skip the wheels (indices 3, 7, 11, 15): 0.0 .1 .2 .4 .5 .6 .8 .9 1.0 1.2 1.3 1.4
    assert np.allclose(p[0, 10:22], [0, .1, .2, .4, .5, .6, .8, .9, 1.0, 1.2, 1.3, 1.4])
    assert np.array_equal(p[0, 22:38], -np.arange(16)) and np.array_equal(p[0, 38:50], np.arange(12) + 100)
    assert np.allclose(md.phi_of_frames(fr, ground_height=0.05)[:, 6], 0.5)


def test_sampler_follows_motion_weight():
    import torch
    torch.set_num_threads(1)
    a, b = constant_clip("a.json", 0.5, weight=1.0), constant_clip("b.json", 0.3, weight=3.0)
    sampler = md.MotionSampler([a, b], dt=0.02, seed=1)
    phi_s, phi_s2 = sampler(20000)
    assert phi_s.shape == phi_s2.shape == (20000, 50) and phi_s.dtype == torch.float32
    # P(b) = 3 / (1 + 3) = 0.75; the share of 20000 draws has std sqrt(.75 .25 / 20000) = 0.0031:
    # 0.015 is about 5 std
    share_b = (phi_s[:, 6] < 0.4).double().mean().item()
    assert abs(share_b - 0.75) < 0.015, share_b
    share_frames = (sampler.sample_frames(20000)[:, 2] < 0.4).mean()
    assert abs(share_frames - 0.75) < 0.015
    # a clip of weight 0 is never drawn
    only_b = md.MotionSampler([constant_clip("a.json", 0.5, weight=0.0), b], seed=2)
    assert (only_b.sample(5000)[0][:, 6] < 0.4).all()
    with pytest.raises(ValueError, match="MotionWeight 0.*a.json, b.json"):
        md.MotionSampler([constant_clip("a.json", weight=0.0), constant_clip("b.json", weight=0.0)])


def test_sampler_next_state_is_one_step_later():
    # leg joints at 2 rad/s: phi(s') - phi(s) in the leg-position columns is 2 * 0.02 = 0.04
    clip = constant_clip("ramp.json", F=26, h=0.02, joint_rate=2.0)   # T = 0.5 s, Clamp
    phi_s, phi_s2 = md.MotionSampler([clip], dt=0.02, seed=0).sample(1000)
    step = (phi_s2 - phi_s)[:, 10:22].numpy()
    assert np.allclose(step, 0.04, atol=1e-5)                          # float32 of values <= 1
    # Clamp start times stop at T - dt, so s' never runs into the held end (step would be 0)
    assert phi_s[:, 10].max().item() <= 2.0 * (0.5 - 0.02) + 1e-5
    with pytest.raises(ValueError, match="short.json: lasts 0.0100 s, shorter than one step"):
        md.MotionSampler([constant_clip("short.json", F=2, h=0.01)], dt=0.02)


# ---------------------------------------------------------------------------------------
# The public files: they load and validate, and cannot become phi of our robot
# ---------------------------------------------------------------------------------------
def public_clip(path: Path, frames: int) -> Path:
    """A pace-like clip in the public layout: trunk 0.45 m high, upright, legs on sines."""
    rows = []
    for k in range(frames):
        legs = [0.1 * math.sin(2 * math.pi * k / frames + j) for j in range(12)]
        rows.append([0.01 * k, 0.0, 0.45, 0.0, 0.0, 0.0, 1.0] + legs)
    path.write_text(json.dumps({"LoopMode": "Wrap", "FrameDuration": 0.01667,
                                "EnableCycleOffsetPosition": True, "Frames": rows}))
    return path


@pytest.mark.parametrize("name,frames", [("dog_pace.txt", 39), ("dog_trot.txt", 33)])
def test_public_files_load_but_phi_is_refused(tmp_path, name, frames):
    path = public_clip(tmp_path / name, frames)
    clip = md.load_clip(path)
    assert clip.layout == "public" and clip.pose_only and clip.frames.shape == (frames, 19)
    assert clip.frame_duration == 0.01667 and clip.loop_mode == "Wrap"
    assert np.allclose(np.linalg.norm(clip.frames[:, 3:7], axis=1), 1, atol=1e-3)
    for refuse in (md.phi_of_clip, md.MotionSampler, md.finite_difference_velocities):
        with pytest.raises(ValueError) as err:
            refuse([clip] if refuse is md.MotionSampler else clip)
        msg = str(err.value)
        assert name in msg and "no velocities" in msg and "no wheels" in msg and "FR FL RR RL" in msg
    with pytest.raises(ValueError, match="pose-only"):
        md.phi_of_frames(clip.frames)
    with pytest.raises(md.MotionFileError, match=f"{name}: Frames, frame 0: has 19 columns, expected 57"):
        md.load_clip(path, layout="aow")
