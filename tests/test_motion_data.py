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
from dataclasses import replace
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
    # full-mantissa floats; 0.1 m keeps the wheels within MotionSettings.max_wheel_reach
    clip.frames[:, S["wheel_pos_b"]] += 0.1 * np.random.default_rng(0).normal(size=(51, 12))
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
    ("negative_weight", lambda d: d.update(MotionWeight=-1.0), ["MotionWeight", "> 0", "-1.0"]),
    ("zero_weight", lambda d: d.update(MotionWeight=0), ["MotionWeight", "> 0", "got 0"]),
    ("nan_weight", lambda d: d.update(MotionWeight=float("nan")), ["MotionWeight", "finite", "nan"]),
    ("text_weight", lambda d: d.update(MotionWeight="1"), ["MotionWeight", "'1'"]),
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


def robot_clip(path):
    """A clip our robot can make (`check` applies clip_physics.check_physics too): the committed duck."""
    return md.save_clip(md.load_clip(ROOT / "data" / "duck.json"), path)


def test_check_command_exit_status(tmp_path):
    good = robot_clip(tmp_path / "good.json")
    data = good_json()
    data["LoopMode"] = "Bounce"
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(data))
    script = str(ROOT / "motion_data.py")
    ok = subprocess.run([sys.executable, script, "check", str(good)], capture_output=True, text=True)
    assert ok.returncode == 0 and ok.stdout.startswith(f"OK   {good}: 371 frames, 7.400 s"), ok.stdout
    both = subprocess.run([sys.executable, script, "check", str(good), str(bad)],
                          capture_output=True, text=True)
    lines = both.stdout.splitlines()
    assert both.returncode == 1 and len(lines) == 2
    assert lines[1].startswith(f"BAD  {bad}: LoopMode") and "'Bounce'" in lines[1]
    spin = md.load_clip(good)                         # well formed, but spinning at 5 rad/s (> 2)
    spin.frames[:, md.FRAME_SLICES["ang_vel_b"].stop - 1] = 5.0       # level base: base z = world z
    md.save_clip(spin, tmp_path / "spin.json")
    out = subprocess.run([sys.executable, script, "check", str(tmp_path / "spin.json")], capture_output=True, text=True)
    assert out.returncode == 1 and out.stdout.startswith(f"BAD  {tmp_path / 'spin.json'}: yaw rate, frame 0"), out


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
# One definition of a valid clip: `check`, load_clip and MotionSampler refuse the same files
# ---------------------------------------------------------------------------------------
SCRIPT = str(ROOT / "motion_data.py")


def run_cli(*args):
    return subprocess.run([sys.executable, SCRIPT, *map(str, args)], capture_output=True, text=True)


def raw_clip(path, data):
    """The file's content as a Clip, not validated: what training would get without load_clip."""
    return md.Clip(str(path), np.array(data["Frames"], dtype=np.float64), data["FrameDuration"],
                   data["LoopMode"], data.get("MotionWeight", 1.0))


# the files a user measured passing `check` and then failing in training, or passing both
REPORTED = [
    ("3_frames_over_2us", lambda d: d.update(Frames=d["Frames"][:3], FrameDuration=1e-6),
     "FrameDuration", ["1e-06 s", "outside [0.001, 1] s", "frame_duration_range"]),
    ("weight_0", lambda d: d.update(MotionWeight=0), "MotionWeight", ["> 0", "got 0"]),
    ("height_1e30", set_frame(4, 2, 1e30), "Frames, frame 4",
     ["base height (column 2) is 1e+30 m", "outside [-1, 5] m", "base_height_range"]),
]


@pytest.mark.parametrize("case,edit,field,expected", REPORTED, ids=[r[0] for r in REPORTED])
def test_reported_clips_are_refused_by_check_load_and_sampler_alike(tmp_path, case, edit, field, expected):
    data = good_json()
    edit(data)
    path = tmp_path / f"{case}.json"
    path.write_text(json.dumps(data))
    res = run_cli("check", path)
    assert res.returncode == 1 and res.stderr == "", res.stdout + res.stderr
    line, = res.stdout.splitlines()
    assert line.startswith(f"BAD  {path}: {field}: ") and all(s in line for s in expected), line
    with pytest.raises(md.MotionFileError) as err:
        md.load_clip(path)
    assert f"BAD  {err.value}" == line and err.value.file == str(path)
    # the sampler, handed the file's content without load_clip, refuses it with the same words
    with pytest.raises(md.MotionFileError) as err2:
        md.MotionSampler([raw_clip(path, data)])
    assert str(err2.value) == str(err.value)


