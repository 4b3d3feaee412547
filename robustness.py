"""Sec. III-C's robustness measures, as parts of env_aow.World: rough terrain with its
curriculum, random and timed pushes, and the leg drives' model.

Paper: Vollenweider et al., arXiv:2203.14912, Sec. III-C: an actuator model, rough terrain under
a curriculum, random pushes, pushes timed to the stand-up's critical phase, and a termination on
joint velocities (that one is World._check_termination in env_aow.py). Each class is a mixin
of World and reads World's arrays: self.p (its Bullet client), self.cfg, self.n robots,
self.tasks, self.pos, self.rot, self.lin_w, self.ang_w, self.alpha, self.ep_step, self.dt.
Each is off by default (aow_config: terrain.on, disturb.pushes, disturb.timed_pushes,
control.actuator_model); `paper` switches them on.

  RoughTerrain  legged_gym's tiles of rising bumps in one heightfield; Rudin et al.'s curriculum
  Pushes        legged_gym's random base-velocity kicks; the timed kick along the rise
  DriveModel    the stand-in for the learned actuator network: latency, torque lag, the
                torque-speed curve (torque_speed_clip)
Left out: the actuator network itself, terrain types beyond bumps (slopes, stairs).
Imports: numpy, pybullet, aow_config (the task ids, the default leg pose).
Dimensions: n robots of one world, L = 12 leg joints.
"""
from __future__ import annotations

import numpy as np
import pybullet as pb

from aow_config import Q0_LEG, TASK_STANDUP, TASK_WALK


def torque_speed_clip(tau, qd, saturation: float, speed: float, limit: float):
    """An electric drive's torque-speed curve (Isaac Lab's DCMotor model): the torque it can
    give in the direction it turns falls linearly from `saturation` at rest to 0 at `speed`
    (more against it), never past +-limit: the URDF's speed limit becomes physical."""
    top = np.clip(saturation * (1.0 - qd / speed), 0.0, limit)
    bottom = np.clip(saturation * (-1.0 - qd / speed), -limit, 0.0)
    return np.clip(tau, bottom, top)


