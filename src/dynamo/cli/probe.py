"""dynamo probe: how well do frozen embeddings encode the ground-truth state? (held-out episodes only)"""

from __future__ import annotations


def add_parser(sub):
    p = sub.add_parser("probe", help="linear / kNN state probes and 1-NN action error of a frozen encoder",
                       description="Fit ridge probes to the ground-truth state on training episodes and score R^2 "
                                   "on held-out episodes; kNN state error vs random matches (Fig. 2 as numbers).")
    p.add_argument("--encoder", required=True, help="RUN folder | random[:SEED] | imagenet:PATH | r3m:PATH | vc1:PATH | mvp:PATH")
    p.add_argument("--data", required=True)
    p.add_argument("--k", type=int, default=20, help="neighbours for the kNN state error (Fig. 2 uses 20)")
    p.add_argument("--val-fraction", type=float, default=0.1)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--device", default=None)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=run)


def run(args) -> int:
    from dynamo.cli import print_json
    from dynamo.eval.probes import format_probe, probe

    r = probe(args.encoder, args.data, k=args.k, val_fraction=args.val_fraction, seed=args.seed, device=args.device,
              progress=True)
    print(f"encoder {args.encoder} on {args.data}")
    print(format_probe(r))
    if args.json:
        print_json(r)
    return 0
