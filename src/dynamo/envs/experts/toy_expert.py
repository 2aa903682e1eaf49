"""The toy world's scripted expert (dynamo.envs.toy): get behind the block, going around it, then push it
through its centre to the target.

It reads the env's true positions (a scripted oracle, not a learned policy) and the world's geometry off the
env (``max_step``, ``r_agent``, ``r_block``), so it imports nothing from the env module. A little seeded
Gaussian noise on each action makes the demonstrations varied.
"""

from __future__ import annotations

import numpy as np


class ToyExpert:
    """Scripted pusher: get behind the block (going around it), then push it through its centre to the target."""

    def __init__(self, env, seed: int = 0, noise: float = 0.004):
        self.env, self.noise = env, noise
        self.rng = np.random.default_rng(seed)

    def reset(self):
        """Reseed the noise from the episode's seed (seed + 1, as the demonstrations are made), so an evaluation of
        the expert gives the same episodes for any number of workers."""
        seed = getattr(self.env, "episode_seed", None)
        if seed is not None:
            self.rng = np.random.default_rng(int(seed) + 1)

    def act(self, obs=None) -> np.ndarray:
        e = self.env
        contact = e.r_agent + e.r_block                   # centre distance at which the agent touches the block
        to_t = e.target - e.block
        dist_t = np.linalg.norm(to_t)
        u = to_t / max(dist_t, 1e-9)
        behind = e.block - u * (contact + 0.02)
        rel = e.agent - e.block
        along = rel @ u                                   # < 0: the agent is behind the block
        lateral = rel - along * u
        aligned = along < -contact * 0.6 and np.linalg.norm(lateral) < 0.012
        if aligned:
            goal = e.block + u * min(dist_t, 0.06)         # push through the centre
        elif along > -contact * 0.5 and np.linalg.norm(rel) < contact + 0.05:
            # in front of or beside the block: go around it, sideways first
            side = lateral / max(np.linalg.norm(lateral), 1e-9) if np.linalg.norm(lateral) > 1e-6 else np.array([-u[1], u[0]])
            goal = e.block + side * (contact + 0.05) - u * 0.03
        else:
            goal = behind
        a = goal - e.agent
        n = np.linalg.norm(a)
        if n > e.max_step:
            a = a / n * e.max_step
        a = a + self.rng.normal(0, self.noise, 2)
        return np.clip(a, -e.max_step, e.max_step).astype(np.float32)
