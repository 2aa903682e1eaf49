"""Block Pushing (Florence et al. 2022, multimodal variant; DynaMo appendix A.2) on pybullet.

An xArm6 (``pybullet_data/xarm/xarm6_robot_white.urdf``) holds a cylinder pusher, welded to its flange, at a
fixed height: each control step solves inverse kinematics for the new flange position (pointing down) and
the joints track it under position control, interpolated over the 12 physics steps (120 Hz) of the step so
the pusher moves at constant speed (a jump to the new target would fling the blocks). Only the pusher
collides with the world; the arm is drawn with its low-poly collision meshes by default (``light_arm``: an
env step with both views at 96 px is ~5x faster than with the 50k-triangle visual meshes), and the table is
painted in where nothing was drawn rather than rasterised (TinyRenderer's cost follows the covered pixels). The action is a 2-D end-effector
translation ``(dx, dy)`` in metres per step at 10 Hz, clipped to ``[-max_delta, max_delta]`` (0.03 m), added
to the effector's *target* (not its measured position), and the target is clipped to the workspace.

Resets follow Florence et al.'s multimodal ranges: two 3.8 cm cubes (red, green) at x = 0.4 +- 0.1,
y = -0.2 +- 0.15 (at least 0.1 m apart, random yaw); two flat 8 cm target squares (red, green, no collision)
side by side at x = 0.4 +- 0.12 (which colour is left drawn at random), y = 0.2, with millimetre jitter; the
effector at (0.3, -0.4). The task: push both blocks into targets (same- or opposite-coloured). A block counts
as in a target when its centre is within ``goal_tolerance`` (0.05 m) of the target's centre; two blocks
cannot share one target.

Observation ``{"pixels": (2, H, W, 3) uint8, "state": (12,) float32}``, with state laid out as::

    [effector x, y,  red x, y, yaw,  green x, y, yaw,  red target x, y,  green target x, y]

(effector = the pusher's measured axis; yaw of a cube modulo pi/2, its symmetry). Pixels come from two fixed
cameras rendered offscreen with pybullet's TinyRenderer (CPU); ``render=False`` gives all-zero pixels, for
fast state-only rollouts. ``info["blocks_in_target"]`` (0, 1 or 2) is reported every step; the episode
terminates when it reaches 2 and is truncated at 350 steps.

The scripted oracle (``make_expert``: dynamo.envs.experts.blockpush_expert) pushes each block from behind
toward its target, approaching via waypoints that circle around blocks. Its *mode* -- which block first, same-
or opposite-coloured targets -- is one of its ``MODES``; after a reset with seed s it plays ``MODES[s % 4]``, so
consecutive seeds are balanced.
Measured (``benchmarks/blockpush_env.py``): the oracle places both blocks on seeds 0-49 (13/13/12/12 per mode,
84 steps on average, at most 102) and on seeds 1000-1199; a uniform random policy places none (0.0 of 2).
"""

from __future__ import annotations

import hashlib
import math
import re
from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from dynamo.envs.episode import demonstration, run_episode
from dynamo.errors import DynamoError

BLOCKS = ("red", "green")
COLORS = {"red": (0.85, 0.15, 0.15, 1.0), "green": (0.15, 0.7, 0.2, 1.0)}
TERMINAL_ACTION = "zero"      # a demonstration the env terminated (both placed) keeps its last frame, not moving

BLOCK_SIZE = 0.038            # cube side (m)
TARGET_SIZE = 0.08            # flat target square side (m)
PUSHER_RADIUS = 0.0125
PUSHER_LENGTH = 0.10
PUSHER_TIP_Z = 0.012          # height of the pusher's lower end above the table
WORKSPACE = np.array([[0.15, -0.5], [0.70, 0.5]])  # effector xy bounds (min row, max row)
EFFECTOR_START = np.array([0.3, -0.4])
STATE_DIM = 12

# Two fixed cameras: (eye, look-at). View 0 looks at the table from the robot's front (as in Florence et
# al.), view 1 from beyond the targets, back toward the robot.
CAMERAS = (
    ((0.95, -0.08, 0.62), (0.36, -0.08, 0.0)),
    ((0.40, 0.80, 0.95), (0.40, -0.12, 0.0)),
)
CAMERA_FOV = 50.0
TABLE_RGB = np.array([140, 128, 115], dtype=np.uint8)
ARM_RGBA = "0.85 0.85 0.85 1.0"


