"""dynamo reproduce: one of the paper's comparison tables (1, 3, 4, 5, 6), every stage cached under REPORT.

The stages, the cache and the report are :mod:`dynamo.experiments.reproduce`; this module is the command line.
"""

from __future__ import annotations


def add_parser(sub):
    p = sub.add_parser("reproduce", help="the paper's comparison tables (1, 3, 4, 5, 6), cached and resumable",
                       description=__doc__.split("\n\n")[0])
    p.add_argument("--table", type=int, required=True, choices=[1, 3, 4, 5, 6])
    p.add_argument("--scale", default="mini", choices=["mini", "paper"],
                   help="mini: a 2-core CPU (budgets in dynamo.experiments.tables.MINI_BUDGETS); "
                        "paper: the paper's settings (GPU)")
    p.add_argument("--envs", default=None, help="comma list of pusht, toy, blockpush, kitchen, libero_goal (default: pusht; Table 5: toy)")
    p.add_argument("--seeds", type=int, default=1, help="seeds 0..N-1 (pretraining, policy and evaluation seed)")
    p.add_argument("--out", required=True, help="report folder (the cache lives here too)")
    p.add_argument("--policy", default=None,
                   help="vqbet | diffusion | mlp | knn, or a comma list (default: the scale's; Table 3: all four)")
    p.add_argument("--methods", default=None, help="comma list of rows to run (default: all rows of the table)")
    p.add_argument("--proprio", action="store_true", help="append the agent position (first 2 state dims) to the policy input")
    for name in ("imagenet", "r3m", "vc1", "mvp"):
        p.add_argument(f"--{name}", default=None, metavar="PATH", help=f"{name} weights file (rows without it: 'weights missing')")
    p.add_argument("--share-pretraining", action="store_true",
                   help="pretrain each representation once (seed 0); seeds vary only the policy and the evaluation")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a budget entry, dotted for nested ones: --set pretrain_images=30000 "
                        "--set image_size.pusht=96 --set policy_overrides.mlp.steps=500")
    p.add_argument("--dry-run", action="store_true",
                   help="list the stages (finished or to run) and the time-left estimate from REPORT/stages.jsonl; run nothing")
    p.add_argument("--timings-from", action="append", default=[], metavar="REPORT",
                   help="also estimate from another report's stage timings (REPORT or REPORT/stages.jsonl)")
    p.add_argument("--device", default=None)
    p.add_argument("--no-progress", action="store_true", help="no per-step progress bars (the stage lines remain)")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON line")
    p.set_defaults(func=run)


def _csv(text):
    return [t.strip() for t in text.split(",") if t.strip()] if text else None


def run(args) -> int:
    from dynamo.cli import print_json
    from dynamo.config import parse_sets
    from dynamo.experiments.reproduce import reproduce
    import contextlib

    from dynamo.outputs import check_output, claimed

    overrides = parse_sets(args.set)
    weights = {k: getattr(args, k) for k in ("imagenet", "r3m", "vc1", "mvp") if getattr(args, k)}
    # the output rule (dynamo.outputs): REPORT is new, empty or an earlier reproduce's, which a rerun continues;
    # a dry run checks it and writes nothing
    if args.dry_run:
        check_output(args.out, verb="reproduce", resume=True, lock=False)
    with (contextlib.nullcontext() if args.dry_run else claimed(args.out, verb="reproduce", resume=True)):
        result = reproduce(args.table, scale=args.scale, envs=_csv(args.envs), seeds=args.seeds, out=args.out,
                           policies=_csv(args.policy), methods=_csv(args.methods), proprio=args.proprio,
                           weights=weights, budget_overrides=overrides, share_pretraining=args.share_pretraining,
                           device=args.device, progress=not args.no_progress, dry_run=args.dry_run,
                           timings_from=args.timings_from)
    print(result["table_text"])
    if args.json:
        print_json({k: v for k, v in result.items() if k not in ("table_text",)})
    return 1 if result["failed"] else 0
