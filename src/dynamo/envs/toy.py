"""The embedded toy world: what matters for control is small, what is visually dominant is not.

A point agent (blue disc) pushes a small block (red, ~4 px at 64 px) toward a target (green outline). A large
arm-like bar (grey, most of the image) swings about a pivot with its own random dynamics, independent of the
actions, and the background stripes drift. Frames are rendered with anti-aliased edges in numpy: fast on a CPU.

Coordinates are in [0, 1]^2; actions are agent displacements (dx, dy), clipped to ``MAX_STEP`` per step.
Physics: agent and block are discs for contact; after the agent moves, an overlapping block is pushed out
along the line of centres (so off-centre pushes move it sideways).

State (float32, 8): agent x, y, block x, y, target x, y, cos and sin of the arm angle. Success: block within
``SUCCESS_RADIUS`` of the target.

The scripted expert is ``dynamo.envs.experts.toy_expert.ToyExpert``; ``expert_episode`` runs it through the one
episode loop (dynamo.envs.episode), keeping no terminal frame (``TERMINAL_ACTION = None``).
"""

from __future__ import annotations

import numpy as np

from dynamo.envs.episode import demonstration, run_episode
from dynamo.envs.experts.toy_expert import ToyExpert

try:
    import gymnasium as gym
    from gymnasium import spaces
except ImportError:  # gymnasium is optional for the toy world: a minimal stand-in
    gym = None

MAX_STEP = 0.03
R_AGENT = 0.035
R_BLOCK = 0.035          # contact radius; rendered as a square of side 2 * R_BLOCK * 0.9
SUCCESS_RADIUS = 0.05
MAX_STEPS = 80
DISTRACTORS = ("momentum", "jumpy", "robot")
TERMINAL_ACTION = None   # demonstrations keep no terminal frame: they end on the last observation acted on
STATE_NAMES = ["agent_x", "agent_y", "block_x", "block_y", "target_x", "target_y", "arm_cos", "arm_sin"]

_COL_BG1, _COL_BG2 = np.array([30, 30, 38.0]), np.array([44, 44, 56.0])
_COL_ARM = np.array([200, 200, 190.0])
_COL_AGENT = np.array([60, 120, 255.0])
_COL_BLOCK = np.array([240, 40, 40.0])
_COL_TARGET = np.array([40, 220, 80.0])


