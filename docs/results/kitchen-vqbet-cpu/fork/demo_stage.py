"""Which expert stage is a demo in at a given step? Replays the demo's seed with the store's env options."""
import sys, json, numpy as np
from dynamo.data.store import EpisodeStore
from dynamo.envs.kitchen import make_env, make_expert
store = EpisodeStore(sys.argv[1]); opts = dict(store.attrs.get("env_options", {}))
seeds = np.asarray(store.meta("episode_seeds")) if hasattr(store, "meta") else None
import zarr; seeds = np.asarray(zarr.open(sys.argv[1], mode="r")["meta"]["episode_seeds"])
for spec in sys.argv[2:]:
    ep, lo, hi = map(int, spec.split(":"))
    env = make_env(image_size=16, render=False, **opts); ex = make_expert(env)
    obs, _ = env.reset(seed=int(seeds[ep])); ex.reset()
    out = []
    for t in range(hi + 1):
        a = ex.act(obs)
        if t >= lo:
            out.append(f"{t}:{ex.phase}/{ex.stage.split(' [')[0]} |a|{np.linalg.norm(a[:7]):.2f}")
        obs, *_ = env.step(a)
    print(f"demo {ep} (seed {seeds[ep]}, tasks {env.tasks}):", "; ".join(out))
