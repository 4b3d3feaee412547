"""The committed motion clips (data/*.json) and the programs that make them (data/generate.py, data/duck.py).

Every clip must load and validate, and must be something our robot can do: joints inside
the URDF limits, upright and at the right height where it drives, wheels on the ground,
no trunk or leg on the ground and (duck) nothing on the table when the frames are replayed
in a pybullet world of its own. The sit-down clip is the stand-up reversed, with velocities
that match its positions. The duck's kinematics (data/duck.py) are checked against pybullet's,
its optimiser against a closed-form minimum, and short real runs of the recorders against the
files.
"""
import importlib.util
import json
import math
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pybullet as pb
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
import motion_data as md  # noqa: E402
import clip_physics  # noqa: E402

DATA, URDF = ROOT / "data", ROOT / "robot" / "aow.urdf"
WALKS = sorted(DATA.glob("walk_*.json"))


def command_of(path) -> tuple:
    """(vx, yaw) of a walk clip from its name, walk_vx+0.4_yaw-0.8.json."""
    vx, yaw = path.stem.split("_vx")[1].split("_yaw")
    return float(vx), float(yaw)


TURNING = [command_of(p) for p in WALKS if command_of(p)[1] != 0]
CLIPS = WALKS + [DATA / n for n in ("duck.json", "standup.json", "sitdown.json")]
WHEEL_LINKS = {3, 7, 11, 15}                 # the wheel joints' child links = joint indices
WHEEL_RADIUS = 0.1                           # robot/aow.urdf collision sphere
TRUNK_TOP = 0.12                             # robot/aow.urdf base box height 0.24 / 2


def load_generate():
    spec = importlib.util.spec_from_file_location("generate", DATA / "generate.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["generate"] = mod                # dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod


gen = load_generate()
duck = gen.duck                              # data/duck.py, imported by generate.py


def clip(name) -> md.Clip:
    return md.load_clip(DATA / name)


def urdf_limits() -> np.ndarray:
    """(J, 2) lower, upper of every joint in the joint order; +-inf for continuous ones."""
    lim = {}
    for j in ET.parse(URDF).getroot().findall("joint"):
        e = j.find("limit")
        lo, hi = (e.get("lower"), e.get("upper")) if e is not None else (None, None)
        lim[j.get("name")] = (-math.inf if lo is None else float(lo), math.inf if hi is None else float(hi))
    return np.array([lim[n] for n in md.JOINT_NAMES])


def rot(quat):
    """World-from-base rotation matrices, written from the quaternion formula. (F, 4) -> (F, 3, 3)"""
    x, y, z, w = np.moveaxis(quat, -1, 0)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]]).transpose(2, 0, 1)


def wheel_heights(f) -> np.ndarray:
    """World z of the four wheel centres: base z + (R wheel_b)_z. (F, 4)"""
    wb = f[:, md.FRAME_SLICES["wheel_pos_b"]].reshape(-1, 4, 3)
    return f[:, 2:3] + np.einsum("fj,fkj->fk", rot(f[:, 3:7])[:, 2, :], wb)


class Replay:
    """A pybullet DIRECT world of our own: ground plane, the robot, optionally the duck table."""

    def __init__(self, table=False):
        import env_aow
        self.cid = c = pb.connect(pb.DIRECT)
        self.plane = pb.createMultiBody(0, pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=c), physicsClientId=c)
        self.body = pb.loadURDF(str(URDF), physicsClientId=c)
        self.table = None
        if table:
            cfg = env_aow.env_config()
            half = [v / 2 for v in cfg.tasks.table_size]
            self.underside = cfg.tasks.table_clearance
            self.front, self.back = duck.S.table_dist, duck.S.table_dist + cfg.tasks.table_size[0]
            self.table = pb.createMultiBody(0, pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half, physicsClientId=c),
                                            basePosition=[self.front + half[0], 0, self.underside + half[2]],
                                            physicsClientId=c)

    def place(self, f):
        pb.resetBasePositionAndOrientation(self.body, f[0:3].tolist(), f[3:7].tolist(), physicsClientId=self.cid)
        for j in range(16):
            pb.resetJointState(self.body, j, float(f[7 + j]), physicsClientId=self.cid)

    def gaps(self, other, links, reach=0.5):
        """Smallest distance (m) of each link to body `other` (negative: penetrating)."""
        out = {}
        for link in links:
            pts = pb.getClosestPoints(self.body, other, reach, linkIndexA=link, physicsClientId=self.cid)
            out[link] = min((p[8] for p in pts), default=reach)
        return out

    def wheel_centres(self):
        return np.array([pb.getLinkState(self.body, j, computeForwardKinematics=1, physicsClientId=self.cid)[4]
                         for j in sorted(WHEEL_LINKS)])

    def close(self):
        pb.disconnect(self.cid)