class ToyPushEnv(gym.Env if gym is not None else object):
    metadata = {"render_modes": ["rgb_array"]}
    success_radius = SUCCESS_RADIUS
    max_step, r_agent, r_block = MAX_STEP, R_AGENT, R_BLOCK   # the geometry the scripted expert reads off the env

    def __init__(self, image_size: int = 64, max_steps: int = MAX_STEPS, seed: int | None = None,
                 distractor: str = "momentum"):
        if distractor not in DISTRACTORS:
            raise ValueError(f"distractor must be one of {DISTRACTORS}, got {distractor!r}")
        self.distractor = distractor
        self.image_size = int(image_size)
        self.max_steps = max_steps
        if gym is not None:
            self.action_space = spaces.Box(-MAX_STEP, MAX_STEP, shape=(2,), dtype=np.float32)
            self.observation_space = spaces.Dict({
                "pixels": spaces.Box(0, 255, shape=(1, self.image_size, self.image_size, 3), dtype=np.uint8),
                "state": spaces.Box(-1.0, 2.0, shape=(8,), dtype=np.float32),
            })
        s = self.image_size
        yy, xx = np.mgrid[0:s, 0:s]
        self._px = (xx + 0.5) / s            # pixel centres in world units
        self._py = (yy + 0.5) / s
        self._rng = np.random.default_rng(seed)
        self.t = 0

    # ---- dynamics ---------------------------------------------------------------------------------
    def reset(self, seed: int | None = None, options=None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self.episode_seed = None if seed is None else int(seed)   # the expert's noise is seeded from it
        r = self._rng
        self._sample_layout(r)
        self.arm_delta = r.uniform(-1.0, 1.0)                 # swing angle about arm_base, kept in [-1.2, 1.2]
        self.arm_omega = r.normal(0, 0.08)
        self.stripe_phase = r.uniform(0, 1)
        self.stripe_speed = r.uniform(-0.02, 0.02)
        self.t = 0
        return self._obs(), self._info()

    def _sample_layout(self, r: np.random.Generator) -> None:
        """Agent, block, target and the arm's pivot for a new episode (subclasses: other layouts)."""
        while True:
            self.agent = r.uniform(0.1, 0.9, 2)
            self.block = r.uniform(0.25, 0.75, 2)
            self.target = r.uniform(0.15, 0.85, 2)
            if (np.linalg.norm(self.block - self.target) > 0.25 and np.linalg.norm(self.agent - self.block) > 0.15):
                break
        bottom = bool(r.integers(2))
        self.pivot = np.array([r.uniform(0.3, 0.7), 1.05 if bottom else -0.05])
        self.arm_base = -np.pi / 2 if bottom else np.pi / 2   # pointing into the image

    def step(self, action):
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(2), -MAX_STEP, MAX_STEP)
        before = self.agent
        self.agent = np.clip(self.agent + a, R_AGENT, 1 - R_AGENT)
        self._push(before)
        # the distractor: an arm swinging independently of the action, either with its own momentum
        # (predictable from the past frames) or in random jumps (unpredictable from the past)
        if self.distractor == "momentum":
            self.arm_omega = 0.92 * self.arm_omega + self._rng.normal(0, 0.03)
        elif self.distractor == "jumpy":
            self.arm_omega = self._rng.normal(0, 0.35)
        else:                                   # robot: the arm is the agent's own link, it follows the action
            self.arm_omega = 0.0
        self.arm_delta += self.arm_omega
        if abs(self.arm_delta) > 1.2:                          # bounce off the ends of the swing
            self.arm_delta = np.sign(self.arm_delta) * 2.4 - self.arm_delta
            self.arm_omega = -self.arm_omega
        jump = self._rng.uniform(0, 1) if self.distractor == "jumpy" else 0.0
        self.stripe_phase = (self.stripe_phase + self.stripe_speed + jump) % 1.0
        self.t += 1
        info = self._info()
        terminated = bool(info["success"])
        truncated = self.t >= self.max_steps
        return self._obs(), float(-info["distance"]), terminated, truncated, info

    def _push(self, agent_before: np.ndarray) -> None:
        """Contact after the agent moved from ``agent_before``: an overlapping block is pushed out along the line
        of centres (so off-centre pushes move it sideways)."""
        d = self.block - self.agent
        dist = np.linalg.norm(d)
        if dist < R_AGENT + R_BLOCK:
            n = d / max(dist, 1e-9)
            self.block = np.clip(self.agent + n * (R_AGENT + R_BLOCK), R_BLOCK, 1 - R_BLOCK)

    @property
    def arm_angle(self) -> float:
        if self.distractor == "robot":
            d = self.agent - self.pivot
            return float(np.arctan2(d[1], d[0]))
        return self.arm_base + self.arm_delta

    def state(self) -> np.ndarray:
        return np.array([*self.agent, *self.block, *self.target, np.cos(self.arm_angle), np.sin(self.arm_angle)],
                        dtype=np.float32)

    def _info(self) -> dict:
        dist = float(np.linalg.norm(self.block - self.target))
        return {"distance": dist, "success": dist < self.success_radius}

    def _obs(self) -> dict:
        return {"pixels": self.render()[None], "state": self.state()}

    # ---- rendering --------------------------------------------------------------------------------
    def _cover(self, sdf: np.ndarray) -> np.ndarray:
        """Anti-aliased coverage from a signed distance (world units, negative inside)."""
        return np.clip(0.5 - sdf * self.image_size, 0.0, 1.0)[..., None]

    def render(self) -> np.ndarray:
        px, py = self._px, self._py
        stripes = (np.sin(2 * np.pi * (4 * (px + py) + self.stripe_phase * 4)) > 0)[..., None]
        img = np.where(stripes, _COL_BG1, _COL_BG2)
        # arm: a thick segment from the pivot, 0.8 long, 0.11 thick, with a wide "hand"
        u = np.array([np.cos(self.arm_angle), np.sin(self.arm_angle)])
        if self.distractor == "robot":   # a thick link from the base to just behind the agent (the end effector)
            tip = self.agent - u * (R_AGENT + 0.1)
        else:
            tip = self.pivot + 0.8 * u
        ab = tip - self.pivot
        t = np.clip(((px - self.pivot[0]) * ab[0] + (py - self.pivot[1]) * ab[1]) / (ab @ ab), 0, 1)
        dseg = np.hypot(px - (self.pivot[0] + t * ab[0]), py - (self.pivot[1] + t * ab[1])) - 0.055
        dhand = np.hypot(px - tip[0], py - tip[1]) - 0.09
        img = img + (_COL_ARM - img) * self._cover(np.minimum(dseg, dhand))
        # target: outline square
        half = 0.05
        dbox = np.maximum(np.abs(px - self.target[0]), np.abs(py - self.target[1])) - half
        img = img + (_COL_TARGET - img) * self._cover(np.abs(dbox) - 0.008)
        # block: small square
        hb = R_BLOCK * 0.9
        dblk = np.maximum(np.abs(px - self.block[0]), np.abs(py - self.block[1])) - hb
        img = img + (_COL_BLOCK - img) * self._cover(dblk)
        # agent: disc
        dag = np.hypot(px - self.agent[0], py - self.agent[1]) - R_AGENT
        img = img + (_COL_AGENT - img) * self._cover(dag)
        return np.clip(img, 0, 255).astype(np.uint8)


# ---- env-module contract (dynamo.envs.base) -------------------------------------------------------------
def make_env(image_size: int = 64, seed: int | None = None, **kw) -> ToyPushEnv:
    kw.pop("render", None)
    return ToyPushEnv(image_size=image_size, seed=seed, **kw)


def make_expert(env: ToyPushEnv) -> ToyExpert:
    return ToyExpert(env)


def expert_episode(seed: int, image_size: int = 64, distractor: str = "momentum") -> dict:
    """One scripted demonstration: frames (T,1,S,S,3), state (T,8), action (T,2); obs_t is what a_t saw."""
    return expert_rollout(ToyPushEnv(image_size=image_size, distractor=distractor), seed)


def expert_rollout(env: ToyPushEnv, seed: int) -> dict:
    """``expert_episode`` in a given (already built) toy env, e.g. a variant's subclass. The expert's noise is
    seeded with ``seed + 1``; the episode runs through the one loop (dynamo.envs.episode)."""
    ep = run_episode(env, ToyExpert(env, seed=seed + 1), seed, env.max_steps, terminal_action=TERMINAL_ACTION)
    return demonstration(ep, episode_metrics(ep["infos"]), seed)


def episode_metrics(infos: list[dict]) -> dict:
    """Per-episode numbers from the per-step infos (one per env step, the reset's not among them)."""
    return {"final_distance": float(infos[-1]["distance"]), "success": bool(infos[-1]["success"]),
            "steps": len(infos)}


def aggregate_metrics(per_episode: list[dict]) -> dict:
    return {"success_rate": float(np.mean([m["success"] for m in per_episode])),
            "final_distance_mean": float(np.mean([m["final_distance"] for m in per_episode])),
            "episodes": len(per_episode)}
