"""Seeing a trained policy: the showcase as a GIF, Fig. 5's sit-down strip, the live viewer.

Paper: Vollenweider et al., arXiv:2203.14912. Sec. III's showcase (walk, duck under the
table, stand up, drive on two wheels, sit down) and Fig. 5's sit-down seen from the side.
evaluate.py's `play`, `play --gui` and `fig5` commands call these; the policy and its env
come from evaluate.load_policy and evaluate.env_for.

  play      robot 0 walks and ducks, robot 1 walks, stands up, drives and sits -> play.gif
  sit_strip frames of one sit-down at STRIP_S after the command, the base's path in pixels
  view      PyBullet's GUI, one robot in real time, keys for the selector and the command
Imports: numpy, torch, pybullet, pillow, env_aow, figures, evaluate.
"""
from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np
import pybullet as pb
import torch

import env_aow
import figures
from env_aow import PHASE_STOOD
from evaluate import EvalError, env_for, export_policy, load_policy

# ========== Fig. 5's view: the sit-down frame by frame, the base's path drawn on it
STRIP_S = (0.0, 0.3, 0.6, 0.9, 1.2, 1.5)               # s after the sit command
STRIP_CAMERA = {"distance": 2.4, "yaw": 0.0, "pitch": 0.0}    # from the side (x right, z up)
STRIP_SIZE = (320, 240)


def sit_strip(path: Path, robots: int = 8, past_limits: bool = False) -> tuple:
    """robots of the policy stand up and are commanded to sit at 5 s; the first whose episode
    runs on to the last frame -> (its frames at STRIP_S after the command, from a side camera
    held where it was then; its base's path from the command on in those frames' pixels
    (n, 2); the path's steps per s; which robot). None if every episode ended before.
    past_limits: the joint-velocity termination off, so that a sit-down it would end is seen."""
    act, config, _ = load_policy(path)
    env = env_for(config, num_envs=robots, seed=7, task_weights=(0.0, 0.0, 1.0), walk_prefix_s=(0.0, 0.0),
                  sit_time_s=(5.0, 5.0), robots_per_world=1,
                  **({"joint_vel_termination": False} if past_limits else {}))
    sit = round(5.0 / env.dt)
    shots = [sit + round(t / env.dt) for t in STRIP_S]
    frames, xyz, cameras, ended = [], [], [], np.zeros(robots, bool)
    try:
        obs = env.reset()
        for step in range(1, shots[-1] + 1):                  # the state after `step` steps
            obs, _, dones, extras = env.step(act(obs))
            base = np.asarray(extras["state"]["base_xyz"], dtype=float)        # (robots, 3)
            ended |= dones.numpy().astype(bool) & (step < shots[-1])
            if step == sit:
                cameras = [{**STRIP_CAMERA, "target": [x, y, 0.45]} for x, y, _ in base]
            if step >= sit:
                xyz.append(base)
            if step in shots:
                frames.append([env.render([k], *STRIP_SIZE, cameras[k])[0] for k in range(robots)])
    finally:
        env.close()
    if ended.all():
        return None
    k = int(np.argmin(ended))
    return ([f[k] for f in frames], env_aow.pixels(np.array(xyz)[:, k], cameras[k], *STRIP_SIZE),
            1.0 / env.dt, k)