@pytest.fixture(scope="module")
def nominal_height():
    """Base height over flat ground in the default pose, by pybullet's forward kinematics."""
    r = Replay()
    f = np.zeros(md.FRAME_DIM)
    f[6], f[7:23] = 1.0, duck.Q0
    r.place(f)
    h = WHEEL_RADIUS - r.wheel_centres()[:, 2].min()
    r.close()
    return h


# ---------------------------------------------------------------------------------------
# Files: present, valid, inside the robot's limits
# ---------------------------------------------------------------------------------------
def test_the_files_the_trainer_looks_for_exist():
    assert len(WALKS) >= 5, "several walk_*.json (one per command)"
    for p in CLIPS:
        assert p.exists(), p


@pytest.mark.parametrize("path", CLIPS, ids=lambda p: p.stem)
def test_clip_loads_validates_and_stays_inside_the_joint_limits(path):
    c = md.load_clip(path)                                     # raises on anything malformed
    # at least 0.8 s: the shortest, the stand-up, is a roll of about 0.5 s and the 0.4 s hold
    assert not c.pose_only and c.frame_duration == pytest.approx(0.02) and c.num_frames >= 40
    q, lim = c.frames[:, md.FRAME_SLICES["joint_pos"]], urdf_limits()
    # Bullet's joint limits are soft: the recorded HAA joints overshoot them by up to 0.027 rad
    # (measured, the stand-up); a clip beyond that was not made by this robot
    assert (q >= lim[:, 0] - 0.03).all() and (q <= lim[:, 1] + 0.03).all(), "a joint outside its URDF limits"
    assert md.phi_of_clip(c).shape == (c.num_frames, md.PHI_DIM)
    clip_physics.check_physics(c)                       # no clamp, wheels that roll, no spin


@pytest.mark.parametrize("path", WALKS + [DATA / "duck.json"], ids=lambda p: p.stem)
def test_driving_clips_are_upright_with_the_wheels_on_the_ground(path):
    f = md.load_clip(path).frames
    gravity_z = md.phi_of_frames(f)[:, md.PHI_SLICES["gravity_b"]][:, 2]
    assert gravity_z.max() < -0.9                              # the trunk within 25 deg of level
    # wheel centres one radius over the ground (the sim's contact sinks < 1 mm): the duck keeps all
    # four there; the walk teacher steps in its turns, a wheel up to 5.2 cm (measured), and the
    # recorder keeps two down in every frame (GenSettings.walk_support), three in 97.5 % or more
    down = (np.abs(wheel_heights(f) - WHEEL_RADIUS) < 0.005).sum(1)          # (F,) wheels on the ground
    if path.stem == "duck":
        assert (down == 4).all()
    else:
        assert (down >= 2).all() and (down >= 3).mean() > 0.95 and wheel_heights(f).max() < WHEEL_RADIUS + 0.06


