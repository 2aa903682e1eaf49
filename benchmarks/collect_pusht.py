"""Push-T demonstration collection speed: episodes per minute with 1 and 2 workers at 96 px, where an
episode's time goes (expert planning vs rendering), and the time 200 demonstrations take.

    python benchmarks/collect_pusht.py [--episodes 6] [--image-size 96]

Wall-clock rates depend on how loaded the machine is (the load average is printed with them); CPU seconds
per episode (this process + worker processes) do not, and give the extrapolation for an idle machine.
"""

import argparse
import os
import resource
import tempfile
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

from dynamo.envs import pusht  # noqa: E402
from dynamo.envs.collect import collect  # noqa: E402
from dynamo.envs.episode import run_episode  # noqa: E402


class TimedExpert:
    """Push-T's expert, timed: before each action it renders the frame (the env itself renders nothing), then plans."""

    def __init__(self, env):
        self.env, self.expert = env, pusht.make_expert(env)
        self.plan_s = self.render_s = 0.0

    def reset(self):
        self.expert.reset()

    def act(self, obs):
        t0 = time.perf_counter()
        self.env.render()
        t1 = time.perf_counter()
        action = self.expert.act(obs)
        self.render_s, self.plan_s = self.render_s + t1 - t0, self.plan_s + time.perf_counter() - t1
        return action


def split_one_episode(seed: int, size: int) -> dict:
    """Time one expert episode (the one episode loop), split into planning (expert.act), env steps and rendering."""
    env = pusht.make_env(image_size=size, render=False)
    expert = TimedExpert(env)
    t0 = time.perf_counter()
    ep = run_episode(env, expert, seed, env.max_steps, record=False)
    total = time.perf_counter() - t0
    return {"steps": len(ep["infos"]), "plan_s": expert.plan_s, "step_s": total - expert.plan_s - expert.render_s,
            "render_s": expert.render_s}


def _cpu() -> float:
    """CPU seconds used by this process and its finished children."""
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--episodes", type=int, default=6)
    p.add_argument("--image-size", type=int, default=96)
    p.add_argument("--seed", type=int, default=77)
    args = p.parse_args()
    print(f"load average before: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    s = split_one_episode(args.seed * 100_000, args.image_size)
    tot = s["plan_s"] + s["step_s"] + s["render_s"]
    print(f"one episode ({s['steps']} steps): planning {s['plan_s']:.2f} s ({s['plan_s'] / tot:.0%}), env steps "
          f"{s['step_s']:.2f} s, rendering {s['render_s']:.2f} s ({1e3 * s['render_s'] / s['steps']:.1f} ms/frame)")
    rates, cpu = {}, {}
    with tempfile.TemporaryDirectory() as tmp:
        for w in (1, 2):
            t0 = time.perf_counter()
            c0 = _cpu()
            store = collect("pusht", args.episodes, image_size=args.image_size, seed=args.seed, out=f"{tmp}/w{w}",
                            workers=w, progress=False)
            dt = time.perf_counter() - t0
            cpu[w] = (_cpu() - c0) / args.episodes
            rates[w] = args.episodes / dt * 60
            print(f"workers={w}: {args.episodes} episodes ({store.n_steps} steps) in {dt:.1f} s -> "
                  f"{rates[w]:.1f} episodes/min, {store.n_steps / dt:.0f} frames/s, {cpu[w]:.2f} CPU s/episode; "
                  f"store {sum(f.stat().st_size for f in __import__('pathlib').Path(store.path).rglob('*') if f.is_file()) / 2**20:.1f} MiB")
    print(f"speed-up 2 vs 1 worker: {rates[2] / rates[1]:.2f}x")
    for w in (1, 2):
        print(f"200 demonstrations at {args.image_size} px with {w} worker(s): ~{200 / rates[w]:.0f} min")
    print(f"idle-machine estimate: 200 demonstrations = {200 * cpu[1] / 60:.1f} CPU-min -> ~{200 * cpu[1] / 60:.1f} min "
          f"with 1 worker, ~{200 * cpu[2] / 120:.1f} min with 2 workers on 2 free cores")
    print(f"load average after: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
