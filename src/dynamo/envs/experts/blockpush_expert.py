"""The Block Pushing scripted oracle (dynamo.envs.blockpush): push each block from behind toward its target.

Its *mode* -- which block first, same- or opposite-coloured targets -- is one of ``MODES``; by default it is
``mode_for_seed`` of the env's reset seed (``MODES[seed % 4]``), so consecutive seeds are balanced. Travel
between pushes goes through waypoints on circles around the blocks (never through them); a push whose straight
path would hit the other block is split in two legs via a point beside that block.

The oracle reads the env's true state (``effector_xy()``, ``block_poses()``, ``target_xy``, ``effector_target``):
a scripted oracle, not a learned policy. Block index 0 is the red block, 1 the green one (the env's ``BLOCKS``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dynamo.errors import DynamoError

MODES = (  # (first block, target pairing)
    ("red", "same"), ("red", "opposite"), ("green", "same"), ("green", "opposite"),
)


def mode_for_seed(seed: int) -> tuple[str, str]:
    """Balanced modes over consecutive seeds: MODES[seed % 4]."""
    return MODES[seed % len(MODES)]


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v)
    return v / n if n > 1e-9 else np.zeros_like(v)


def _segment_distance(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> tuple[float, float]:
    """Distance from point c to segment ab, and the position (0..1) of the closest point along it."""
    ab = b - a
    t = float(np.clip(np.dot(c - a, ab) / max(np.dot(ab, ab), 1e-12), 0.0, 1.0))
    return float(np.linalg.norm(a + t * ab - c)), t


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


@dataclass
class OracleConfig:
    speed: float = 0.03           # m/step while travelling
    push_speed: float = 0.02      # m/step while pushing (slows near the goal)
    clearance: float = 0.06       # keep the pusher this far from block centres while travelling
    contact: float = 0.036        # pusher-to-block-centre distance when pushing
    pre_push: float = 0.075       # where the approach ends, behind the block
    done_tol: float = 0.015       # a block is placed when this close to its target...
    undone_tol: float = 0.035     # ...and needs pushing again if it drifts this far
    via_clearance: float = 0.075  # a push path closer than this to the other block goes around it
    via_offset: float = 0.095


class PushOracle:
    """Push each block from behind toward its target, in the order and pairing given by the mode.

    Travel between pushes goes through waypoints on circles around the blocks (never through them); a push
    whose straight path would hit the other block is split in two legs via a point beside that block.
    """

    def __init__(self, env, cfg: OracleConfig | None = None, seed: int | None = None):
        self.env = env.unwrapped if hasattr(env, "unwrapped") else env
        self.cfg = cfg or OracleConfig()
        self.rng = np.random.default_rng(seed)
        self.reset()

    def reset(self, mode: tuple[str, str] | None = None):
        """Start an episode in ``mode``; by default ``mode_for_seed`` of the env's last reset seed (random
        if the env was reset without one), so seeded rollouts are deterministic and balanced."""
        if mode is None:
            seed = getattr(self.env, "episode_seed", None)
            mode = mode_for_seed(seed) if seed is not None else MODES[int(self.rng.integers(len(MODES)))]
        self.mode = tuple(mode)
        first, pairing = self.mode
        if self.mode not in MODES:
            raise DynamoError(f"blockpush oracle: unknown mode {mode!r}; known: {MODES}")
        order = [0, 1] if first == "red" else [1, 0]
        self.plan = [(b, b if pairing == "same" else 1 - b) for b in order]   # (block, target) legs
        self.placed = [False, False]
        self.pushing = False
        self.via: dict[int, np.ndarray | None] = {}

    # geometry of the current situation
    def _goal(self, b: int, bxy: np.ndarray, goal: np.ndarray, other: np.ndarray) -> np.ndarray:
        """Where block b is pushed next: its target, or a via point beside the other block."""
        c = self.cfg
        if b not in self.via:
            dist, t = _segment_distance(bxy, goal, other)
            if dist < c.via_clearance and 0.0 < t < 1.0:
                d = _unit(goal - bxy)
                n = np.array([-d[1], d[0]])
                side = np.sign(np.dot(bxy - other, n)) or (1.0 if other[0] > 0.4 else -1.0)
                self.via[b] = other + side * c.via_offset * n
            else:
                self.via[b] = None
        via = self.via[b]
        if via is not None and np.linalg.norm(bxy - via) < 0.03:
            self.via[b] = via = None
        return goal if via is None else via

    def _waypoint(self, e: np.ndarray, goal: np.ndarray, blocks: np.ndarray) -> np.ndarray:
        """Next point on a collision-free path from e to goal: goal itself, or a step around a block."""
        R = self.cfg.clearance
        hits = []
        for cxy in blocks:
            dist, t = _segment_distance(e, goal, cxy)
            if dist < R and np.linalg.norm(goal - cxy) > 0.9 * R:
                hits.append((t, cxy))
        if not hits:
            return goal
        cxy = min(hits, key=lambda h: h[0])[1]
        v = e - cxy
        r = np.linalg.norm(v)
        if r < 0.95 * R:                                  # too close: step straight out first
            return cxy + _unit(v) * 1.15 * R
        th_e, th_g = math.atan2(v[1], v[0]), math.atan2(*(goal - cxy)[::-1])
        dth = _wrap(th_g - th_e)
        th = th_e + math.copysign(min(abs(dth), math.pi / 4), dth)
        return cxy + 1.15 * R * np.array([math.cos(th), math.sin(th)])

    def _toward(self, point: np.ndarray, speed: float) -> np.ndarray:
        """Action moving the effector target toward point by at most speed."""
        delta = point - self.env.effector_target
        n = np.linalg.norm(delta)
        return delta if n <= speed else delta / n * speed

    def act(self, obs=None) -> np.ndarray:
        env, c = self.env, self.cfg
        e, blocks, targets = env.effector_xy(), env.block_poses()[:, :2], env.target_xy
        for i, (b, t) in enumerate(self.plan):
            dist = np.linalg.norm(blocks[b] - targets[t])
            if self.placed[i] and dist > c.undone_tol:
                self.placed[i] = False
            elif not self.placed[i] and dist < c.done_tol:
                self.placed[i], self.pushing = True, False
        todo = [i for i in range(len(self.plan)) if not self.placed[i]]
        if not todo:                                       # both placed: back off and wait
            return np.zeros(2, np.float32)
        b, t = self.plan[todo[0]]
        bxy, other = blocks[b], blocks[1 - b]
        goal = self._goal(b, bxy, targets[t], other)
        d = _unit(goal - bxy)
        rel = e - bxy
        behind, lateral = -float(np.dot(rel, d)), abs(float(d[0] * rel[1] - d[1] * rel[0]))
        if self.pushing and (lateral > 0.015 or not 0.015 < behind < 0.07):
            self.pushing = False                           # lost the block: approach again
        if not self.pushing:
            pre = bxy - c.pre_push * d
            if np.linalg.norm(e - pre) < 0.012 or (lateral < 0.006 and c.contact - 0.01 < behind < c.pre_push + 0.01):
                self.pushing = True
            else:
                wp = self._waypoint(e, pre, np.stack([bxy, other]))
                return self._toward(wp, c.speed).astype(np.float32)
        speed = float(np.clip(0.5 * np.linalg.norm(goal - bxy), 0.005, c.push_speed))
        return self._toward(bxy - c.contact * d + speed * d, c.speed).astype(np.float32)