def test_walk_clips_follow_their_command_and_the_turning_ones_turn():
    # the teacher on the drive: 5 of the 24 turning commands kept (the rest: a leg past 11.25
    # rad/s, off its command or a fall; data/README.md), both ways
    assert len(TURNING) >= 5 and {np.sign(yaw) for _, yaw in TURNING} == {-1.0, 1.0}, TURNING
    for path in WALKS:
        f, (vx, yaw) = md.load_clip(path).frames, command_of(path)
        # the recorder's tolerances: mean base vx within 0.1 m/s, mean yaw rate within 0.1 rad/s
        assert abs(f[:, 23].mean() - vx) <= gen.S.walk_tol_vx, path.name
        assert abs(f[:, 28].mean() - yaw) <= gen.S.walk_tol_yaw, path.name
        assert 0.4 < f[:, 2].min() and f[:, 2].max() < 0.7, path.name        # on its wheels


def test_duck_passes_below_the_table_and_is_nominal_at_both_ends(nominal_height):
    r = Replay(table=True)
    f = clip("duck.json").frames
    r.close()
    x, h = f[:, 0], f[:, 2]
    under = (x + 0.265 > r.front) & (x - 0.265 < r.back)      # trunk (0.53 m long) under the table
    assert under.sum() > 50 and x[-1] > r.back + 0.265         # it goes all the way through
    assert (h[under] + TRUNK_TOP).max() < r.underside         # trunk top below the underside
    assert h.min() < r.underside - TRUNK_TOP
    assert abs(h[0] - nominal_height) < 0.01 and abs(h[-1] - nominal_height) < 0.01


def test_standup_ends_upright_on_the_hind_wheels():
    f = clip("standup.json").frames
    g = md.phi_of_frames(f)[:, md.PHI_SLICES["gravity_b"]]
    # level at the start; at the end base x up within the env's 15 deg of "standing": cos 15 = 0.966
    assert g[0, 2] < -0.99 and g[-1, 0] < -0.966
    w = wheel_heights(f)
    # the last 0.4 s on the hind wheels: one of them down in every frame (the teacher balances,
    # lifting the other by up to 7 cm, measured); a wheel presses at most 1.6 cm into the ground
    # (measured, pushing off: Bullet's soft contact), never 2
    assert (np.abs(w[-20:, 2:] - WHEEL_RADIUS) < 0.01).any(1).all()
    assert w.min() > WHEEL_RADIUS - 0.02
    assert w[-1, :2].min() > 1.0                               # and end high up
    # a roll onto the hind wheels, not a hop (D23): one hind wheel on the ground throughout
    assert gen.hind_lift(f).max() <= gen.S.standup_hop_m


# ---------------------------------------------------------------------------------------
# Replay: place the robot at frames in a pybullet world of our own, look for contacts
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("path", [WALKS[0], WALKS[-1], DATA / "duck.json", DATA / "standup.json"],
                         ids=lambda p: p.stem)
def test_replayed_frames_touch_the_ground_with_wheels_only(path):
    f = md.load_clip(path).frames
    duck = path.stem == "duck"
    r = Replay(table=duck)
    body_links = [-1] + [j for j in range(16) if j not in WHEEL_LINKS]
    try:
        for k in np.linspace(0, len(f) - 1, 25).round().astype(int):
            r.place(f[k])
            ground = r.gaps(r.plane, body_links)
            assert min(ground.values()) > 0.05, (k, ground)     # trunk, thighs, shanks >= 5 cm up
            # the wheel centres of pybullet's kinematics = the frame's wheel_pos_b (the env reads
            # them from Bullet's link states): measured over every frame, to 0.004 m in the duck,
            # 0.017 m in the walk clips, 0.051 m in the stand-up, more where the joints move fast
            # (not explained here); a wrong frame, sign or leg order is off by 0.2 m or more
            wb = np.einsum("ij,kj->ki", rot(f[k:k + 1, 3:7])[0].T, r.wheel_centres() - f[k, 0:3])
            assert np.abs(wb.ravel() - f[k, 45:57]).max() < (0.01 if duck else 0.06)
            if duck:
                table = r.gaps(r.table, [-1] + list(range(16)))
                assert min(table.values()) > 0.0, (k, table)    # nothing touches the table
    finally:
        r.close()


