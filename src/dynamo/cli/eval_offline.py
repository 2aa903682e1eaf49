"""dynamo eval-offline: replay held-out demonstrations through a policy; action MSE per dimension, plots.

    dynamo eval-offline --data data/sponge --holdout 2 --write-train data/sponge-train   # the training demos
    dynamo eval-offline --policy runs/sponge-knn --data data/sponge --holdout 2 --out reports/sponge

The first form writes every episode except the held-out ones into their own store, to pretrain and fit on;
the second replays the held-out ones (reset per episode, one act() per recorded frame) and writes REPORT/
(report.json, episode_<e>.png, mse_per_dim.png). See dynamo.eval.offline for the definitions.
"""

from __future__ import annotations

import argparse

from dynamo.errors import DynamoError


def add_parser(sub):
    p = sub.add_parser("eval-offline", help="action error of a policy on held-out demonstrations (real-robot check)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--policy", help="policy folder (dynamo train-policy --out)")
    p.add_argument("--data", required=True, help="episode store holding the demonstrations")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--episodes", help="held-out episodes, 0-based: 5,6 or 4-6")
    g.add_argument("--holdout", type=int, help="hold out the last K episodes (default: 1)")
    p.add_argument("--out", help="report folder to write (report.json + PNG plots)")
    p.add_argument("--write-train", metavar="TRAIN_DATA",
                   help="instead of evaluating: write the episodes that are not held out as a new store")
    p.add_argument("--replan", action="store_true",
                   help="query the policy at every step (action_horizon 1) instead of executing its chunks")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="change a run-time setting of the policy, e.g. --set temperature=0 (VQ-BeT: argmax codes)")
    p.add_argument("--no-plots", action="store_true")
    p.add_argument("--overwrite", action="store_true",
                   help="replace an earlier eval-offline output in --out / --write-train (only its own files)")
    p.add_argument("--device", default="cpu")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--json", action="store_true", help="print the report as one JSON line (last line)")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    from dynamo.cli import print_json
    from dynamo.config import parse_sets
    from dynamo.data.store import env_line
    from dynamo.eval.offline import evaluate_offline, format_episodes, format_report, held_out_episodes, parse_episodes, split_store
    from dynamo.outputs import check_output

    episodes = parse_episodes(args.episodes)
    if args.write_train:
        from dynamo.data.store import EpisodeStore

        held = held_out_episodes(EpisodeStore(args.data).n_episodes, episodes, args.holdout)
        store = split_store(args.data, args.write_train, held, overwrite=args.overwrite)
        kept = store.attrs["episodes"]
        print(f"dynamo eval-offline: wrote {store.path} ({store.n_episodes} training episodes "
              f"{format_episodes(kept)}; held out {format_episodes(held)})")
        if args.json:
            print_json({"train": str(store.path), "train_episodes": kept, "held_out": held, "steps": store.n_steps})
        return 0
    if not args.policy:
        raise DynamoError("eval-offline: --policy POLICY_DIR is required (or --write-train to split the data)")
    if args.out:
        check_output(args.out, verb="eval-offline", inputs=[args.policy, args.data], overwrite=args.overwrite)
    report = evaluate_offline(args.policy, args.data, episodes=episodes, holdout=args.holdout, out=args.out,
                              replan=args.replan, plots=not args.no_plots, device=args.device,
                              progress=not args.no_progress, overrides=parse_sets(args.set))
    print(f"{env_line(report['env'], report['env_source'])}, preset: {report['preset'] or 'none'} (the policy's)")
    print(format_report(report))
    if args.out:
        print(f"dynamo eval-offline: wrote {args.out}/report.json" + (" and plots" if report.get("plots") else ""))
    if args.json:
        print_json(report)
    return 0
