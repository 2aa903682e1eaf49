"""dynamo train-policy: a policy head on frozen embeddings (or the ground-truth state) of a dataset."""

from __future__ import annotations


def add_parser(sub):
    p = sub.add_parser("train-policy", help="train VQ-BeT / Diffusion Policy / MLP / kNN / BAKU on frozen embeddings",
                       description="Encode DATA once with the frozen encoder (cached beside DATA), train a policy "
                                   "head, write POLICY (policy.safetensors + policy.json + tb/).")
    p.add_argument("--encoder", required=True, help="RUN dir | random[:SEED] | imagenet[:PATH] | NAME:PATH | state")
    p.add_argument("--data", required=True, help="episode store with actions")
    p.add_argument("--policy", required=True, choices=["vqbet", "diffusion", "mlp", "knn", "baku"],
                   help="baku: one task-conditioned policy for every task of a multi-task store")
    p.add_argument("--out", required=True,
                   help="policy folder to write (new, empty, or an earlier train-policy output)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace an earlier train-policy output in --out (only its own files; others stay)")
    p.add_argument("--env", default=None,
                   help="environment the policy is for (pusht, blockpush, ...): recorded, and the default preset; "
                        "default: the env the store records (dynamo collect writes it); another one needs --preset")
    p.add_argument("--preset", default=None,
                   help="hyperparameter row: pusht (a CPU budget: ground-truth state reaches >= 0.5 on 100 demos), "
                        "pusht-paper, blockpush, kitchen, libero (Tables 11-13), toy_fixed, toy_fixed_arm, "
                        "none (the generic defaults); default: the env's row")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--epochs", type=int, default=None)
    g.add_argument("--steps", type=int, default=None)
    p.add_argument("--batch-size", type=int, default=None)
    p.add_argument("--lr", type=float, default=None)
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--proprio", type=int, default=None, metavar="K",
                   help="append the first K state dims to the features (Push-T agent position: 2); off by default")
    p.add_argument("--goal", action="store_true", help="goal-conditioned (goal = the episode's last frame)")
    p.add_argument("--task-encoder", default=None, metavar="DIR",
                   help="baku: embed the task instructions with this local sentence-transformers model "
                        "(pip install 'dynamo[tasks]'); default: a learned embedding per task")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="any config field, e.g. --set pred_horizon=8 --set action_horizon=4 (JSON values)")
    p.add_argument("--device", default=None)
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--json", action="store_true", help="print the training summary as JSON (last line)")
    p.set_defaults(func=run)


def run(args) -> int:
    from dynamo.config import parse_sets
    from dynamo.data.store import EpisodeStore, resolve_env
    from dynamo.outputs import check_output, input_paths
    from dynamo.policies import train_policy
    from dynamo.policies.factory import preset_line
    from dynamo.utils import default_device

    check_output(args.out, verb="train-policy", inputs=input_paths(args.data, args.encoder), overwrite=args.overwrite)
    env, source = resolve_env(EpisodeStore(args.data), args.env, args.preset)
    print(preset_line(args.policy, env, source, args.preset), flush=True)
    overrides = parse_sets(args.set)
    for k, v in [("epochs", args.epochs), ("steps", args.steps), ("batch_size", args.batch_size), ("lr", args.lr),
                 ("seed", args.seed), ("proprio_dims", args.proprio)]:
        if v is not None:
            overrides[k] = v
    if args.goal:
        overrides["goal_conditioned"] = True
    if args.task_encoder:
        overrides["task_encoder"] = args.task_encoder
    summary = train_policy(args.data, args.encoder, args.policy, args.out, env=env, preset=args.preset, overrides=overrides,
                           device=args.device or default_device(), progress=not args.no_progress)
    print(f"dynamo train-policy: wrote {args.out} ({args.policy} on {summary['encoder']}, "
          f"{summary['logs'].get('steps', 0)} steps in {summary['train_seconds']} s)")
    if args.json:
        from dynamo.cli import print_json

        print_json({"out": str(args.out), "policy": args.policy, **summary})
    return 0
