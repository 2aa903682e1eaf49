"""LIBERO Goal: the scripted expert's success and episode length per goal, and the env's steps/s.

    OMP_NUM_THREADS=1 python benchmarks/libero_expert.py [--seeds 20] [--first 0] [--goals 0,1,...] [--max-steps 300]
        [--json]

For each goal g, the expert (``dynamo.envs.experts.libero_expert``) runs through dynamo's episode loop
(``run_episode``, physics only, no pixels) on seeds ``10**9 + 1000 * g + i``, i = ``--first`` ..
``--first + --seeds - 1`` (far from the seeds 0..10**6 that collection uses). Success is the env's
``info["success"]`` (LIBERO's own goal predicate; the episode terminates on it). Prints per goal: successes /
seeds, mean and max env steps over all its episodes (a failure counts its full ``--max-steps``), the failed seeds;
then the overall success rate and env steps/s (expert included). ``--json`` prints one JSON object on the last
line.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from dynamo.envs.episode import run_episode  # noqa: E402
from dynamo.envs.libero_goal import GOALS, MAX_STEPS, make_env, make_expert  # noqa: E402


def seed_for(goal: int, i: int) -> int:
    return 10**9 + 1000 * goal + i


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--first", type=int, default=0, help="index i of the first seed of each goal")
    ap.add_argument("--goals", type=str, default=",".join(str(g) for g in range(len(GOALS))))
    ap.add_argument("--max-steps", type=int, default=MAX_STEPS)
    ap.add_argument("--json", action="store_true", help="print one JSON object on the last line")
    args = ap.parse_args()
    goals = [int(g) for g in args.goals.split(",") if g.strip()]

    t0 = time.perf_counter()
    env = make_env(render=False, max_steps=args.max_steps)
    build_s = time.perf_counter() - t0
    expert = make_expert(env)
    per_goal, steps_total, sim_s = {}, 0, 0.0
    print(f"{'goal':<48} {'success':>8} {'mean':>6} {'max':>5}  failed seeds")
    for g in goals:
        env.fixed_goal = g          # run_episode resets with the seed only; the env then keeps this goal
        ok, lengths, failed = [], [], []
        for i in range(args.first, args.first + args.seeds):
            seed = seed_for(g, i)
            t = time.perf_counter()
            ep = run_episode(env, expert, seed, args.max_steps, record=False)
            sim_s += time.perf_counter() - t
            assert env.goal == g
            success = any(bool(info["success"]) for info in ep["infos"])
            ok.append(success)
            lengths.append(len(ep["infos"]))
            steps_total += len(ep["infos"])
            if not success:
                failed.append(seed)
        per_goal[GOALS[g]] = {"goal": g, "success": int(sum(ok)), "episodes": len(ok),
                              "mean_steps": float(np.mean(lengths)), "max_steps": int(max(lengths)),
                              "failed_seeds": failed}
        r = per_goal[GOALS[g]]
        print(f"{g} {GOALS[g]:<46} {r['success']:>4}/{r['episodes']:<3} {r['mean_steps']:>6.1f} {r['max_steps']:>5}  "
              f"{' '.join(str(s) for s in failed)}", flush=True)
    del expert, env         # before the interpreter's exit: robosuite's EGL context complains if freed after
    gc.collect()
    n = sum(r["episodes"] for r in per_goal.values())
    succ = sum(r["success"] for r in per_goal.values())
    out = {"success_rate": succ / max(n, 1), "episodes": n, "seeds_per_goal": args.seeds, "first": args.first,
           "max_steps": args.max_steps, "min_goal_success": min((r["success"] / r["episodes"]
                                                                  for r in per_goal.values()), default=0.0),
           "mean_steps": steps_total / max(n, 1), "env_steps": steps_total,
           "steps_per_s": steps_total / max(sim_s, 1e-9), "build_s": round(build_s, 1),
           "wall_s": round(time.perf_counter() - t0, 1), "per_goal": per_goal}
    print(f"overall: {succ}/{n} = {out['success_rate']:.3f} (worst goal {out['min_goal_success']:.2f}), "
          f"mean steps {out['mean_steps']:.1f}, {out['steps_per_s']:.1f} env steps/s (expert included), "
          f"wall {out['wall_s']} s")
    if args.json:
        print(json.dumps(out))


if __name__ == "__main__":
    main()
