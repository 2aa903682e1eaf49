"""The one episode loop: a policy acting in an env from a seeded reset, for demonstrations and evaluation alike.

Every scripted demonstration (each env module's ``expert_episode``, which ``dynamo collect`` stores) and every
evaluated episode (``dynamo.eval.rollout``) runs through ``run_episode``, so the two cannot drift apart:

- ``env.reset(seed=seed)``; the env's action space is seeded with the same seed (a random policy samples from
  it); then ``policy.reset()`` (a scripted expert reads the env's reset state or seed here: Block Pushing's
  oracle picks its mode from it, Push-T's expert seeds its planner with it).
- At step t the policy sees observation t and returns action t; the two are recorded together, so
  ``frames[t]`` / ``state[t]`` is what ``action[t]`` was chosen from. ``infos[t]`` is the info of the step
  that action t caused; the reset's info is not among them, so ``len(infos)`` is the number of env steps.
- The episode ends when the env terminates it (the task is done) or truncates it (its own step limit), or
  after ``max_steps`` steps.

The terminal frame. The observation that the last step produced was never acted on, so it has no action of
its own. Each env module declares what its demonstrations do with it, as ``TERMINAL_ACTION``:

- ``"hold"`` (Push-T, absolute target-position actions): keep it, paired with the last action again ("stay");
- ``"zero"`` (Block Pushing, delta actions): keep it, paired with a zero action ("do not move");
- ``None`` (the toy worlds): drop it; the stored episode ends with the last observation acted on.

The frame is kept only when the env *terminated* the episode -- for every env here that is its success test
(Push-T: coverage > 0.95, Block Pushing: both blocks in targets, the toy: block on the target) -- never after
a truncation or the ``max_steps`` cut, so a kept frame makes the stored final state a success. Evaluation asks
for no terminal frame and finds the last observation in ``final_obs`` (its videos end on it).
"""

from __future__ import annotations

import numpy as np

TERMINAL_ACTIONS = (None, "hold", "zero")


def run_episode(env, policy, seed: int, max_steps: int, record: bool = True,
                terminal_action: str | None = None, options: dict | None = None) -> dict:
    """Roll ``policy`` (``reset()``, ``act(obs) -> action``) out in ``env`` from ``env.reset(seed=seed)``
    (``env.reset(seed=seed, options=options)`` when reset ``options`` are given: the kitchen's planned tasks).

    Returns ``frames`` (T, V, H, W, 3) uint8 (None unless ``record``), ``state`` (T, ds), ``action`` (T, da)
    float32, ``infos`` (one per env step), ``final_obs`` (the last observation), ``terminated`` and
    ``truncated``. T = len(infos), plus one when the terminal frame is kept (see the module docstring).
    """
    if terminal_action not in TERMINAL_ACTIONS:
        raise ValueError(f"terminal_action must be one of {TERMINAL_ACTIONS}, got {terminal_action!r}")
    obs, _ = env.reset(seed=int(seed)) if options is None else env.reset(seed=int(seed), options=options)
    if hasattr(env, "action_space"):        # the toy world runs without gymnasium, and then has none
        env.action_space.seed(int(seed))
    policy.reset()
    frames, states, actions, infos = [], [], [], []
    terminated = truncated = False
    for _ in range(int(max_steps)):
        action = np.asarray(policy.act(obs), dtype=np.float32)
        if record:
            frames.append(obs["pixels"])
        states.append(obs["state"])
        actions.append(action)
        obs, _, terminated, truncated, info = env.step(action)
        infos.append(info)
        if terminated or truncated:
            break
    if terminated and terminal_action is not None:
        if record:
            frames.append(obs["pixels"])
        states.append(obs["state"])
        actions.append(actions[-1] if terminal_action == "hold" else np.zeros_like(actions[-1]))
    return {"frames": np.stack(frames) if record else None, "state": np.stack(states), "action": np.stack(actions),
            "infos": infos, "final_obs": obs, "terminated": bool(terminated), "truncated": bool(truncated)}


def demonstration(ep: dict, metrics: dict, seed: int) -> dict:
    """What ``expert_episode`` returns, from a ``run_episode`` result and the env's ``episode_metrics`` of it:
    frames, state, action, ``success`` and ``metrics`` (those numbers plus ``steps``, the env steps taken, and
    the ``seed``). ``dynamo collect`` keeps the episode when ``success`` is true."""
    metrics = {**metrics, "steps": len(ep["infos"]), "seed": int(seed)}
    return {"frames": ep["frames"], "state": ep["state"], "action": ep["action"], "success": bool(metrics["success"]),
            "metrics": metrics}