def frames_with(k, cols, values, F=11):
    """good_json's frames (the first F, repeated if F > 11) with frame k's columns set."""
    fr = np.array(good_json()["Frames"])
    fr = np.concatenate([fr] * (F // len(fr) + 1))[:F]
    fr[k, cols] = values
    return fr.tolist()


TAU = 2 * math.pi
# (case, file edit, None = accepted or the substrings of the refusal). Each range of
# MotionSettings at its edge: the bound itself is accepted, a little beyond it refused.
RANGES = [
    ("frame_duration_min", lambda d: d.update(FrameDuration=1e-3, Frames=frames_with(0, [], [], F=21)), None),
    ("frame_duration_below", lambda d: d.update(FrameDuration=0.99e-3, Frames=frames_with(0, [], [], F=21)),
     ["FrameDuration: is 0.00099 s", "frame_duration_range"]),
    ("frame_duration_max", lambda d: d.update(FrameDuration=1.0), None),
    ("frame_duration_above", lambda d: d.update(FrameDuration=1.001), ["FrameDuration: is 1.001 s"]),
    # duration T = (F - 1) FrameDuration against one policy step dt = 0.02 s, both loop modes
    ("one_step_long", lambda d: d.update(FrameDuration=0.01, Frames=d["Frames"][:3]), None),
    ("shorter_than_a_step", lambda d: d.update(FrameDuration=0.01, Frames=d["Frames"][:2]),
     ["Frames: 2 frames", "= 0.01 s", "shorter than one policy step dt = 0.02 s"]),
    ("wrap_shorter_than_a_step", lambda d: d.update(FrameDuration=0.01, Frames=d["Frames"][:2],
                                                    LoopMode="Wrap"), ["shorter than one policy step"]),
    ("tiny_weight", lambda d: d.update(MotionWeight=1e-300), None),
    ("inf_weight", lambda d: d.update(MotionWeight=float("inf")), ["MotionWeight", "finite", "inf"]),
    ("height_min", set_frame(3, 2, -1.0), None),
    ("height_below", set_frame(3, 2, -1.001), ["Frames, frame 3", "base height", "-1.001 m"]),
    ("height_max", set_frame(3, 2, 5.0), None),
    ("height_above", set_frame(3, 2, 5.001), ["Frames, frame 3", "base height", "5.001 m"]),
    ("height_in_mm", set_frame(0, 2, 640.0), ["Frames, frame 0", "640 m"]),
    # speeds are norms of the 3-vectors: (15, 15, 0) is 21.2 m/s though each part is < 20
    ("lin_speed_max", lambda d: d.update(Frames=frames_with(5, slice(23, 26), [12.0, 16.0, 0.0])), None),
    ("lin_speed_above", lambda d: d.update(Frames=frames_with(5, slice(23, 26), [20.001, 0, 0])),
     ["Frames, frame 5", "base linear speed |columns 23-25| is 20.001 m/s, above 20 m/s", "max_lin_speed"]),
    ("lin_speed_norm", lambda d: d.update(Frames=frames_with(5, slice(23, 26), [15.0, 15.0, 0.0])),
     ["Frames, frame 5", "21.2132 m/s"]),
    ("ang_speed_max", lambda d: d.update(Frames=frames_with(6, slice(26, 29), [0.0, 0.0, -50.0])), None),
    ("ang_speed_above", lambda d: d.update(Frames=frames_with(6, slice(26, 29), [0, 0, -50.001])),
     ["Frames, frame 6", "base angular speed |columns 26-28| is 50.001 rad/s", "max_ang_speed"]),
    ("ang_speed_in_deg", lambda d: d.update(Frames=frames_with(6, slice(26, 29), [0, 84.2, 0])),
     ["Frames, frame 6", "84.2 rad/s"]),
    ("joint_speed_max", lambda d: d.update(Frames=frames_with(2, [29, 32], [100.0, -100.0])), None),
    ("joint_speed_above", set_frame(2, 30, 100.001),
     ["Frames, frame 2", "LF_HFE velocity (column 30) is 100.001 rad/s, outside +-100", "max_joint_speed"]),
    ("wheel_speed_above", set_frame(2, 32, -100.001), ["Frames, frame 2", "LF_WHEEL velocity (column 32)"]),
    ("leg_angle_max", lambda d: d.update(Frames=frames_with(1, [8, 21], [TAU, -TAU])), None),
    ("leg_angle_above", set_frame(1, 21, -TAU - 1e-3),
     ["Frames, frame 1", "RH_KFE position (column 21) is -6.28419 rad, outside +-6.28319", "max_leg_angle"]),
    ("leg_angle_above_plus", set_frame(1, 8, TAU + 1e-3), ["Frames, frame 1", "LF_HFE position (column 8)"]),
    ("leg_angle_in_deg", set_frame(7, 7, 45.0), ["Frames, frame 7", "LF_HAA position (column 7)"]),
    ("wheel_angle_unbounded", set_frame(1, 10, 1000.0), None),   # LF_WHEEL: unwrapped, grows
    # wheel centre distance |(1, 1, 0.5)| = 1.5 exactly
    ("wheel_reach_max", lambda d: d.update(Frames=frames_with(8, slice(54, 57), [1.0, 1.0, -0.5])), None),
    ("wheel_reach_above", lambda d: d.update(Frames=frames_with(8, slice(54, 57), [1.0, 1.0, -0.51])),
     ["Frames, frame 8", "RH wheel centre's distance from the base |columns 54-56| is 1.50336 m, above 1.5 m",
      "max_wheel_reach"]),
]


@pytest.mark.parametrize("case,edit,expected", RANGES, ids=[r[0] for r in RANGES])
def test_plausible_ranges_at_their_edges(tmp_path, case, edit, expected):
    data = good_json()
    edit(data)
    path = tmp_path / f"{case}.json"
    path.write_text(json.dumps(data))
    if expected is None:
        clip = md.load_clip(path)                                    # nothing changed on the way
        assert np.array_equal(clip.frames, np.array(data["Frames"]))
        md.MotionSampler([clip])                                     # and training takes it
        return
    with pytest.raises(md.MotionFileError) as err:
        md.load_clip(path)
    msg = str(err.value)
    assert msg.startswith(f"{path}: ") and all(s in msg for s in expected), msg
    with pytest.raises(md.MotionFileError) as err2:
        md.MotionSampler([raw_clip(path, data)])
    assert str(err2.value) == msg


def test_ranges_are_settings_and_the_sampler_uses_its_own_dt(tmp_path):
    data = good_json()
    data["Frames"][0][2] = 5.5
    path = tmp_path / "on_a_box.json"
    path.write_text(json.dumps(data))
    with pytest.raises(md.MotionFileError, match="base_height_range"):
        md.load_clip(path)
    wide = replace(md.SETTINGS, base_height_range=(-1.0, 6.0))
    clip = md.load_clip(path, settings=wide)
    assert clip.frames[0, 2] == 5.5
    md.MotionSampler([clip], settings=wide)                         # the sampler follows them
    with pytest.raises(md.MotionFileError, match="base_height_range"):
        md.MotionSampler([clip])
    # a clip of T = 0.04 s: one step of 0.02 s fits, one of 0.05 s does not, named so
    clip = constant_clip("two_steps.json", F=3, h=0.02)
    md.MotionSampler([clip], dt=0.02)
    with pytest.raises(md.MotionFileError, match=r"two_steps\.json: Frames: .*dt = 0\.05 s"):
        md.MotionSampler([clip], dt=0.05)


def test_public_layout_ranges(tmp_path):
    path = public_clip(tmp_path / "dog_pace.txt", 39)
    data = json.loads(path.read_text())
    data["Frames"][5][18] = 7.0                                      # the last leg angle
    path.write_text(json.dumps(data))
    with pytest.raises(md.MotionFileError, match=r"dog_pace\.txt: Frames, frame 5: leg angle "
                                                 r"\(column 18\) is 7 rad, outside \+-6\.28319"):
        md.load_clip(path)
    data["Frames"][5][18], data["Frames"][9][2] = 0.0, 450.0         # height in mm
    path.write_text(json.dumps(data))
    with pytest.raises(md.MotionFileError, match=r"frame 9: base height \(column 2\) is 450 m"):
        md.load_clip(path)


# ---------------------------------------------------------------------------------------
# The shell: a file that cannot be read or written is one line and exit status 2
# ---------------------------------------------------------------------------------------
def one_line(res, status, starts):
    assert res.returncode == status and res.stderr == "", res.stdout + res.stderr
    line, = res.stdout.splitlines()
    assert line.startswith(starts), line
    return line


def test_check_a_folder_or_a_missing_file(tmp_path):
    missing = tmp_path / "nope.json"
    one_line(run_cli("check", tmp_path), 2, f"BAD  {tmp_path}: file: cannot be read (Is a directory)")
    one_line(run_cli("check", missing), 2, f"BAD  {missing}: file: cannot be read (No such file")
    # several files: one line each, and the unreadable one decides the status
    good = robot_clip(tmp_path / "good.json")
    bad = tmp_path / "weight_0.json"
    bad.write_text(json.dumps({**good_json(), "MotionWeight": 0}))
    res = run_cli("check", good, bad, missing)
    assert res.returncode == 2 and res.stderr == "" and [l[:4] for l in res.stdout.splitlines()] == [
        "OK  ", "BAD ", "BAD "], res.stdout
    # a file that is not text at all is an invalid clip (1), not an unreadable one
    binary = tmp_path / "image.json"
    binary.write_bytes(b"\x89PNG\r\n\x1a\n\xff\xfe")
    one_line(run_cli("check", binary), 1, f"BAD  {binary}: JSON: not UTF-8 text (byte 0)")


def test_reverse_refuses_a_missing_folder_and_creates_nothing(tmp_path):
    src = md.save_clip(analytic_clip(h=0.05), tmp_path / "stand_up.json")
    out = tmp_path / "typo" / "sit_down.json"
    line = one_line(run_cli("reverse", src, out), 2, f"BAD  {out}: file: cannot be written")
    assert f"the folder {str(out.parent)!r} does not exist" in line and "not created" in line
    assert not out.parent.exists()
    with pytest.raises(md.MotionFileError, match="does not exist"):  # the library alike
        md.save_clip(analytic_clip(h=0.05), out)
    one_line(run_cli("reverse", src, tmp_path), 2, f"BAD  {tmp_path}: file: cannot be written (Is a directory)")
    one_line(run_cli("reverse", tmp_path / "nope.json", tmp_path / "x.json"), 2,
             f"BAD  {tmp_path / 'nope.json'}: file: cannot be read (No such file")
    one_line(run_cli("reverse", tmp_path, tmp_path / "x.json"), 2, f"BAD  {tmp_path}: file: cannot be read")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["stand_up.json"]
    # an input that is read but invalid: status 1, like check
    bad = tmp_path / "weight_0.json"
    bad.write_text(json.dumps({**good_json(), "MotionWeight": 0}))
    one_line(run_cli("reverse", bad, tmp_path / "x.json"), 1, f"BAD  {bad}: MotionWeight")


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
    # a clip of weight 0 is refused, like `check` refuses it, even beside a valid one
    with pytest.raises(md.MotionFileError, match=r"^a\.json: MotionWeight: must be a finite number > 0"):
        md.MotionSampler([constant_clip("a.json", 0.5, weight=0.0), b], seed=2)
    # huge weights: the shares still come out (a plain sum of the two would be inf)
    big = md.MotionSampler([constant_clip("a.json", weight=1e308), constant_clip("b.json", weight=1e308)])
    assert np.allclose(big._p, [0.5, 0.5])


def test_sampler_next_state_is_one_step_later():
    # leg joints at 2 rad/s: phi(s') - phi(s) in the leg-position columns is 2 * 0.02 = 0.04
    clip = constant_clip("ramp.json", F=26, h=0.02, joint_rate=2.0)   # T = 0.5 s, Clamp
    phi_s, phi_s2 = md.MotionSampler([clip], dt=0.02, seed=0).sample(1000)
    step = (phi_s2 - phi_s)[:, 10:22].numpy()
    assert np.allclose(step, 0.04, atol=1e-5)                          # float32 of values <= 1
    # Clamp start times stop at T - dt, so s' never runs into the held end (step would be 0)
    assert phi_s[:, 10].max().item() <= 2.0 * (0.5 - 0.02) + 1e-5
    with pytest.raises(md.MotionFileError, match=r"short\.json: Frames: .*= 0\.01 s, shorter "
                                                 r"than one policy step dt = 0\.02 s"):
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