def test_duck_frames_under_the_table_keep_a_gap_to_it():
    f = clip("duck.json").frames
    r = Replay(table=True)
    try:
        gaps = []
        for k in np.flatnonzero((f[:, 0] + 0.265 > r.front) & (f[:, 0] - 0.265 < r.back))[::5]:
            r.place(f[k])
            gaps.append(min(r.gaps(r.table, [-1] + list(range(16))).values()))
    finally:
        r.close()
    # the plan keeps 5 cm (duck_margin); tracking loses < 1 cm of it (measured 5.3 cm left)
    assert min(gaps) > 0.03


# ---------------------------------------------------------------------------------------
# Velocities agree with positions; the sit-down is the stand-up reversed
# ---------------------------------------------------------------------------------------
def test_sitdown_is_the_reversed_standup():
    stand, sit = clip("standup.json"), clip("sitdown.json")
    again = md.reverse(stand)
    assert np.array_equal(sit.frames, again.frames)            # JSON keeps doubles exactly
    assert sit.loop_mode == "Clamp" and sit.frame_duration == stand.frame_duration
    # the seated end of the sit-down is the first frame of the stand-up
    assert np.array_equal(sit.frames[-1, :23], stand.frames[0, :23])


@pytest.mark.parametrize("path", WALKS[:3] + [DATA / "standup.json", DATA / "sitdown.json"], ids=lambda p: p.stem)
def test_teacher_velocities_agree_with_their_positions(path):
    # A teacher's legs move fast (the turning walker's steps, both at the 7.5 rad/s cap), so a
    # central difference over 0.04 s and the sim's velocity at the frame differ by up to the
    # velocities themselves; their regression slope and correlation still say whether the stored
    # velocities are the positions' (measured: slopes 0.98-1.21, correlations 0.77-1.00 per group).
    # Caught: a wrong sign (slope -1), scale (degrees: 57) or joint order (correlation ~0).
    c = md.load_clip(path)
    fd, f = md.finite_difference_velocities(c), c.frames
    groups = {"legs": (fd["joint_vel"][:, md.LEG_JOINTS], f[:, 29:45][:, md.LEG_JOINTS]),
              "wheels": (fd["joint_vel"][:, md.WHEEL_JOINTS], f[:, 29:45][:, md.WHEEL_JOINTS]),
              "lin_vel_b": (fd["lin_vel_b"], f[:, 23:26]), "ang_vel_b": (fd["ang_vel_b"], f[:, 26:29])}
    for name, (x, y) in groups.items():
        x, y = x.ravel(), y.ravel()
        slope, corr = np.dot(x, y) / np.dot(x, x), np.corrcoef(x, y)[0, 1]
        assert 0.8 < slope < 1.4 and corr > 0.6, (name, slope, corr)


@pytest.mark.parametrize("path", [DATA / "duck.json"], ids=lambda p: p.stem)
def test_recorded_velocities_match_their_positions(path):
    # Recorded clips store the sim's own velocities; central differences over h = 0.02 s differ
    # by h^2/6 x''' plus what the PD loop does within a step. Measured: joints 0.12 rad/s max
    # (duck knees while folding), base 0.003 m/s and rad/s; bounds 2.5x and 3x those. Caught:
    # velocities of the wrong sign, scale, frame or joint order, whose errors are the size of
    # the velocities themselves (up to 1 m/s and 0.7 rad/s in these clips).
    c = md.load_clip(path)
    fd = md.finite_difference_velocities(c)
    f = c.frames
    assert np.abs(fd["joint_vel"] - f[:, md.FRAME_SLICES["joint_vel"]]).max() < 0.3
    assert np.abs(fd["lin_vel_b"] - f[:, md.FRAME_SLICES["lin_vel_b"]]).max() < 0.01
    assert np.abs(fd["ang_vel_b"] - f[:, md.FRAME_SLICES["ang_vel_b"]]).max() < 0.01


