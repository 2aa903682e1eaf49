"""The hand controller of the scripted Franka Kitchen expert (dynamo.envs.experts.kitchen_expert): where the hand
is, and how to move it there.

Each control step, the wanted twist of the ``end_effector`` site (position error / dt capped at a speed;
orientation error as a rotation vector / dt) is mapped to the 7 arm joints' velocities by damped least squares
on mujoco's site Jacobian, plus a null-space pull toward a reference posture (``q_null``) and a gravity
feed-forward ``qfrc_bias / kp / dt`` (the env's position servos re-base their target on the measured joint
position every step, so at zero action the arm sags ~4 cm per step). The two finger commands are ``OPEN`` /
``CLOSE``. The moves (``goto``, ``joint_move``, ``hold``, ``gripper``) are generators of actions, so a task script
reads as a sequence of moves.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

OPEN, CLOSE = 1.0, -1.0


def rotvec(R: np.ndarray) -> np.ndarray:
    """Rotation vector (axis * angle) of a rotation matrix."""
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R).reshape(-1))
    if q[0] < 0:
        q = -q
    v = np.zeros(3)
    mujoco.mju_quat2Vel(v, q, 1.0)
    return v


def rot_z(th: float) -> np.ndarray:
    c, s = np.cos(th), np.sin(th)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_y(th: float) -> np.ndarray:
    c, s = np.cos(th), np.sin(th)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def hand_frame(approach, opening) -> np.ndarray:
    """Site orientation (columns = site axes in world) with z = approach direction, y = finger-opening direction."""
    z = np.asarray(approach, float)
    z = z / np.linalg.norm(z)
    y = np.asarray(opening, float)
    y = y - z * (y @ z)
    y = y / np.linalg.norm(y)
    return np.stack([np.cross(y, z), y, z], axis=1)


@dataclass
class ExpertConfig:
    speed: float = 0.8            # m/s, free moves
    slow: float = 0.35            # m/s, final approach, pushing, pulling
    carry: float = 0.35           # m/s, carrying the kettle
    max_w: float = 3.0            # rad/s
    gain: float = 1.5             # joint-velocity command per wanted joint displacement / dt (servo lag)
    damping: float = 0.05         # DLS damping
    null_gain: float = 0.2        # pull toward the task's pre-grasp posture in the Jacobian's null space
    tol: float = 0.01             # m, waypoint reached
    rtol: float = 0.08            # rad, orientation reached
    joint_step: float = 0.2       # rad per step, joint-space moves
    joint_tol: float = 0.05       # rad, joint-space move done
    pre: float = 0.12             # m, pre-grasp stand-off along the approach axis
    retreat: float = 0.08         # m, back-off along the approach axis after a task
    close_steps: int = 3
    open_steps: int = 2
    margin: float = 0.15          # stop acting on a task once its goal distance is below this (D4RL: 0.3)
    knob_rate: float = 0.2        # rad per step, turning a knob
    door_rate: float = 0.07       # rad per step, opening a door
    door_lead: float = 0.14       # rad, how far the hand may run ahead of the door
    slip: float = 0.012           # m, handle slid toward the fingertips: re-grasp
    handover: float = 1.0         # > 1: each move hands over to the next at handover x its tolerance (the joint-space
                                  # move, the approach, the final reach to a handle or knob), and a grasp closes the
                                  # fingers while the hand still converges onto the handle, instead of stopping there


class ArmController:
    """Moves of the hand. The expert sets ``env``, ``cfg`` (an ExpertConfig), ``m`` / ``d`` (the env's model and
    data), ``sid`` (the end-effector site), ``kp`` (the arm servos' gains), ``_site`` (site ids by name),
    ``q_null`` (a reference posture or None) and ``stage`` (what the hand is doing, for logs)."""

    def pos(self) -> np.ndarray:
        return self.d.site_xpos[self.sid]

    def rot(self) -> np.ndarray:
        return self.d.site_xmat[self.sid].reshape(3, 3)

    def site(self, name: str) -> np.ndarray:
        return self.d.site_xpos[self._site[name]].copy()

    def qpos(self, joint: str) -> float:
        return float(self.d.qpos[self._jnt[joint]])

    def fingers(self) -> float:
        return float(self.d.qpos[7] + self.d.qpos[8])

    def _action(self, p_t, R_t, grip, speed) -> np.ndarray:
        c, m, d, dt = self.cfg, self.m, self.d, self.env.dt
        jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        mujoco.mj_jacSite(m, d, jp, jr, self.sid)
        J = np.vstack([jp[:, :7], jr[:, :7]])
        v = (np.asarray(p_t) - self.pos()) / dt
        n = np.linalg.norm(v)
        if n > speed:
            v *= speed / n
        w = rotvec(np.asarray(R_t) @ self.rot().T) / dt
        n = np.linalg.norm(w)
        if n > c.max_w:
            w *= c.max_w / n
        tw = np.concatenate([v, w])
        JJ = J @ J.T + c.damping ** 2 * np.eye(6)
        dq = J.T @ np.linalg.solve(JJ, tw)
        if self.q_null is not None:                            # null space: toward a reference posture
            N = np.eye(7) - np.linalg.pinv(J, rcond=1e-2) @ J
            dq += N @ (c.null_gain * (self.q_null - d.qpos[:7]) / dt)
        vel = c.gain * dq + d.qfrc_bias[:7] / self.kp / dt
        a = np.empty(9)
        a[:7] = vel / 2.0
        a[7:] = grip
        return np.clip(a, -1.0, 1.0)

    def _joint_action(self, q_t, grip) -> np.ndarray:
        d, dt = self.d, self.env.dt
        dq = np.clip(np.asarray(q_t) - d.qpos[:7], -self.cfg.joint_step, self.cfg.joint_step)
        vel = self.cfg.gain * dq / dt + d.qfrc_bias[:7] / self.kp / dt
        a = np.empty(9)
        a[:7] = vel / 2.0
        a[7:] = grip
        return np.clip(a, -1.0, 1.0)

    def joint_move(self, q, grip, max_steps=40):
        """Joint-space move to the arm configuration q (7,)."""
        self.stage = "joints"
        for _ in range(max_steps):
            if np.max(np.abs(self.d.qpos[:7] - q)) < self.cfg.joint_tol * self.cfg.handover:
                return
            yield ("joints", q, grip)

    def _reached(self, p, R, tol=None, rtol=None) -> bool:
        c = self.cfg
        return (np.linalg.norm(self.pos() - p) < (tol or c.tol)
                and np.linalg.norm(rotvec(R @ self.rot().T)) < (rtol or c.rtol))

    def goto(self, p, R, grip=None, speed=None, tol=None, rtol=None, max_steps=60, stall=True):
        grip = self.grip if grip is None else grip
        speed = speed or self.cfg.speed
        self.stage = f"goto {np.round(p, 3)}"
        hist = []
        for _ in range(max_steps):
            if self._reached(p, R, tol, rtol):
                return
            hist.append(self.pos().copy())
            if (stall and len(hist) > 4 and np.linalg.norm(hist[-1] - hist[-4]) < 0.003
                    and np.linalg.norm(hist[-1] - p) < 0.04):   # blocked (contact) close to the target
                return
            yield (p, R, grip, speed)

    def hold(self, p, R, grip, steps):
        self.stage = f"hold {grip}"
        for _ in range(steps):
            yield (p, R, grip, self.cfg.slow)

    def gripper(self, grip, steps=4):
        p, R = self.pos().copy(), self.rot().copy()
        yield from self.hold(p, R, grip, steps)

    def reach(self, p, R, grip, speed=None, tol=None, max_steps=15):
        """The final reach to a handle or knob before a grasp: ``goto`` at ``handover`` x its tolerance."""
        yield from self.goto(p, R, grip, speed, tol=(tol or self.cfg.tol) * self.cfg.handover, max_steps=max_steps)

    def grasp(self, p, R, steps):
        """Close the fingers on a handle at ``p``: in place (``handover`` 1), or still converging onto ``p``."""
        if self.cfg.handover > 1.0:
            yield from self.hold(p, R, CLOSE, steps)
        else:
            yield from self.gripper(CLOSE, steps)