# ========== play: a scripted tour of the skills as a GIF, learning-curve plots, TorchScript
def play(path: Path, run_dir: Path) -> str:
    """Robot 0 walks, then ducks under its table; robot 1 walks, stands up, drives on two
    wheels and sits down: every selector change of the paper's showcase, as play.gif."""
    from PIL import Image
    act, config, iteration = load_policy(path)
    # one robot per world: each panel shows its own robot and table only
    env = env_for(config, num_envs=2, seed=7, task_weights=(0.0, 1.0, 1.0), walk_prefix_s=(2.0, 2.0),
                  sit_time_s=(5.0, 5.0), robots_per_world=1)
    frames, obs = [], env.reset()
    finished = torch.zeros(env.num_envs, dtype=torch.bool)
    try:
        for step in range(int(env.cfg.tasks.episode_s / env.dt)):
            obs, _, dones, extras = env.step(act(obs))
            if step % 3 == 0:                                     # ~17 frames per second
                panels = [labelled(image, extras, robot, (step + 1) * env.dt)
                          for robot, image in enumerate(env.render([0, 1]))]
                frames.append(np.concatenate(panels, axis=1))
            finished |= dones
            if finished.all():                                    # both episodes have ended
                break
    finally:
        env.close()
    run_dir.mkdir(parents=True, exist_ok=True)
    gif = run_dir / "play.gif"
    images = [Image.fromarray(f) for f in frames]
    images[0].save(gif, save_all=True, append_images=images[1:], duration=60, loop=0)
    wrote = [f"{gif} ({len(frames)} frames)"]
    if path.name == "checkpoint.pt":
        wrote.append(f"{export_policy(path, run_dir)} (TorchScript, policy.json beside it)")
    if (run_dir / "metrics.csv").exists():
        wrote.append(str(figures.plot_curves(run_dir)))
    return "wrote " + ", ".join(wrote)


def skill_label(style: int, phase: int) -> str:
    """What a robot is doing, from its selector and its stand-up phase (env_aow.PHASE_*)."""
    if style == env_aow.STYLE_STAND:
        return "drive on two wheels" if phase == PHASE_STOOD else "stand up"
    return {env_aow.STYLE_WALK: "walk", env_aow.STYLE_DUCK: "duck", env_aow.STYLE_SIT: "sit down"}[style]


def labelled(image: np.ndarray, extras: dict, robot: int, t: float) -> np.ndarray:
    """image with two lines on top: the skill and selector, the command and the time."""
    from PIL import Image, ImageDraw
    style, phase = int(extras["style"][robot]), int(extras["state"]["phase"][robot])
    vx, _, yaw = (float(v) for v in extras["state"]["command"][robot])
    one_hot = "".join("1" if i == style else "0" for i in range(env_aow.NUM_STYLES))
    out = Image.fromarray(image)
    draw = ImageDraw.Draw(out)
    draw.text((4, 2), f"{skill_label(style, phase)}  c_s={one_hot}", fill=(0, 0, 0))
    draw.text((4, 14), f"cmd vx {vx:+.2f} m/s, yaw {yaw:+.2f} rad/s, t {t:4.1f} s", fill=(0, 0, 0))
    return np.asarray(out)


# ========== the live viewer: PyBullet's GUI, one robot, keys for the selector and the command
STYLE_KEYS = {ord("1"): env_aow.STYLE_WALK, ord("2"): env_aow.STYLE_DUCK,
              ord("3"): env_aow.STYLE_STAND, ord("4"): env_aow.STYLE_SIT}
ARROWS = {pb.B3G_UP_ARROW: ("vx", +0.1), pb.B3G_DOWN_ARROW: ("vx", -0.1),
          pb.B3G_LEFT_ARROW: ("yaw", +0.1), pb.B3G_RIGHT_ARROW: ("yaw", -0.1)}     # left: turn left


def view_key(state: dict, key: int, env_cfg: dict) -> dict:
    """A key press -> the viewer's new {"style", "vx", "yaw"}: 1-4 the selector (walk, duck,
    stand, sit), arrows the command in steps of 0.1 within its trained range (two-wheel
    ranges while standing), space the command to zero; other keys change nothing."""
    state = dict(state)
    if key in STYLE_KEYS:
        state["style"] = STYLE_KEYS[key]
    elif key == ord(" "):
        state["vx"] = state["yaw"] = 0.0
    elif key in ARROWS:
        name, step = ARROWS[key]
        state[name] = round(state[name] + step, 6)
    standing = state["style"] == env_aow.STYLE_STAND
    for name, walk, nav in (("vx", "cmd_vx", "nav_vx"), ("yaw", "cmd_yaw", "nav_yaw")):
        lo, hi = env_cfg[nav if standing else walk]
        state[name] = float(np.clip(state[name], lo, hi))
    return state