# ---------------------------------------------------------------------------------------
# data/duck.py and data/generate.py: kinematics against pybullet, the optimiser, short real runs
# ---------------------------------------------------------------------------------------
def test_forward_kinematics_matches_pybullet():
    r = Replay()
    rng = np.random.default_rng(0)
    try:
        for _ in range(5):
            f = np.zeros(md.FRAME_DIM)
            f[6], f[7:23] = 1.0, rng.uniform(-1.5, 1.5, 16)
            r.place(f)
            assert np.allclose(duck.wheel_positions_b(f[7:23]), r.wheel_centres().ravel(), atol=1e-6)
    finally:
        r.close()


def test_leg_ik_inverts_the_forward_kinematics():
    for leg in ("LF", "LH"):
        l = md.LEGS.index(leg)
        hip = duck.hip_position_b(leg)
        x, z = np.array([0.1, -0.2, 0.3]), np.array([-0.54, -0.35, -0.45])
        hfe, kfe, err = duck.leg_ik(leg, x, z)
        q = np.tile(duck.Q0, (3, 1))
        q[:, 4 * l + 1], q[:, 4 * l + 2] = hfe, kfe
        w = duck.wheel_positions_b(q)[:, 3 * l:3 * l + 3]
        assert np.allclose(w[:, 0] - hip[0], x, atol=1e-9) and np.allclose(w[:, 2] - hip[2], z, atol=1e-9)
        assert (err == 0).all()
    # the default pose comes back from its own wheel position: HFE +-0.4, KFE -+0.8
    for l, leg in enumerate(md.LEGS):
        w = duck.wheel_positions_b(duck.Q0)[3 * l:3 * l + 3] - duck.hip_position_b(leg)
        hfe, kfe, _ = duck.leg_ik(leg, np.array(w[0]), np.array(w[2]))
        assert (float(hfe), float(kfe)) == pytest.approx((duck.Q0[4 * l + 1], duck.Q0[4 * l + 2]), abs=1e-9)


def test_optimiser_finds_a_closed_form_minimum():
    # J(z) = sum_i (i + 1) (z_i - c_i)^2 has its minimum at z = c; Adam at lr 0.01 moves about
    # 0.01 per step, so 400 steps cover the distance |c|_inf = 1.5 with room to settle.
    c = np.array([1.5, -0.5, 0.25])
    z, hist = duck.optimise(lambda z: float(np.sum((np.arange(3) + 1) * (z - c) ** 2)), np.zeros(3), 400)
    assert np.allclose(z, c, atol=0.01) and hist[-1] < 1e-3


def test_spline_basis_pins_the_ends_and_sums_to_one_inside():
    B = duck.bspline_basis(151, 16)
    # at t = 0 and T every kept spline is 0; one sample in (u = 0.1 knot gaps) only the edge
    # of knot 2's spline reaches there: (2 - 1.9)^3 / 6 = 1.67e-4, the cubic contact that
    # makes value, slope and curvature start at 0
    assert np.abs(B[0]).max() == 0 and np.abs(B[-1]).max() == 0
    assert np.abs(B[1]).max() == pytest.approx(0.1**3 / 6, rel=1e-9)
    # the 12 kept cubic B-splines sum to 1 where all 4 covering a point are kept (knots 3..12)
    u = np.linspace(0, 15, 151)
    inside = (u >= 4) & (u <= 11)
    assert np.allclose(B[inside].sum(1), 1.0)


@pytest.mark.slow
def test_duck_optimisation_short_run_clears_the_table():
    import env_aow
    prob = duck.DuckProblem(env_aow.env_config())
    z0 = np.zeros(3 * prob.B.shape[1])
    assert prob.terms(z0)["clear"] > 1e4                       # standing tall hits the table
    z, hist = duck.optimise(prob.cost, z0, 40)
    h, q, _ = prob.unpack(z)
    assert hist[-1] < 1e-3 * hist[0]
    # trunk top below the underside (0.62 m) wherever the trunk is within 0.15 m of the table
    assert (h[prob.over] + TRUNK_TOP).max() < prob.table[2]


