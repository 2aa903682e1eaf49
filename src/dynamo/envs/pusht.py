"""Push-T (paper section 4.1, appendix A.3) on gym-pusht 0.1.8, behind dynamo's env contract.

Observation ``{"pixels": (1, H, W, 3) uint8, "state": (5,) float32}`` with state = (agent x, agent y,
block x, block y, block angle in [0, 2 pi)); action = the agent's absolute target position (x, y) in
[0, 512]^2, tracked by the simulator's PD controller for 10 physics steps; episodes end on success
(coverage > 0.95, the env's own rule) or after ``max_steps`` = 300 steps (truncation).
``info["coverage"]`` is the env's coverage: area(block ∩ goal) / area(goal).

Rendering is the simulator's own (pygame, offscreen) at ``image_size`` px and only happens when an
observation is asked for with pixels (``render=False`` gives state-only observations, for planning).
"""

from __future__ import annotations

import os
import sys

os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from dynamo.envs.episode import demonstration, run_episode
from dynamo.errors import DynamoError

try:
    import cv2
    import pygame  # noqa: F401  (gym-pusht draws with it: fail here, with the extra's name, if it is missing)
    from gym_pusht.envs.pusht import PushTEnv as _Sim
except ImportError as e:  # pragma: no cover - exercised only without the extra
    raise ImportError(f"gym-pusht ({e})") from None

MAX_STEPS = 300
SUCCESS_COVERAGE = 0.95  # gym-pusht's success_threshold: coverage strictly above it is a success
ARENA = 512.0
TERMINAL_ACTION = "hold"  # a demonstration the env terminated (success) keeps its last frame, with the last action


class PushTEnv(gym.Env):
    """gym-pusht's PushTEnv with dict observations, a step limit and state set/get by hand."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, image_size: int = 96, seed: int | None = None, max_steps: int = MAX_STEPS, render: bool = True):
        if image_size <= 0:
            raise DynamoError(f"pusht: image size must be positive, got {image_size}")
        self.image_size = int(image_size)
        self.max_steps = int(max_steps)
        self.render_pixels = render
        self.render_mode = "rgb_array"
        self.sim = _Sim(obs_type="state", observation_width=self.image_size, observation_height=self.image_size)
        S = self.image_size
        self.observation_space = spaces.Dict({
            "pixels": spaces.Box(0, 255, (1, S, S, 3), np.uint8),
            "state": spaces.Box(np.zeros(5, np.float32), np.array([ARENA, ARENA, ARENA, ARENA, 2 * np.pi], np.float32),
                                dtype=np.float32),
        })
        self.action_space = spaces.Box(0.0, ARENA, (2,), np.float32)
        self._default_seed = seed
        self.episode_seed: int | None = None
        self.t = 0

    # ---- gymnasium API ---------------------------------------------------------------------------
    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is None and self.episode_seed is None:
            seed = self._default_seed
        super().reset(seed=seed)
        self.sim.reset(seed=seed, options=options)
        self.episode_seed = seed
        self.t = 0
        return self.observation(), {"coverage": float(self.sim._get_coverage()), "is_success": False}

    def step(self, action):
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(2), 0.0, ARENA)  # (2,) target xy
        _, reward, terminated, _, sim_info = self.sim.step(a)
        self.t += 1
        coverage = float(sim_info["coverage"])
        truncated = (not terminated) and self.t >= self.max_steps
        info = {"coverage": coverage, "is_success": bool(terminated)}
        return self.observation(), float(reward), bool(terminated), bool(truncated), info

    def render(self):
        """The current frame, (H, W, 3) uint8 at ``image_size``: gym-pusht's drawing and resize, pixel for
        pixel, but resized straight from the surface's 32-bit buffer (15x cheaper than its RGB copy)."""
        screen = self.sim._draw()  # 512 x 512 pygame surface
        if screen.get_bytesize() != 4 or screen.get_pitch() != 4 * 512 or sys.byteorder != "little":
            return self.sim._render()
        buf = np.frombuffer(screen.get_buffer(), np.uint8).reshape(512, 512, 4)  # (H, W, 4) in mask order
        small = cv2.resize(buf, (self.image_size, self.image_size))
        return np.ascontiguousarray(small[:, :, _rgb_bytes(screen)])

    # ---- state -----------------------------------------------------------------------------------
    def state(self) -> np.ndarray:
        return get_state(self.sim).astype(np.float32)

    def observation(self) -> dict:
        obs = {"state": self.state()}
        if self.render_pixels:
            obs["pixels"] = self.render()[None]  # (1, H, W, 3)
        return obs

    def set_state(self, state) -> None:
        set_state(self.sim, state)

    def coverage(self) -> float:
        return float(self.sim._get_coverage())


