"""dynamo quickstart: the main job on the embedded toy world, about 10 minutes on a 2-core CPU.

The stages (collect, pretrain DynaMo, probe it against random init, MLP policies on both, rollouts, the pictures
of OUT/report.html and OUT/report.png) are :mod:`dynamo.experiments.quickstart`; every stage is skipped when its
output exists, so a rerun continues.
"""

from __future__ import annotations


def add_parser(sub):
    p = sub.add_parser("quickstart", help="collect the toy world, pretrain DynaMo, probe it against random init",
                       description=__doc__.split("\n\n")[0])
    p.add_argument("--out", default="quickstart", help="folder for data, runs and the report")
    p.add_argument("--world", default="toy_fixed_arm", help="toy_fixed_arm (default: the large arm is the agent's link, "
                   "the target is fixed, as in Push-T; a policy solves it from state) | toy_fixed | toy_robot | toy | "
                   "toy_jumpy")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--image-size", type=int, default=64)
    p.add_argument("--steps", type=int, default=None, help="pretraining steps (default: the toy preset's)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-policy", action="store_true", help="stop after the probes")
    p.add_argument("--eval-episodes", type=int, default=50, help="rollouts per policy")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=run)


def run(args) -> int:
    from dynamo.cli import print_json
    from dynamo.experiments.quickstart import check_quickstart, quickstart
    from dynamo.outputs import claim_output

    check_quickstart(args.world, args.episodes, args.image_size, args.steps, args.eval_episodes)   # before any write
    # the output rule (dynamo.outputs): --out is new, empty or an earlier quickstart's, which a rerun continues
    claim_output(args.out, verb="quickstart", resume=True)
    summary = quickstart(args.out, world=args.world, episodes=args.episodes, image_size=args.image_size,
                         steps=args.steps, seed=args.seed, policy=not args.no_policy, eval_episodes=args.eval_episodes)
    if args.json:
        print_json({k: v for k, v in summary.items() if k != "table"})
    return 0