class RoughTerrain:
    """A part of World (Sec. III-C): rough terrain for the walk robots, legged_gym's tiles in
    one heightfield, and Rudin et al.'s curriculum moving each robot's level."""

    def _build_terrain(self, rng):
        """legged_gym's terrain, in one heightfield beside the robots' grid: a row of
        terrain_levels square tiles, level k with smooth random bumps of k / (levels - 1) x
        terrain_bump_m (noise on a 0.5 m lattice, interpolated to 0.1 m cells), never below the
        plane. Walk robots start on their level's tile centre (robots of a world pass through
        each other); duck and stand-up robots stay on the flat plane (chosen: their skills are
        not locomotion). A level is drawn in 0..terrain_start_level (curriculum off: that level)."""
        cfg, res = self.cfg, 0.1
        cells = int(round(cfg.terrain.tile_m / res))
        coarse = int(round(cfg.terrain.tile_m / 0.5)) + 1
        fine = np.linspace(0, coarse - 1, cells)
        tiles = []
        for k in range(cfg.terrain.levels):
            amp = cfg.terrain.bump_m * k / max(cfg.terrain.levels - 1, 1)
            lattice = rng.uniform(-amp, amp, (coarse, coarse))
            rows = np.array([np.interp(fine, np.arange(coarse), row) for row in lattice])       # (coarse, cells)
            tiles.append(np.array([np.interp(fine, np.arange(coarse), col) for col in rows.T]).T + amp)
        self.heights = np.concatenate(tiles, 0)                     # (levels x cells, cells), x then y
        self.terrain_x0 = -cfg.terrain.tile_m * cfg.terrain.levels - 10.0   # left of the grid (x < 0)
        nx, ny = self.heights.shape
        shape = self.p.createCollisionShape(pb.GEOM_HEIGHTFIELD, meshScale=[res, res, 1.0],
                                            heightfieldData=self.heights.flatten(order="F").tolist(),
                                            numHeightfieldRows=nx, numHeightfieldColumns=ny)
        # Bullet centres a heightfield between its lowest and highest point
        centre = [self.terrain_x0 + (nx - 1) * res / 2, (ny - 1) * res / 2, (self.heights.max() + self.heights.min()) / 2]
        self.terrain = self.p.createMultiBody(0, shape, basePosition=centre)
        self.p.changeDynamics(self.terrain, -1, lateralFriction=1.0)
        self.p.setCollisionFilterGroupMask(self.terrain, -1, self.GROUND_GROUP, 0x7FFFFFFF)
        top = cfg.terrain.start_level
        self.level = np.where(self.tasks == TASK_WALK, rng.integers(0, top + 1, self.n) if cfg.terrain.curriculum
                              else top, 0)
        self._index_bodies()

    def tile_centre(self, level) -> np.ndarray:
        """The world position of a level's tile centre, on the plane's z = 0. (3,)"""
        return np.array([self.terrain_x0 + (level + 0.5) * self.cfg.terrain.tile_m, self.cfg.terrain.tile_m / 2, 0.0])

    def ground_height(self, xy: np.ndarray) -> np.ndarray:
        """The ground's height under world points xy (n, 2): bilinear in the heightfield, 0 off
        it (the plane). Every step, for phi's base height: vectorised. (n,)"""
        if self.terrain is None:
            return np.zeros(len(xy))
        h, res = self.heights, 0.1
        i, j = (xy[:, 0] - self.terrain_x0) / res, xy[:, 1] / res
        inside = (i >= 0) & (i <= h.shape[0] - 1) & (j >= 0) & (j <= h.shape[1] - 1)
        i, j = np.clip(i, 0, h.shape[0] - 1), np.clip(j, 0, h.shape[1] - 1)
        i0, j0 = np.minimum(i.astype(int), h.shape[0] - 2), np.minimum(j.astype(int), h.shape[1] - 2)
        fi, fj = i - i0, j - j0
        z = (h[i0, j0] * (1 - fi) * (1 - fj) + h[i0 + 1, j0] * fi * (1 - fj)
             + h[i0, j0 + 1] * (1 - fi) * fj + h[i0 + 1, j0 + 1] * fi * fj)
        return np.where(inside, z, 0.0)

    def highest_ground_near(self, xy: np.ndarray, reach: float = 1.0) -> float:
        """The highest ground within reach (m) of one world point xy (2,): where a reset robot
        may stand. 0 on the plane."""
        if self.terrain is None:
            return 0.0
        h, res, r = self.heights, 0.1, int(np.ceil(reach / 0.1))
        i, j = int((xy[0] - self.terrain_x0) / res), int(xy[1] / res)
        patch = h[max(i - r, 0):max(i + r + 2, 0), max(j - r, 0):max(j + r + 2, 0)]
        return float(patch.max()) if patch.size else 0.0

    def _update_levels(self, tr):
        """Rudin et al.'s game-inspired curriculum, as legged_gym: a walk robot whose episode
        ends a level up if it got further than half a tile from its start, down if it covered
        less than half its commanded distance or fell; within 0..terrain_levels - 1."""
        walk = tr.ended[self.tasks[tr.ended] == TASK_WALK]
        far = np.linalg.norm(self.pos[walk, :2] - self.origin[walk, :2], axis=1)
        asked = np.linalg.norm(self.cmd_base[walk, :2], axis=1) * self.ep_step[walk] * self.dt
        up = far > self.cfg.terrain.tile_m / 2
        down = ((far < 0.5 * asked) | tr.failed[walk]) & ~up
        self.level[walk] = np.clip(self.level[walk] + up - down, 0, self.cfg.terrain.levels - 1)

    def terrain_levels(self) -> np.ndarray:
        """The tile levels of this world's walk robots."""
        return self.level[self.tasks == TASK_WALK]


