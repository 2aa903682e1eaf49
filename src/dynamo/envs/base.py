"""Environments behind gymnasium's API, their scripted experts, and a registry by name.

Contract (every env in dynamo.envs):
- ``make_env(name, image_size=..., seed=...)`` returns a ``gymnasium.Env`` whose observation is a dict
  ``{"pixels": (V, H, W, 3) uint8, "state": (ds,) float32}``; ``step(action)`` returns gymnasium's 5-tuple
  and ``info`` carries the benchmark's per-step quantities (e.g. ``coverage`` for Push-T).
- ``make_expert(name, env)`` returns an object with ``reset()`` and ``act(obs) -> action`` (it may read the
  env's internal state: it is a scripted oracle, not a learned policy; the experts live in dynamo.envs.experts).
- ``episode_metrics(name, infos)`` turns the list of per-step ``info`` dicts of one episode (one per env
  step; the reset's info is not among them) into the benchmark's per-episode numbers (e.g.
  ``final_coverage``), and ``aggregate_metrics(name, per_episode)`` into the reported means.
- the module's ``expert_episode(seed, image_size)`` (what ``dynamo collect`` stores) runs its expert through
  the one episode loop, ``dynamo.envs.episode.run_episode``, which evaluation (``dynamo.eval.rollout``) uses
  too; the module's ``TERMINAL_ACTION`` (``"hold"``, ``"zero"`` or None) declares whether a demonstration
  the env terminated keeps its terminal observation, and with which action (see dynamo.envs.episode).
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass

from dynamo.errors import DynamoError


@dataclass
class EnvSpec:
    name: str
    module: str                 # module that defines make_env / make_expert / episode_metrics / aggregate_metrics
    description: str = ""
    max_steps: int = 300
    n_views: int = 1


REGISTRY: dict[str, EnvSpec] = {
    "toy": EnvSpec("toy", "dynamo.envs.toy", "procedural world: a small pushed block, a large arm swinging on its own", 80, 1),
    "toy_jumpy": EnvSpec("toy_jumpy", "dynamo.envs.toy_jumpy", "toy world, the arm and stripes jump at random", 80, 1),
    "toy_robot": EnvSpec("toy_robot", "dynamo.envs.toy_robot", "toy world, the large arm is the agent's own link", 80, 1),
    "toy_fixed": EnvSpec("toy_fixed", "dynamo.envs.toy_fixed", "toy_robot with a fixed target and arm base, block and "
                         "agent starting in bands: learnable from ~100 demos", 80, 1),
    "toy_fixed_arm": EnvSpec("toy_fixed_arm", "dynamo.envs.toy_fixed_arm", "toy_fixed with the arm's base at random "
                             "(top or bottom edge) per episode, as in toy_robot", 80, 1),
    "pusht": EnvSpec("pusht", "dynamo.envs.pusht", "Push-T (gym-pusht), coverage of the goal area", 300, 1),
    "blockpush": EnvSpec("blockpush", "dynamo.envs.blockpush", "two blocks, two targets, two views (pybullet)", 350, 2),
    "kitchen": EnvSpec("kitchen", "dynamo.envs.kitchen", "Franka Kitchen (mujoco): 4 of 7 appliance tasks per episode, "
                       "tasks completed (/4)", 400, 1),
    "libero_goal": EnvSpec("libero_goal", "dynamo.envs.libero_goal", "LIBERO Goal (robosuite/mujoco): one scene, 10 goals, "
                           "two cameras (agentview, wrist), goal-conditioned success", 300, 2),
}
# the pip extra that brings an env's simulator, where it is not named like the env
EXTRA = {"libero_goal": "libero"}


def get_spec(name: str) -> EnvSpec:
    if name not in REGISTRY:
        raise DynamoError(f"unknown environment {name!r}; known: {', '.join(sorted(REGISTRY))}")
    return REGISTRY[name]


def env_module(name: str):
    spec = get_spec(name)
    try:
        return importlib.import_module(spec.module)
    except ImportError as e:
        extra = EXTRA.get(name, name)
        raise DynamoError(f"environment {name!r} needs extra packages ({e}); try: pip install 'dynamo[{extra}]'") from None


def make_env(name: str, **kwargs):
    return env_module(name).make_env(**kwargs)


def make_expert(name: str, env):
    return env_module(name).make_expert(env)


def episode_metrics(name: str, infos: list[dict]) -> dict:
    return env_module(name).episode_metrics(infos)


def aggregate_metrics(name: str, per_episode: list[dict]) -> dict:
    return env_module(name).aggregate_metrics(per_episode)

