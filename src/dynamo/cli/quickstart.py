"""dynamo quickstart: the main job on the embedded toy world, about 10 minutes on a 2-core CPU.

1. collect scripted demonstrations of the toy world (a small block, a large distracting arm)
2. pretrain an encoder with DynaMo (preset ``toy``)
3. probe DynaMo's encoder and a random-init one on held-out episodes: can they see the block?
4. train an MLP policy (action chunks) on DynaMo's frozen embeddings and on random init's, roll both out in the toy
   world and print their success rates side by side; write videos

Every stage is skipped when its output already exists, so an interrupted quickstart continues where it stopped.
"""

from __future__ import annotations

import json
import time
from pathlib import Path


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


def _say(msg):
    print(f"[quickstart {time.strftime('%H:%M:%S')}] {msg}", flush=True)


def run(args) -> int:
    from dynamo.cli import print_json
    from dynamo.cli.probe import format_probe
    from dynamo.config import make_config
    from dynamo.envs.collect import collect
    from dynamo.eval.probes import probe
    from dynamo.outputs import claim_output
    from dynamo.train import pretrain
    from dynamo.utils import write_json

    out = Path(args.out)
    # the output rule (dynamo.outputs): --out is new, empty or an earlier quickstart's, which a rerun continues
    claim_output(out, verb="quickstart", resume=True)
    t0 = time.time()
    data = out / "data" / f"{args.world}{args.image_size}"
    _say(f"1/4 collecting {args.episodes} {args.world} demonstrations at {args.image_size} px -> {data}")
    store = collect(args.world, args.episodes, image_size=args.image_size, seed=args.seed, out=data, workers=1)
    _say(f"    {store}")

    run_dir = out / "runs" / "dynamo"
    overrides = {"seed": args.seed}
    if args.steps:
        overrides["steps"] = args.steps
    cfg = make_config("toy", overrides)
    if (run_dir / "encoder.safetensors").exists():
        _say(f"2/4 DynaMo encoder already trained: {run_dir}")
    else:
        resume = (run_dir / "ckpt" / "LATEST").exists()
        _say(f"2/4 pretraining DynaMo ({cfg.arch}, {cfg.steps} steps of {cfg.batch_size} windows x {cfg.obs_context} frames)"
             + (" (resuming)" if resume else ""))
        pretrain(cfg, data, run_dir, resume=resume)

    results = {}
    for name, spec in (("dynamo", str(run_dir)), ("random", "random" if cfg.arch == "resnet18" else f"random-arch:{cfg.arch}")):
        path = out / f"probe_{name}.json"
        if path.exists():
            results[name] = json.loads(path.read_text())
            continue
        _say(f"3/4 probing {name} encoder")
        if spec.startswith("random-arch:"):
            results[name] = _probe_random_arch(cfg, data)
        else:
            results[name] = probe(spec, data)
        write_json(path, results[name])
    for name, r in results.items():
        print(f"\n== {name} ==\n{format_probe(r)}")
    summary = _summary(results)
    print("\n" + summary["table"])

    if not args.no_policy:
        summary["policy"] = _policy_stage(out, data, run_dir, args.image_size, args.world, args.eval_episodes)
        summary["table"] += "\n\n" + _policy_table(summary["policy"], args.world)
        print("\n" + _policy_table(summary["policy"], args.world))
    summary["minutes"] = round((time.time() - t0) / 60, 1)
    write_json(out / "report.json", {k: v for k, v in summary.items() if k != "table"})
    (out / "report.md").write_text(summary["table"] + "\n")
    _say(f"done in {summary['minutes']} min; report: {out / 'report.md'}")
    if args.json:
        print_json({k: v for k, v in summary.items() if k != "table"})
    return 0