class Pushes:
    """A part of World (Sec. III-C): random pushes (legged_gym's base-velocity kicks) and the
    timed push in the stand-up's critical phase. Their own random stream: switching them on
    leaves every other draw as it was."""

    def _allocate_pushes(self):
        n = self.n
        self.push_every = int(round(self.cfg.disturb.push_interval_s / self.dt))
        self.pushed, self.timed_armed = np.zeros((2, n), bool)
        self.next_push, self.alpha_prev = np.zeros(n, int), np.zeros(n)

    def _reset_pushes(self, idx):
        """The first random push at a random step of the first interval: robots kicked out of phase."""
        self.pushed[idx] = False
        self.alpha_prev[idx] = self.alpha[idx]
        self.next_push[idx] = self.push_rng.integers(1, self.push_every + 1, len(idx))
        self.timed_armed[idx] = self.push_rng.random(len(idx)) < self.cfg.disturb.timed_push_prob

    def _pushes(self):
        """Sec. III-C: random kicks every push_interval_s, and the timed kick of _timed_pushes."""
        cfg, u = self.cfg, self.push_rng.uniform
        if cfg.disturb.pushes:                           # legged_gym: a random horizontal velocity change
            kick = self.ep_step == self.next_push
            self.next_push[kick] += self.push_every
            for robot in np.flatnonzero(kick):
                self._kick(robot, np.append(u(-cfg.disturb.push_vel, cfg.disturb.push_vel, 2), 0.0))
        if cfg.disturb.timed_pushes:
            self._timed_pushes()
        self.alpha_prev = self.alpha.copy()

    def _timed_pushes(self):
        """Sec. III-C's timed push, once in an armed stand-up episode (timed_push_prob): while
        alpha falls from timed_push_alpha_deg to timed_push_alpha_min_deg (the trunk rising
        towards balance; never at step 0), a kick of timed_push_vel backwards, along the rise:
        the way that can tip the robot onto its back, a fall that ends the episode (a kick
        forwards can only set it back on four wheels)."""
        cfg, deg = self.cfg, np.degrees(self.alpha)
        rising = (self.tasks == TASK_STANDUP) & (self.ep_step > 0) & (self.ep_step >= self.prefix) & \
            (self.ep_step < self.sit_step) & (self.alpha < self.alpha_prev)
        band = (deg > cfg.disturb.timed_push_alpha_min_deg) & (deg < cfg.disturb.timed_push_alpha_deg)
        crit = rising & band & self.timed_armed & ~self.pushed
        self.pushed |= crit
        for robot in np.flatnonzero(crit):
            heading = self.rot[robot, :2, 0] / max(np.linalg.norm(self.rot[robot, :2, 0]), 1e-6)
            self._kick(robot, np.append(-cfg.disturb.timed_push_vel * heading, 0.0))

    def _kick(self, robot, dv):
        """Add dv (world frame, m/s) to a robot's base velocity."""
        self.p.resetBaseVelocity(self.bodies[robot], (self.lin_w[robot] + dv).tolist(), self.ang_w[robot].tolist())


class DriveModel:
    """A part of World (Sec. III-C): the leg drives' stand-in for the paper's actuator network.
    Each leg target reaches its drive actuator_latency_steps physics steps late (the bus), the
    drive's PD runs on fresh q, qd and its torque follows through a first-order lag
    (actuator_tau_s); with actuator_saturation_nm > 0 it also follows an electric motor's
    torque-speed curve (torque_speed_clip). A delay inside the PD loop instead shook a standing
    robot's legs (EXPERIMENTS.md#drive-in-the-loop). Episodes take it with drive_share."""

    def _allocate_drive(self):
        n, cfg = self.n, self.cfg.control
        self.drive_hist = np.tile(Q0_LEG, (cfg.actuator_latency_steps + 1, n, 1))   # targets, newest first
        self.drive_tau = np.zeros((n, 12))
        self.drive_on = np.ones(n, bool)                # this episode with the drive model

    def _reset_drive(self, idx):
        self.drive_tau[idx] = 0.0
        self.drive_hist[:, idx] = Q0_LEG                # the drive holds the default pose's target
        self.drive_on[idx] = self.drive_rng.random(len(idx)) < self.cfg.control.drive_share   # all at 1

    def _drive_target(self, q_target):
        """The target the drive sees this physics step: the one sent latency steps ago. (n, L)"""
        self.drive_hist = np.concatenate([q_target[None], self.drive_hist[:-1]])
        return np.where(self.drive_on[:, None], self.drive_hist[-1], q_target)

    def _drive_torque(self, tau, qd):
        """The drive's torque: its PD's tau through the lag, and the torque-speed curve. (n, L)"""
        cfg = self.cfg.control
        gain = self.phys_dt / (cfg.actuator_tau_s + self.phys_dt)
        self.drive_tau = self.drive_tau + gain * (tau - self.drive_tau)
        drive = self.drive_tau if cfg.actuator_saturation_nm <= 0 else torque_speed_clip(
            self.drive_tau, qd, cfg.actuator_saturation_nm, cfg.actuator_speed_rad_s, cfg.leg_torque_limit)
        return np.where(self.drive_on[:, None], drive, tau)
