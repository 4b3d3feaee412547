"""Tests of env_aow.py's rules per task: which ground contacts end an episode, and the style
selector c_s (observation cols 56-59) against the style of the step taken from it.

Robots are placed in a pose by hand, and an independent check (Bullet's closest points, before
the step) says which links the pose puts on the ground. Few robots, in-process worlds.
"""
import math

import numpy as np
import torch

from env_aow import Q0
from test_env import make, set_state, zeros

torch.set_num_threads(1)

HELD = dict(lin_vel=[0, 0, 0], ang_vel=[0, 0, 0], joint_vel=np.zeros(16))
# 180 deg about the base x axis, (x, y, z, w) = (sin 90, 0, 0, cos 90): the legs point up
UPSIDE_DOWN = [1.0, 0.0, 0.0, 0.0]
# kneeling: thighs straight down (HFE 0), shanks folded back up (KFE pi), wheels in the air
KNEEL = Q0.copy()
KNEEL[[1, 5, 9, 13]], KNEEL[[2, 6, 10, 14]] = 0.0, math.pi
THIGH_LINKS = {1, 5, 9, 13}                   # Bullet link i: the child of joint i (the HFEs')


def links_near_ground(env, i, within=0.005):
    """Bullet links of robot i (-1: the base) closer than `within` m to the plane."""
    (w,) = env.worlds
    points = w.p.getClosestPoints(w.bodies[i], int(w.grounds[0]), within)
    return {pt[3] for pt in points}


def test_trunk_contact_ends_every_task_a_thigh_on_the_ground_all_but_the_stand_up():
    env = make(n=6, weights=(1, 1, 1))
    env.reset()
    (w,) = env.worlds
    assert w.tasks.tolist() == [0, 0, 1, 1, 2, 2]                  # walk, duck, stand-up x 2
    actions = zeros(env)
    for i in (0, 2, 4):
        # on its back: the box (half height 0.24 / 2 = 0.12 m) 1 mm above the plane
        set_state(env, i, base_pos=[0, 0, 0.121], base_quat=UPSIDE_DOWN, joint_pos=Q0, **HELD)
        assert links_near_ground(env, i) == {-1}                    # the trunk alone
    for i in (1, 3, 5):
        # kneeling, base level: thigh capsule bottom at 0.1425 + 0.2 / 2 + 0.045 = 0.2875 m below
        # the hip, the base at 0.289: thighs 1.5 mm above the plane, the box 0.289 - 0.12 = 0.169
        set_state(env, i, base_pos=[0, 0, 0.289], base_quat=[0, 0, 0, 1], joint_pos=KNEEL, **HELD)
        assert links_near_ground(env, i) == THIGH_LINKS
        # actions that hold the pose (q0 + 0.5 a = KNEEL; the KFE's 7.9 < clip 10): zero actions
        # would swing the folded shanks past the joint-velocity limit within the step
        actions[i] = torch.from_numpy((KNEEL - Q0) / env.cfg.control.action_scale)
    _, _, done, ex = env.step(actions)
    assert ex["state"]["leg_contact"].tolist() == [False, True] * 3  # seen on the thighs
    # the trunk ends walk, duck and stand-up; a thigh ends walk and duck, not the stand-up
    assert done.tolist() == [True, True, True, True, True, False]
    assert not ex["time_outs"].any()                                # failures, not time-outs
    # and nothing else ended them: no joint too fast, no blow-up, no table touched
    assert ex["episode"]["too_fast"].tolist() == [0.0] * 5 and ex["blowups"] == 0
    assert not ex["state"]["table_contact"].any()
    env.close()


def test_the_selector_in_the_observation_is_the_style_of_the_step_taken_from_it():
    # walk, duck, stand-up; a walking prefix of 0.1 s = 5 steps, the sit command 0.2 s = 10 steps
    # after it (step 15), episodes of 0.5 s = 25 steps: step 25 starts a new episode
    env = make(n=3, weights=(1, 1, 1), walk_prefix_s=(0.1, 0.1), sit_time_s=(0.2, 0.2),
               sit_buffer_s=0.1, episode_s=0.5)
    obs = env.reset()
    styles, dones = [], []
    for _ in range(30):
        selector = obs[:, 56:60].clone()                            # c_s the policy acts on
        obs, _, done, ex = env.step(zeros(env))
        # one-hot (scale 1) of exactly the style the transition is filed and scored under, in
        # the order of STYLE_NAMES (walk, duck, stand, sit)
        assert torch.equal(selector, torch.nn.functional.one_hot(ex["style"], 4).float())
        styles.append(ex["style"].tolist())
        dones.append(done.tolist())
    walk, duck, standup = zip(*styles)
    assert list(walk) == [0] * 30
    assert list(duck) == [0] * 5 + [1] * 20 + [0] * 5              # prefix, duck; the new prefix
    assert list(standup) == [0] * 5 + [2] * 10 + [3] * 10 + [0] * 5  # prefix, stand, sit; anew
    assert [t for t, d in enumerate(dones) if any(d)] == [24] and dones[24] == [True] * 3  # time-outs
    env.close()