def steer(obs: torch.Tensor, state: dict, env_cfg: dict) -> torch.Tensor:
    """The observation with the viewer's selector and command (the env's duck and sit rules:
    a duck robot sees (duck_cmd_vx, 0, 0), a sitting one zero)."""
    obs = obs.clone()
    cmd = {env_aow.STYLE_DUCK: (env_cfg["duck_cmd_vx"], 0.0), env_aow.STYLE_SIT: (0.0, 0.0)}.get(
        state["style"], (state["vx"], state["yaw"]))
    obs[:, 9:12] = torch.tensor([cmd[0], 0.0, cmd[1]]) * torch.from_numpy(env_aow.OBS_SCALES[9:12]).float()
    obs[:, 56:60] = torch.from_numpy(env_aow.STYLE_ONE_HOT[state["style"]]).float()
    return obs


def display_answers(display: str, timeout_s: float = 3.0) -> bool:
    """Does an X server listen at display ("[host]:N[.screen]")? Its socket, within timeout_s:
    PyBullet's GUI would wait for ever on one that does not."""
    import socket
    host, _, rest = display.rpartition(":")
    try:
        number = int(rest.split(".")[0])
    except ValueError:
        return False
    local = host in ("", "unix")
    family = socket.AF_UNIX if local else socket.AF_INET
    address = f"/tmp/.X11-unix/X{number}" if local else (host, 6000 + number)
    with socket.socket(family, socket.SOCK_STREAM) as sock:
        sock.settimeout(timeout_s)
        try:
            sock.connect(address)
            return True
        except OSError:
            return False


def view(path: Path, seconds: float = None) -> str:
    """The policy driving one robot in PyBullet's GUI in real time, steered by keys (view_key),
    with a line of selector, command and measured speed above it; `seconds`: quit after that."""
    if sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
        raise EvalError("--gui needs a display ($DISPLAY is unset); on a headless machine "
                        "`make play` renders the GIF instead")
    if sys.platform.startswith("linux") and not display_answers(os.environ["DISPLAY"]):
        raise EvalError(f"--gui: no X server answers at DISPLAY={os.environ['DISPLAY']} within 3 s; "
                        f"`make play` renders the GIF instead")
    act, config, _ = load_policy(path)
    env_aow.Bullet.mode = pb.GUI
    try:
        env = env_for(config, num_envs=1, num_workers=0, task_weights=(1.0, 0.0, 0.0), episode_s=3600.0)
    except RuntimeError as err:
        raise EvalError(f"--gui: {err}") from None
    finally:
        env_aow.Bullet.mode = pb.DIRECT
    (world,), env_cfg = env.worlds, env_aow.by_name(env.cfg)
    p, state, text, obs, steps = world.p, {"style": env_aow.STYLE_WALK, "vx": 0.0, "yaw": 0.0}, -1, env.reset(), 0
    print("keys: 1 walk, 2 duck, 3 stand up, 4 sit down; arrows: vx and yaw rate; space: stop", file=sys.stderr)
    while p.isConnected() and (seconds is None or steps * env.dt < seconds):
        t0 = time.monotonic()
        for key, event in p.getKeyboardEvents().items():
            if event & pb.KEY_WAS_TRIGGERED:
                state = view_key(state, key, env_cfg)
        obs, _, _, extras = env.step(act(steer(obs, state, env_cfg)))
        steps += 1
        speed, yaw_rate = np.linalg.norm(world.lin_w[0, :2]), world.ang_w[0, 2]
        phase = PHASE_STOOD if world.standing[0] else 0          # a walk-task robot has no phase of its own
        label = (f"{skill_label(state['style'], phase)}: cmd vx {state['vx']:+.1f} "
                 f"yaw {state['yaw']:+.1f} | speed {speed:.2f} m/s, yaw rate {yaw_rate:+.2f} rad/s")
        text = p.addUserDebugText(label, (world.pos[0] + [0, 0, 0.9]).tolist(), textSize=1.2,
                                  replaceItemUniqueId=text)
        p.resetDebugVisualizerCamera(2.5, 45.0, -20.0, world.pos[0].tolist())
        time.sleep(max(0.0, env.dt - (time.monotonic() - t0)))          # real time: 50 Hz
    env.close()
    return f"viewer closed after {steps * env.dt:.1f} s"