def _arm_urdf(light: bool) -> str:
    """Path of the xArm6 URDF (white variant). ``light``: a copy, cached in the temp folder, whose visual
    meshes are the convex collision meshes (~3k instead of ~50k triangles)."""
    import os
    import tempfile
    from pathlib import Path

    import pybullet_data

    src = Path(pybullet_data.getDataPath(), "xarm", "xarm6_robot_white.urdf")
    if not src.exists():
        raise DynamoError(f"{src}: missing (pybullet_data without the xArm6 model; pip install -U pybullet)")
    text = src.read_text()
    if light:
        text = re.sub(r"meshes/xarm6/visual/(\w+)\.stl", r"meshes/xarm6/collision/\1_vhacd.obj", text)
    text = text.replace("package://xarm_description", str(src.parent / "xarm_description"))
    text = re.sub(r'(<material name="White">\s*<color rgba=")[^"]*', r"\g<1>" + ARM_RGBA, text)
    digest = hashlib.md5(text.encode()).hexdigest()[:8]
    out = Path(tempfile.gettempdir(), "dynamo_blockpush", f"xarm6_{'light' if light else 'full'}_{digest}.urdf")
    if not out.exists():
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_name(f".{out.name}.{os.getpid()}")
        tmp.write_text(text)
        os.replace(tmp, out)
    return str(out)


@dataclass
class BlockPushConfig:
    image_size: int = 96
    max_steps: int = 350
    control_hz: float = 10.0
    sim_hz: float = 120.0
    max_delta: float = 0.03       # metres per step (0.3 m/s)
    goal_tolerance: float = 0.05
    render: bool = True           # False: pixels are zeros (fast state-only rollouts)
    light_arm: bool = True        # draw the arm with its low-poly collision meshes (~5x faster steps at 96 px)


def _yaw(quat) -> float:
    x, y, z, w = quat
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def blocks_in_target(blocks_xy: np.ndarray, targets_xy: np.ndarray, tol: float) -> int:
    """Largest number of blocks placed in distinct targets. blocks_xy, targets_xy: (2, 2)."""
    near = (np.linalg.norm(blocks_xy[:, None] - targets_xy[None], axis=-1) < tol).astype(int)  # (block, target)
    return int(max(near[0, 0] + near[1, 1], near[0, 1] + near[1, 0]))


class BlockPushEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, cfg: BlockPushConfig | None = None, seed: int | None = None):
        import pybullet
        import pybullet_data
        from pybullet_utils import bullet_client

        self.cfg = cfg = cfg or BlockPushConfig()
        if int(cfg.image_size) <= 0:
            raise DynamoError(f"blockpush: image size must be positive, got {cfg.image_size}")
        self.pb = pybullet
        self.sim = bullet_client.BulletClient(connection_mode=pybullet.DIRECT)
        self.sim.setAdditionalSearchPath(pybullet_data.getDataPath())
        self.substeps = int(round(cfg.sim_hz / cfg.control_hz))
        s = cfg.image_size
        self.action_space = gym.spaces.Box(-cfg.max_delta, cfg.max_delta, shape=(2,), dtype=np.float32)
        self.observation_space = gym.spaces.Dict({
            "pixels": gym.spaces.Box(0, 255, shape=(len(CAMERAS), s, s, 3), dtype=np.uint8),
            "state": gym.spaces.Box(-2.0, 2.0, shape=(STATE_DIM,), dtype=np.float32),
        })
        self.render_mode = "rgb_array"
        self._build_scene()
        self._rng = np.random.default_rng(seed)
        self.episode_seed: int | None = None
        self._t = 0

    # ---- scene --------------------------------------------------------------------------------
    def _build_scene(self):
        sim, pb = self.sim, self.pb
        sim.setTimeStep(1.0 / self.cfg.sim_hz)
        sim.setGravity(0, 0, -9.8)
        # table: an invisible collision plane; render_views paints it in where nothing was drawn (TinyRenderer
        # shades every covered pixel, and a flat, evenly lit table would cost ~60% of the frame)
        self.plane = sim.createMultiBody(0, sim.createCollisionShape(pb.GEOM_PLANE), -1, basePosition=[0, 0, -0.001])
        sim.changeVisualShape(self.plane, -1, rgbaColor=[1, 1, 1, 0])  # not drawn (alpha 0 is skipped)
        self.arm = sim.loadURDF(_arm_urdf(self.cfg.light_arm), useFixedBase=True)
        self.joints = [j for j in range(sim.getNumJoints(self.arm))
                       if sim.getJointInfo(self.arm, j)[2] == pb.JOINT_REVOLUTE]
        self.ee_link = self.joints[-1]
        info = [sim.getJointInfo(self.arm, j) for j in self.joints]
        self.lower = [i[8] for i in info]
        self.upper = [i[9] for i in info]
        self.ranges = [u - l for l, u in zip(self.lower, self.upper)]
        self.down = sim.getQuaternionFromEuler([math.pi, 0, 0])      # flange pointing at the table
        self.flange_z = PUSHER_TIP_Z + PUSHER_LENGTH
        # pusher: a cylinder hanging below the flange, welded to it
        col = sim.createCollisionShape(pb.GEOM_CYLINDER, radius=PUSHER_RADIUS, height=PUSHER_LENGTH)
        vis = sim.createVisualShape(pb.GEOM_CYLINDER, radius=PUSHER_RADIUS, length=PUSHER_LENGTH,
                                    rgbaColor=(0.9, 0.9, 0.9, 1))
        self.pusher = sim.createMultiBody(0.2, col, vis, basePosition=[*EFFECTOR_START, self.flange_z - PUSHER_LENGTH / 2])
        for j in [-1, *range(sim.getNumJoints(self.arm))]:   # only the pusher touches the world
            sim.setCollisionFilterGroupMask(self.arm, j, 0, 0)
        # blocks and targets
        h = BLOCK_SIZE / 2
        bcol = sim.createCollisionShape(pb.GEOM_BOX, halfExtents=[h, h, h])
        self.blocks = []
        for name in BLOCKS:
            bvis = sim.createVisualShape(pb.GEOM_BOX, halfExtents=[h, h, h], rgbaColor=COLORS[name])
            b = sim.createMultiBody(0.05, bcol, bvis, basePosition=[0.4, 0, h])
            sim.changeDynamics(b, -1, lateralFriction=0.5, spinningFriction=0.001, rollingFriction=0.0)
            self.blocks.append(b)
        self.targets = []
        for name in BLOCKS:
            r, g, bl, _ = COLORS[name]
            tvis = sim.createVisualShape(pb.GEOM_BOX, halfExtents=[TARGET_SIZE / 2, TARGET_SIZE / 2, 0.001],
                                         rgbaColor=(0.5 + r / 2, 0.5 + g / 2, 0.5 + bl / 2, 1))
            self.targets.append(sim.createMultiBody(0, -1, tvis, basePosition=[0.4, 0.2, 0.0005]))
        sim.changeDynamics(self.plane, -1, lateralFriction=0.5)
        self.rest = self._ik(EFFECTOR_START, iters=200, rest=None)
        self._set_joints(self.rest)
        # weld the pusher to the flange (constraint frames are relative to the link's centre of mass)
        com_pos, com_orn = sim.getLinkState(self.arm, self.ee_link, computeForwardKinematics=True)[:2]
        p_pos, p_orn = sim.getBasePositionAndOrientation(self.pusher)
        inv_pos, inv_orn = sim.invertTransform(com_pos, com_orn)
        rel_pos, rel_orn = sim.multiplyTransforms(inv_pos, inv_orn, p_pos, p_orn)
        self.weld = sim.createConstraint(self.arm, self.ee_link, self.pusher, -1, pb.JOINT_FIXED, [0, 0, 0],
                                         rel_pos, [0, 0, 0], parentFrameOrientation=rel_orn)
        sim.changeConstraint(self.weld, maxForce=2000)
        self._init_state = sim.saveState()
        # cameras
        self.views = [sim.computeViewMatrix(eye, at, [0, 0, 1]) for eye, at in CAMERAS]
        self.proj = sim.computeProjectionMatrixFOV(CAMERA_FOV, 1.0, 0.05, 4.0)

    def _ik(self, xy, iters=20, rest="default"):
        rest = self.rest if rest == "default" else rest
        kw = {} if rest is None else dict(lowerLimits=self.lower, upperLimits=self.upper, jointRanges=self.ranges,
                                          restPoses=list(rest))
        q = self.sim.calculateInverseKinematics(self.arm, self.ee_link, [xy[0], xy[1], self.flange_z], self.down,
                                                maxNumIterations=iters, residualThreshold=1e-5, **kw)
        return np.asarray(q[: len(self.joints)])

    def _set_joints(self, q):
        for j, v in zip(self.joints, q):
            self.sim.resetJointState(self.arm, j, v)
        pos, orn = self.sim.getLinkState(self.arm, self.ee_link, computeForwardKinematics=True)[4:6]
        tip = self.sim.multiplyTransforms(pos, orn, [0, 0, PUSHER_LENGTH / 2], [0, 0, 0, 1])
        self.sim.resetBasePositionAndOrientation(self.pusher, tip[0], tip[1])

    # ---- gymnasium API ------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self.episode_seed = seed
        sim, rng = self.sim, self._rng
        sim.restoreState(self._init_state)
        self.effector_target = EFFECTOR_START.copy()
        # blocks: near half, at least 0.1 m apart, random yaw (Florence et al.'s multimodal ranges)
        while True:
            bxy = np.stack([[0.4 + rng.uniform(-0.1, 0.1), -0.2 + rng.uniform(-0.15, 0.15)] for _ in range(2)])
            if np.linalg.norm(bxy[0] - bxy[1]) > 0.1:
                break
        for b, xy in zip(self.blocks, bxy):
            q = sim.getQuaternionFromEuler([0, 0, rng.uniform(0, math.pi)])
            sim.resetBasePositionAndOrientation(b, [xy[0], xy[1], BLOCK_SIZE / 2], q)
        # targets: side by side in the far half, which colour is left drawn at random, small jitter
        side = rng.choice([-1.0, 1.0])
        for i, t in enumerate(self.targets):
            sgn = side if i == 0 else -side
            xy = [0.4 + sgn * 0.12 + rng.uniform(-0.005, 0.005), 0.2 + rng.uniform(-0.0075, 0.0075)]
            q = sim.getQuaternionFromEuler([0, 0, rng.uniform(-math.pi / 30, math.pi / 30)])
            sim.resetBasePositionAndOrientation(t, [*xy, 0.0005], q)
        self.target_xy = np.array([sim.getBasePositionAndOrientation(t)[0][:2] for t in self.targets])
        self._set_joints(self.rest)
        self._q_commanded = self.rest.copy()
        self._drive(self.effector_target, steps=self.substeps)
        self._t = 0
        obs = self._obs()
        return obs, self._info()

    def step(self, action):
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(2), -self.cfg.max_delta, self.cfg.max_delta)
        self.effector_target = np.clip(self.effector_target + a, WORKSPACE[0], WORKSPACE[1])
        self._drive(self.effector_target, steps=self.substeps)
        self._t += 1
        info = self._info()
        terminated = info["blocks_in_target"] == 2
        truncated = self._t >= self.cfg.max_steps and not terminated
        return self._obs(), float(info["blocks_in_target"]) / 2, terminated, truncated, info

    def _drive(self, xy, steps):
        """Move the flange from the last commanded point to xy at constant speed over the control period: IK at
        the end point, joint targets (with matching velocities) interpolated in joint space at every physics
        step (over a few centimetres this stays on the straight line to well under a millimetre)."""
        q0, q1 = self._q_commanded, self._ik(xy)
        n = len(self.joints)
        qdot = list((q1 - q0) * (self.cfg.sim_hz / steps))
        for k in range(1, steps + 1):
            q = list(q0 + (q1 - q0) * (k / steps))
            self.sim.setJointMotorControlArray(self.arm, self.joints, self.pb.POSITION_CONTROL, targetPositions=q,
                                               targetVelocities=qdot, forces=[200.0] * n, positionGains=[0.2] * n,
                                               velocityGains=[1.0] * n)
            self.sim.stepSimulation()
        self._q_commanded = q1

    # ---- observations -------------------------------------------------------------------------
    def effector_xy(self) -> np.ndarray:
        return np.array(self.sim.getBasePositionAndOrientation(self.pusher)[0][:2])

    def block_poses(self) -> np.ndarray:
        """(2, 3): x, y, yaw (mod pi/2) of the red and green block."""
        out = []
        for b in self.blocks:
            pos, q = self.sim.getBasePositionAndOrientation(b)
            out.append([pos[0], pos[1], _yaw(q) % (math.pi / 2)])
        return np.array(out)

    def state(self) -> np.ndarray:
        parts = [self.effector_xy(), self.block_poses().ravel(), self.target_xy.ravel()]
        return np.concatenate(parts).astype(np.float32)

    def render_views(self) -> np.ndarray:
        """(V, H, W, 3) uint8 from the fixed cameras."""
        s = self.cfg.image_size
        out = np.empty((len(self.views), s, s, 3), dtype=np.uint8)
        for v, view in enumerate(self.views):
            _, _, rgba, depth, _ = self.sim.getCameraImage(s, s, view, self.proj, renderer=self.pb.ER_TINY_RENDERER,
                                                           flags=self.pb.ER_NO_SEGMENTATION_MASK, shadow=0)
            out[v] = np.asarray(rgba, dtype=np.uint8).reshape(s, s, 4)[..., :3]
            out[v][np.asarray(depth).reshape(s, s) >= 1.0] = TABLE_RGB     # background = the table
        return out

    def render(self):
        return np.concatenate(list(self.render_views()), axis=1)  # views side by side

    def _obs(self) -> dict:
        s = self.cfg.image_size
        pixels = self.render_views() if self.cfg.render else np.zeros((len(self.views), s, s, 3), np.uint8)
        return {"pixels": pixels, "state": self.state()}

    def _info(self) -> dict:
        bxy = self.block_poses()[:, :2]
        n = blocks_in_target(bxy, self.target_xy, self.cfg.goal_tolerance)
        return {"blocks_in_target": n, "is_success": n == 2, "step": self._t}

    def close(self):
        if self.sim is not None:
            self.sim.disconnect()
            self.sim = None


