"""Roll a policy out for N seeded episodes and report the benchmark's metric (Push-T: mean final coverage,
plus max coverage and success rate), per-episode JSON and videos.

    dynamo eval --policy expert|random|POLICY_DIR --env pusht --episodes N [--workers W] [--video DIR] [--json]
"""

from __future__ import annotations

from pathlib import Path


def add_parser(sub):
    p = sub.add_parser("eval", help="rollouts with the benchmark's metric, per-episode JSON, videos",
                       description=__doc__.split("\n\n")[0])
    p.add_argument("--policy", required=True, help="expert | random | a policy folder (dynamo train-policy output)")
    p.add_argument("--env", default=None,
                   help="environment name (pusht, blockpush, kitchen, libero_goal, toy; default: the policy's training env, "
                        "else pusht); libero_goal: episode i has goal i %% 10, so --episodes 100 is 10 per goal; "
                        "kitchen with a task-conditioned policy: episode i does its task i %% n (its trained orders)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="change a run-time setting of the trained policy, e.g. --set temperature=0 (VQ-BeT: argmax "
                        "codes), --set action_horizon=4; recorded in the report")
    p.add_argument("--episodes", type=int, default=100, help="number of seeded rollouts (the paper: 100)")
    p.add_argument("--workers", type=int, default=1, help="parallel worker processes")
    p.add_argument("--seed", type=int, default=0, help="evaluation seed S: episode i uses env seed 10**9 + S*100000 + i")
    p.add_argument("--image-size", type=int, default=None,
                   help="observation size in px (default: the policy's, else 96)")
    p.add_argument("--max-steps", type=int, default=None, help="step limit (default: the env's)")
    p.add_argument("--video", default=None, metavar="DIR", help="write videos of the first --n-videos episodes here")
    p.add_argument("--n-videos", type=int, default=4, help="how many episodes to film (the first ones)")
    p.add_argument("--out", default=None, help="JSON report with per-episode results (default: DIR/eval.json with --video)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace an earlier eval's report / videos (only its own files; others stay)")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object on the last line")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    from dynamo.errors import DynamoError
    from dynamo.cli import print_json
    from dynamo.config import parse_sets
    from dynamo.envs.base import get_spec
    from dynamo.eval.rollout import MAX_TASK_LINES, claim_outputs, evaluate, inside, policy_factory

    if args.env is not None:
        get_spec(args.env)
    overrides = parse_sets(args.set)
    factory, name, policy_size, trained_env = policy_factory(args.policy, args.env, overrides)
    if args.env is None:
        args.env = trained_env or "pusht"
    elif trained_env and trained_env != args.env:
        raise DynamoError(f"{name}: a policy for {trained_env!r} cannot be evaluated on {args.env!r} (use --env {trained_env})")
    image_size = args.image_size or policy_size or 96
    out = args.out or (str(Path(args.video) / "eval.json") if args.video else None)
    with claim_outputs(args.policy, args.video, out, args.overwrite):
        result = evaluate(args.env, factory, args.episodes, seed=args.seed, workers=args.workers,
                          image_size=image_size, video_dir=args.video, n_videos=args.n_videos,
                          max_steps=args.max_steps, out=out, progress=not args.no_progress, overrides=overrides)
    s = {"policy": name, **result["summary"], "image_size": image_size}
    if out:
        s["report"] = out
    videos = [e["video"] for e in result["episodes"] if "video" in e]
    if videos:
        s["videos"] = videos
    if args.video:
        from dynamo.outputs import mark

        mine = [Path(v).name for v in videos] + ([Path(out).name] if inside(out, args.video) else [])
        mark(args.video, "eval", mine)
    keys = [k for k in ("final_coverage_mean", "max_coverage_mean", "blocks_in_target_mean", "p1", "p2",
                        "tasks_completed_mean", "final_distance_mean", "success_rate") if k in s]
    hist = (", tasks 0-4: " + " ".join(f"{h:.2f}" for h in s["tasks_completed_hist"])) if "tasks_completed_hist" in s else ""
    print(f"{args.env} / {name}: " + ", ".join(f"{k} {s[k]:.3f}" for k in keys) + hist
          + f" over {s['episodes']} episodes ({s['env_steps_per_s']:.0f} env steps/s)")
    tasks = s.get("per_task") or {}
    if s.get("success_per_goal"):                          # LIBERO Goal: each goal's success (per_task in the JSON)
        for goal, rate in s["success_per_goal"].items():
            print(f"  {goal}: {rate:.2f}")
    elif len(tasks) > MAX_TASK_LINES:                      # the kitchen's many task orders: a line each would bury it
        print(f"  {len(tasks)} tasks: per-task numbers in --out/--json")
    else:                                                  # a task-conditioned policy's episodes, by task
        for task, t in tasks.items():
            print(f"  {task}: " + ", ".join(f"{k} {t[k]:.3f}" for k in keys if k in t) + f" over {t['episodes']} episodes")
    if args.json:
        print_json(s)
    return 0
