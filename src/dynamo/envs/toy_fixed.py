"""The toy_robot world made learnable from ~100 demonstrations: registered as env 'toy_fixed'.

Same objects, rendering and scripted expert as ``toy_robot`` (dynamo.envs.toy, distractor "robot": the large grey
arm is the agent's own link, drawn from its base to just behind the agent; the background stripes drift), with a
Push-T-like layout and a more forgiving contact:

- the target is FIXED (``TARGET``, top centre), like Push-T's fixed goal;
- the arm's base is fixed too (``PIVOT``, below the bottom edge), like a robot bolted to the table: the arm is a
  function of the agent's position;
- the block starts anywhere in a wide band across the middle (``BLOCK_LO`` .. ``BLOCK_HI``), the agent in a band
  below it (``AGENT_LO`` .. ``AGENT_HI``): every episode is "get behind the block, push it up to the target";
- contact with friction: a push within ``FRICTION_CONE`` of the contact normal carries the block along with the
  agent (it keeps its side of the pusher) instead of sliding it off along the line of centres. In ``toy_robot``
  pushing a disc with a disc needs the pusher centred to ~0.01 (under a pixel at 64 px); here an off-centre push
  of up to sin(40°) x 0.07 ≈ 0.045 still moves the block straight, so a policy with imperfect perception can push.
- success: the block within ``SUCCESS_RADIUS`` of the target (as in the other toy worlds).

The block's start is the only thing a policy must see that it cannot infer from the agent (or the arm): it is small
(~12 px at 64 px, against ~175 px of arm), and it matters: an MLP on the ground-truth state succeeds in 0.96 of 50
episodes, the same MLP with the block's columns zeroed in 0.14.

``toy_fixed_arm`` (dynamo.envs.toy_fixed_arm, ``fixed_base=False``) places the arm's base at random along the top
or bottom edge as toy_robot does; same trajectories, but the large arm varies far more across episodes. Measured on
100 demos (MLP preset ``toy_fixed`` of dynamo.policies.mlp, success rate): toy_fixed state 0.94 (50 episodes),
random-init ResNet18 pixels 0.82-0.90; toy_fixed_arm state 0.90 (50), random ResNet18 pixels 0.38 (50).
"""

from __future__ import annotations

import numpy as np

from dynamo.envs import toy
from dynamo.envs.toy import (  # noqa: F401
    STATE_NAMES, TERMINAL_ACTION, aggregate_metrics, episode_metrics, make_expert)

TARGET = (0.5, 0.2)          # fixed goal (world units, y down: near the top edge)
PIVOT = (0.5, 1.05)          # fixed base of the arm (just below the bottom edge)
BLOCK_LO, BLOCK_HI = (0.25, 0.5), (0.75, 0.62)
AGENT_LO, AGENT_HI = (0.25, 0.8), (0.75, 0.9)
SUCCESS_RADIUS = 0.05
FRICTION_CONE = 40.0         # degrees: a push this close to the contact normal carries the block along
MAX_STEPS = 80


class ToyFixedEnv(toy.ToyPushEnv):
    def __init__(self, image_size: int = 64, max_steps: int = MAX_STEPS, seed: int | None = None,
                 success_radius: float = SUCCESS_RADIUS, friction_cone: float = FRICTION_CONE, fixed_base: bool = True):
        super().__init__(image_size=image_size, max_steps=max_steps, seed=seed, distractor="robot")
        self.success_radius = float(success_radius)
        self._cos_cone = float(np.cos(np.deg2rad(friction_cone)))
        self.fixed_base = bool(fixed_base)

    def _sample_layout(self, r: np.random.Generator) -> None:
        self.block = r.uniform(BLOCK_LO, BLOCK_HI)
        self.agent = r.uniform(AGENT_LO, AGENT_HI)
        self.target = np.array(TARGET, dtype=np.float64)
        if self.fixed_base:
            self.pivot = np.array(PIVOT, dtype=np.float64)
        else:   # as in toy_robot: the base anywhere along the top or the bottom edge
            bottom = bool(r.integers(2))
            self.pivot = np.array([r.uniform(0.3, 0.7), 1.05 if bottom else -0.05])
        self.arm_base = -np.pi / 2

    def _push(self, agent_before: np.ndarray) -> None:
        contact = toy.R_AGENT + toy.R_BLOCK
        if np.linalg.norm(self.block - self.agent) >= contact:
            return
        move = self.agent - agent_before
        rel = self.block - agent_before
        n0 = rel / max(np.linalg.norm(rel), 1e-9)
        m = np.linalg.norm(move)
        if m > 1e-9 and (move / m) @ n0 >= self._cos_cone:
            # inside the friction cone: the block sticks to the pusher (keeps its side of it) and moves with it
            self.block = np.clip(self.agent + n0 * contact, toy.R_BLOCK, 1 - toy.R_BLOCK)
        else:
            super()._push(agent_before)


def make_env(image_size: int = 64, seed: int | None = None, fixed_base: bool = True, **kw) -> ToyFixedEnv:
    kw.pop("render", None)
    kw.pop("distractor", None)
    return ToyFixedEnv(image_size=image_size, seed=seed, fixed_base=fixed_base, **kw)


def expert_episode(seed: int, image_size: int = 64, fixed_base: bool = True) -> dict:
    """One scripted demonstration (see dynamo.envs.toy.expert_episode)."""
    return toy.expert_rollout(ToyFixedEnv(image_size=image_size, fixed_base=fixed_base), seed)