@pytest.mark.slow
def test_the_shipped_teachers_regenerate_the_committed_clips():
    # Deterministic end to end: the same TorchScript teacher (its mean action) and env give the
    # committed frames back bit for bit (JSON keeps doubles exactly); a change to the env's
    # dynamics or to a teacher shows here first. The stand-up whole, one turning walk clip
    # for its first 0.1 s after the run-up.
    # (its first 0.1 s need not keep to the command on average: the tolerances opened)
    s = gen.GenSettings(walk_record_s=0.1, teacher_walk_commands=(TURNING[0],), walk_tol_vx=9.0, walk_tol_yaw=9.0)
    (c, _), = gen.record_walk_teacher(*gen.load_teacher("walk_teacher"), s)[0]
    committed = clip(gen.walk_name(*TURNING[0])).frames
    assert np.array_equal(c.frames, committed[:c.num_frames]), c.name
    # the shipped stand-up teacher's recording is the committed one, frame for frame
    assert np.array_equal(gen.record_standup(*gen.load_teacher("standup_teacher")).frames, clip("standup.json").frames)


# ---------------------------------------------------------------------------------------
# The teacher recorder (--from-teachers): refuses what it must refuse
# ---------------------------------------------------------------------------------------
def untrained_teacher(preset: str):
    """A freshly initialised actor with the settings a run of `preset` records: it can
    neither stand nor drive. -> (act, config)"""
    from dataclasses import asdict
    import torch
    import multiamp
    from ppo import PPO
    cfg = multiamp.build_config(preset)[0]
    cfg.env = multiamp.full_env(cfg.env)          # as a run's config.json holds it
    agent = PPO(gen.env_aow.NUM_OBS, gen.env_aow.NUM_ACTIONS, 1, cfg.ppo)
    agent.eval_mode()
    return (lambda obs: agent.act_inference(torch.as_tensor(obs))), asdict(cfg)


def test_teacher_recorder_refuses_an_untrained_policy():
    act, config = untrained_teacher("standup_teacher")
    with pytest.raises(gen.RecordError, match="stand-up teacher: (the robot fell|did not stand|a thigh)"):
        gen.record_standup(act, config, gen.GenSettings(standup_max_s=3.0))
    act, config = untrained_teacher("walk_teacher")
    kept, left_out = gen.record_walk_teacher(act, config, gen.GenSettings(
        teacher_walk_commands=((0.8, 0.4),), walk_settle_s=1.0, walk_record_s=1.0))
    assert kept == [] and left_out[0][0] == (0.8, 0.4)
    assert left_out[0][1].startswith(("fell at", "drove vx"))


def test_walk_recorder_refuses_a_clip_with_too_few_wheels_down():
    # the shipped teacher standing still keeps all four wheels down, so asking for five (more
    # than it has) must leave that clip out and say how many were down and when
    s = gen.GenSettings(walk_record_s=0.1, teacher_walk_commands=((0.0, 0.0),), walk_support=5)
    kept, left_out = gen.record_walk_teacher(*gen.load_teacher("walk_teacher"), s)
    assert kept == [] and left_out == [((0.0, 0.0), "4 wheels on the ground at 0.00 s of the recording "
                                                    "(fewer than 5)")]


def test_a_missing_teacher_or_run_is_named(tmp_path):
    with pytest.raises(gen.RecordError, match="no_such_teacher/policy.pt: no such teacher; `make teachers`"):
        gen.load_teacher("no_such_teacher")
    with pytest.raises(gen.RecordError, match="walk_teacher/checkpoint.pt: train it first"):
        gen.ship_teachers(tmp_path)


def test_ship_leaves_the_training_end_table_behind_and_removes_the_previous_one(tmp_path, monkeypatch):
    # the run's eval.json was scored against the clips of before `make data`, so it must not
    # travel; the previous teacher's table in the shipped folder is not this policy's either
    import evaluate
    run = tmp_path / "runs" / "walk_teacher"
    run.mkdir(parents=True)
    (run / "checkpoint.pt").write_bytes(b"new")
    (run / "eval.json").write_text('{"style": "scored against the old clips"}')
    shipped = tmp_path / "policies" / "walk_teacher"
    shipped.mkdir(parents=True)
    (shipped / "eval.json").write_text('{"checkpoint": "the previous teacher"}')

    def export(checkpoint, out_dir):                  # stands in for the TorchScript export
        (out_dir / "policy.pt").write_bytes(checkpoint.read_bytes())
        return out_dir / "policy.pt"
    monkeypatch.setattr(evaluate, "export_policy", export)
    monkeypatch.setattr(gen, "TEACHERS", tmp_path / "policies")
    gen.ship_teachers(tmp_path / "runs", names=("walk_teacher",))
    assert sorted(f.name for f in shipped.iterdir()) == ["policy.pt"]
    assert (shipped / "policy.pt").read_bytes() == b"new"
    assert (run / "eval.json").is_file()              # nothing lost: it stays with its run


