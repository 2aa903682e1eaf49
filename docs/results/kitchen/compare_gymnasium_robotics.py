"""gymnasium-robotics' own FrankaKitchen-v1 (1.4.2, mujoco 3.3.7), for comparison with dynamo.envs.kitchen:
env steps/s with uniform random actions, without rendering and with render_mode="rgb_array" at 128 px (its
defaults: 2560x1920 offscreen buffer with 8x MSAA, 4096-px shadow maps, reflections). Prints JSON.

    MUJOCO_GL=egl OMP_NUM_THREADS=1 python docs/results/kitchen/compare_gymnasium_robotics.py
"""

import json
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import gymnasium_robotics  # noqa: E402

gym.register_envs(gymnasium_robotics)


def rate(render: bool, steps: int) -> float:
    kw = {"render_mode": "rgb_array", "width": 128, "height": 128} if render else {}
    env = gym.make("FrankaKitchen-v1", **kw)
    env.reset(seed=0)
    env.action_space.seed(0)
    env.step(env.action_space.sample())
    if render:
        env.render()
    t0 = time.perf_counter()
    for _ in range(steps):
        env.step(env.action_space.sample())
        if render:
            env.render()
    r = steps / (time.perf_counter() - t0)
    env.close()
    return r


print(json.dumps({"FrankaKitchen-v1_steps_per_s": {"no_render": round(rate(False, 300), 1),
                                                    "render_128": round(rate(True, 10), 2)}}))