STATE_ONLY = True   # dynamo collect --state-only: the expert reads the state; make_env(render=False) never renders


def make_env(image_size: int = 96, seed: int | None = None, **kw) -> BlockPushEnv:
    return BlockPushEnv(BlockPushConfig(image_size=image_size, **kw), seed=seed)


def make_expert(env, seed: int | None = None):
    """The scripted oracle (dynamo.envs.experts.blockpush_expert.PushOracle); its mode follows the reset seed."""
    from dynamo.envs.experts.blockpush_expert import PushOracle

    return PushOracle(env, seed=seed)


# ---- episodes and metrics -------------------------------------------------------------------------
def expert_episode(seed: int, image_size: int = 96, env: BlockPushEnv | None = None) -> dict:
    """One oracle demonstration through the one episode loop (dynamo.envs.episode): frames (T, 2, H, W, 3) uint8,
    state (T, 12), action (T, 2), success, mode (``mode_for_seed(seed)``: the oracle reads it off the env's reset
    seed), metrics. A terminated episode (both blocks placed) keeps its terminal observation with a zero action
    (``TERMINAL_ACTION = "zero"``), so the stored final state is the success state. ``env``: reuse a built env."""
    own = env is None
    env = env or make_env(image_size=image_size)
    try:
        expert = make_expert(env)
        ep = run_episode(env, expert, seed, env.cfg.max_steps, terminal_action=TERMINAL_ACTION)
    finally:
        if own:
            env.close()
    demo = demonstration(ep, episode_metrics(ep["infos"]), seed)
    demo["mode"] = demo["metrics"]["mode"] = "-".join(expert.mode)
    return demo


def episode_metrics(infos: list[dict]) -> dict:
    """Per-episode numbers from the per-step infos: final and best blocks in target, success."""
    counts = [int(i["blocks_in_target"]) for i in infos] or [0]
    return {"blocks_in_target": counts[-1], "max_blocks_in_target": max(counts), "success": counts[-1] == 2}


def aggregate_metrics(per_episode: list[dict]) -> dict:
    """What the paper reports: mean final blocks in target (0-2), plus fractions with >= 1 and with 2."""
    n = len(per_episode)
    b = np.array([m["blocks_in_target"] for m in per_episode], dtype=np.float64)
    return {"blocks_in_target_mean": float(b.mean()) if n else 0.0, "p1": float((b >= 1).mean()) if n else 0.0,
            "p2": float((b >= 2).mean()) if n else 0.0, "episodes": n}