def test_score_writes_the_teachers_table_against_the_clips_in_data(tmp_path, monkeypatch):
    # the shipped walk teacher copied alone, its episodes hand-made: one robot whose transitions
    # are the walk clips' own (so each lies at distance 0 from its nearest clip transition, where
    # any other style's clips lie about 1 away), velocity error 0.25 m/s, no fall. Its table
    # replaces a stale one, names the policy without a machine's path, holds the walk row of those
    # records and a style row of the walk alone (the teacher trained the walk task alone)
    import shutil
    import evaluate
    import style_fidelity
    folder = tmp_path / "walk_teacher"
    shutil.copytree(gen.TEACHERS / "walk_teacher", folder)
    (folder / "eval.json").write_text('{"style": {"walk": "stale"}}')
    monkeypatch.setattr(gen, "TEACHERS", tmp_path)
    clips, P = style_fidelity.data_transitions("walk", 0.02), md.PHI_DIM                # (M, 2 P)
    M, asked = len(clips), []

    def episodes(act, config, task, robots, seed, **overrides):
        asked.append((task, robots))
        s = {"phi": clips[:, None, :P], "phi_next": clips[:, None, P:], "base_height": np.full((M, 1), 0.6),
             "style": np.full((M, 1), evaluate.env_aow.AowEnv.STYLE_NAMES.index("walk")),
             "lin_vel_error": np.full((M, 1), 0.25), "ang_vel_error": np.full((M, 1), 0.5),
             "command": np.zeros((M, 1, 3)), "too_fast": np.zeros((M, 1), bool)}
        return s, np.ones((M, 1), bool), np.array([False]), 0.02
    monkeypatch.setattr(evaluate, "skill_episodes", episodes)
    gen.score_teachers(("walk_teacher",), robots=2)
    table = json.loads((folder / "eval.json").read_text())
    assert asked == [("walk", 2)] and table["robots"] == 2 and table["iteration"] == 800
    assert not Path(table["checkpoint"]).is_absolute() and table["checkpoint"].endswith("walk_teacher/policy.pt")
    assert table["walk"]["lin_vel_error_m_s"] == pytest.approx(0.25) and table["walk"]["fall_rate"] == 0.0
    assert list(table["style"]) == ["walk"] and table["style"]["walk"]["transitions"] == min(M, 4000)
    assert table["style"]["walk"]["nn_distance"] == pytest.approx(0.0, abs=1e-3)
    with pytest.raises(gen.RecordError, match="standup_teacher/policy.pt: no such teacher"):
        gen.score_teachers(("standup_teacher",), robots=2)


def test_hind_lift_is_the_lower_hind_wheels_gap_and_moves_with_the_base():
    f = clip("standup.json").frames[:1].copy()                 # at rest on four wheels
    # against this file's own wheel heights: the lower of LH, RH minus the 0.1 m radius
    assert gen.hind_lift(f)[0] == pytest.approx(wheel_heights(f)[0, 2:].min() - WHEEL_RADIUS)
    assert abs(gen.hind_lift(f)[0]) < 0.02                     # resting: about 0
    f[:, 2] += 0.2                                             # the whole robot 0.2 m up
    assert gen.hind_lift(f)[0] == pytest.approx(wheel_heights(f)[0, 2:].min() - WHEEL_RADIUS)
    assert 0.18 < gen.hind_lift(f)[0] < 0.22
