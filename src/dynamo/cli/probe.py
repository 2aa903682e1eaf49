"""dynamo probe: how well do frozen embeddings encode the ground-truth state? (held-out episodes only)"""

from __future__ import annotations


def add_parser(sub):
    p = sub.add_parser("probe", help="linear / kNN state probes and 1-NN action error of a frozen encoder",
                       description="Fit ridge probes to the ground-truth state on training episodes and score R^2 "
                                   "on held-out episodes; kNN state error vs random matches (Fig. 2 as numbers).")
    p.add_argument("--encoder", required=True, help="RUN folder | random[:SEED] | imagenet[:PATH] | r3m:PATH | vc1:PATH | mvp:PATH")
    p.add_argument("--data", required=True)
    p.add_argument("--k", type=int, default=20, help="neighbours for the kNN state error (Fig. 2 uses 20)")
    p.add_argument("--val-fraction", type=float, default=0.1)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--device", default=None)
    p.add_argument("--env", default=None, help="the store's env (default: the one it records); another one is refused")
    p.add_argument("--plot", nargs="?", const="probe.png", default=None, metavar="PATH",
                   help="draw the R^2 bars of each state dimension beside a random init's (default PATH probe.png)")
    p.add_argument("--overwrite", action="store_true", help="replace the --plot picture an earlier probe drew")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=run)


def run(args) -> int:
    from dynamo.cli import print_json
    from dynamo.data.store import env_line
    from dynamo.eval.probes import format_probe, probe

    if args.plot:                      # the output rule (dynamo.outputs), before any work
        from dynamo.eval.plots import PROBE_TAG, is_own_picture
        from dynamo.outputs import check_file_output, input_paths

        check_file_output(args.plot, verb="probe", inputs=input_paths(args.encoder, args.data),
                          overwrite=args.overwrite, is_own=lambda p: is_own_picture(p, PROBE_TAG), name="--plot")
    r = probe(args.encoder, args.data, k=args.k, val_fraction=args.val_fraction, seed=args.seed, device=args.device,
              progress=True, env=args.env)
    print(f"encoder {args.encoder} on {args.data}")
    print(env_line(r["env"], r["env_source"]))
    print(format_probe(r))
    if args.plot:
        from dynamo.eval.plots import write_probe_plot

        base = write_probe_plot(args.plot, r, args.encoder, args.data, k=args.k, val_fraction=args.val_fraction,
                                seed=args.seed, device=args.device)
        if base is not None:
            print(f"\n{base['encoder']}, for comparison:\n{format_probe(base)}")
            r["random_init"] = base
        print(f"probe bars drawn in {args.plot}")
    if args.json:
        print_json(r)
    return 0