def _rgb_bytes(screen) -> list[int]:
    """Byte offsets of R, G, B in one pixel of a 32-bit surface (from its channel masks, little-endian)."""
    return [(m.bit_length() - 1) // 8 for m in screen.get_masks()[:3]]


def get_state(sim) -> np.ndarray:
    """(5,) float64: agent xy, block xy (the body's origin), block angle in [0, 2 pi)."""
    return np.array([*sim.agent.position, *sim.block.position, sim.block.angle % (2 * np.pi)], dtype=np.float64)


def set_state(sim, state) -> None:
    """Put the simulator exactly at ``state`` (velocities zero).

    The angle is set before the position: pymunk rotates a body about its centre of gravity, which for
    the T is not the body origin, so the other order (gym-pusht's legacy ``reset_to_state``) moves the block.
    """
    s = np.asarray(state, dtype=np.float64)
    sim.block.angle = float(s[4])
    sim.block.position = (float(s[2]), float(s[3]))
    sim.block.velocity = (0.0, 0.0)
    sim.block.angular_velocity = 0.0
    sim.agent.position = (float(s[0]), float(s[1]))
    sim.agent.velocity = (0.0, 0.0)
    sim.space.reindex_shapes_for_body(sim.block)
    sim.space.reindex_shapes_for_body(sim.agent)


_COVERAGE_SIM = None


def state_coverage(state) -> float:
    """The env's coverage for a stored (5,) state, recomputed in a fresh simulator."""
    global _COVERAGE_SIM
    if _COVERAGE_SIM is None:
        _COVERAGE_SIM = _Sim(obs_type="state")
        _COVERAGE_SIM.reset(seed=0)
    set_state(_COVERAGE_SIM, state)
    return float(_COVERAGE_SIM._get_coverage())


# ---- dynamo's env-module contract ----------------------------------------------------------------
def make_env(image_size: int = 96, seed: int | None = None, **kw) -> PushTEnv:
    return PushTEnv(image_size=image_size, seed=seed, **kw)


def make_expert(env: PushTEnv, **kw):
    from dynamo.envs.experts.pusht_expert import PushTExpert

    return PushTExpert(env, **kw)


def episode_metrics(infos: list[dict]) -> dict:
    """Per-episode numbers from the per-step infos: the paper reports final coverage."""
    cov = [float(i["coverage"]) for i in infos] or [0.0]
    return {"final_coverage": cov[-1], "max_coverage": max(cov), "success": bool(cov[-1] > SUCCESS_COVERAGE)}


def aggregate_metrics(per_episode: list[dict]) -> dict:
    n = len(per_episode)
    mean = lambda k: float(np.mean([e[k] for e in per_episode])) if n else 0.0  # noqa: E731
    return {
        "final_coverage_mean": mean("final_coverage"),
        "max_coverage_mean": mean("max_coverage"),
        "success_rate": mean("success"),
        "episodes": n,
    }


def expert_episode(seed: int, image_size: int = 96, max_steps: int = MAX_STEPS) -> dict:
    """One scripted-expert demonstration, through the one episode loop (dynamo.envs.episode).

    Returns frames (T, 1, H, W, 3) uint8, state (T, 5) float32, action (T, 2) float32 where frame/state t
    is the observation action t was chosen from. A successful episode ends with the observation that
    reached the goal, paired with a hold action (the last target again: ``TERMINAL_ACTION = "hold"``), so
    its final stored state is a success; ``success`` and ``metrics`` come from the env's own coverage.
    """
    env = make_env(image_size=image_size, max_steps=max_steps)
    ep = run_episode(env, make_expert(env), seed, env.max_steps, terminal_action=TERMINAL_ACTION)
    return demonstration(ep, episode_metrics(ep["infos"]), seed)