def _probe_random_arch(cfg, data):
    """Random init of the same (non-ResNet18) architecture as the pretrained encoder."""
    import torch

    from dynamo.data.store import EpisodeStore
    from dynamo.encoders import build_encoder
    from dynamo.eval.probes import probe_embeddings
    from dynamo.data.features import embed_store

    torch.manual_seed(cfg.seed)
    enc = build_encoder(cfg.arch, **cfg.arch_kwargs).eval()
    enc.weights_hash = f"random-{cfg.arch}-{cfg.seed}-{json.dumps(cfg.arch_kwargs, sort_keys=True)}"
    store = EpisodeStore(data)
    emb = embed_store(store, enc, batch_size=256)
    r = probe_embeddings(emb, store)
    r["embed_std"] = float(emb.std(0).mean())
    return r


def _summary(results: dict) -> dict:
    names = results["dynamo"].get("state_names") or []
    idx = {n: i for i, n in enumerate(names)}
    rows = []
    head = "| encoder | block R^2 (x, y) | block kNN error / random | agent kNN error / random | arm kNN error / random | embed std |"
    rows.append(head)
    rows.append("|---|---|---|---|---|---|")
    out = {}
    for name, r in results.items():
        def ratio(dims):
            return sum(r["knn_error"][idx[d]] for d in dims) / max(sum(r["knn_error_random"][idx[d]] for d in dims), 1e-12)

        b = (r["linear_r2"][idx["block_x"]], r["linear_r2"][idx["block_y"]])
        row = dict(block_r2=b, block_knn_ratio=ratio(["block_x", "block_y"]), agent_knn_ratio=ratio(["agent_x", "agent_y"]),
                   arm_knn_ratio=ratio(["arm_cos", "arm_sin"]), embed_std=r.get("embed_std"))
        out[name] = row
        rows.append(f"| {name} | {b[0]:.3f}, {b[1]:.3f} | {row['block_knn_ratio']:.3f} | {row['agent_knn_ratio']:.3f} | "
                    f"{row['arm_knn_ratio']:.3f} | {row['embed_std'] or float('nan'):.3f} |")
    rows.append("\nkNN error / random: mean |state error| of the 20 nearest training frames in embedding space, divided by "
                "that of 20 random frames (1 = sees nothing of it, 0 = perfect). Lower is better.")
    return {"probes": out, "table": "\n".join(rows)}


def _policy_stage(out: Path, data: Path, run_dir: Path, image_size: int, world: str, episodes: int = 50) -> dict:
    """An MLP policy with action chunks (the world's preset) on DynaMo's frozen embeddings and on a random-init
    encoder's, each rolled out for the same seeded episodes of the toy world."""
    import functools

    from dynamo.policies.deploy import load_policy
    from dynamo.cli import main as cli
    from dynamo.eval.rollout import evaluate
    from dynamo.utils import write_json

    results = {}
    for name, spec in (("dynamo", str(run_dir)), ("random", "random")):
        pol = out / "policies" / f"mlp-{name}"
        if not (pol / "policy.json").exists():
            _say(f"4/4 training an MLP policy on {name} embeddings")
            code = cli(["train-policy", "--encoder", spec, "--data", str(data), "--policy", "mlp", "--env", world,
                        "--out", str(pol), "--no-progress"])
            if code:
                raise SystemExit(code)
        path = out / f"rollouts_{name}_{episodes}.json"
        if path.exists():
            results[name] = json.loads(path.read_text())
            continue
        _say(f"4/4 rolling out the {name} policy for {episodes} {world} episodes"
             + (f" (videos: {out / 'videos'})" if name == "dynamo" else ""))
        res = evaluate(world, functools.partial(load_policy, str(pol)), episodes, seed=0, workers=1, image_size=image_size,
                       video_dir=str(out / "videos") if name == "dynamo" else None, n_videos=2)
        results[name] = res["summary"]
        write_json(path, res["summary"])
    return results


def _policy_table(results: dict, world: str) -> str:
    rows = [f"| policy on {world} (MLP, same seeded episodes) | success | final block-target distance |", "|---|---|---|"]
    for name, r in results.items():
        rows.append(f"| {name} embeddings | {r['success_rate']:.2f} ({round(r['success_rate'] * r['episodes'])}/"
                    f"{r['episodes']}) | {r['final_distance_mean']:.3f} |")
    return "\n".join(rows)
