"""The main job on the embedded toy world, about 10 minutes on a 2-core CPU (``dynamo quickstart``).

1. collect scripted demonstrations of the toy world (a small block, a large distracting arm)
2. pretrain an encoder with DynaMo (preset ``toy``)
3. probe DynaMo's encoder and a random-init one on held-out episodes: can they see the block?
4. train an MLP policy (action chunks) on DynaMo's frozen embeddings and on random init's, roll both out in the toy
   world and print their success rates side by side; write videos

Every stage is skipped when its output already exists, so an interrupted quickstart continues where it stopped.
Each stage's output is named by what decides it (as ``dynamo reproduce`` names its stages): the data by world, image
size, episodes and seed; the encoder run by those and the pretraining steps; the probes, policies and rollouts by
the run they use. A rerun with another ``--world``, ``--seed``, ``--episodes`` or ``--steps`` makes new stages
beside the old ones, never reuses theirs. Its progress and tables are printed as it goes; OUT/report.md and
OUT/report.json hold the result of the latest run.
"""

from __future__ import annotations

import json
import time
from pathlib import Path


# the worlds whose state the probes and the policy table read (block_x, block_y, agent_*, arm_*)
WORLDS = ("toy_fixed_arm", "toy_fixed", "toy_robot", "toy", "toy_jumpy")


def _say(msg):
    print(f"[quickstart {time.strftime('%H:%M:%S')}] {msg}", flush=True)


def check_quickstart(world: str, episodes: int, image_size: int, steps: int | None, eval_episodes: int) -> None:
    """Refuse what the quickstart cannot run, before anything is collected."""
    from dynamo.errors import DynamoError

    if world not in WORLDS:
        raise DynamoError(f"--world {world}: the quickstart runs on the toy worlds ({', '.join(WORLDS)}); for "
                          f"{world} use dynamo collect / pretrain / train-policy / eval")
    for flag, v, low in (("--episodes", episodes, 2), ("--image-size", image_size, 8), ("--eval-episodes", eval_episodes, 1)):
        if int(v) < low:
            raise DynamoError(f"{flag} must be at least {low}, got {v}")
    if steps is not None and int(steps) < 1:
        raise DynamoError(f"--steps must be positive, got {steps}")


def _stage_key(*parts) -> str:
    from dynamo.experiments.stages import _short_hash

    return _short_hash(list(parts))


def quickstart(out, world: str = "toy_fixed_arm", episodes: int = 100, image_size: int = 64, steps: int | None = None,
               seed: int = 0, policy: bool = True, eval_episodes: int = 50) -> dict:
    """Run (or continue) the four stages in ``out``; returns the summary written to report.json (+ its table)."""
    from dynamo.envs.collect import collect
    from dynamo.eval.probes import format_probe
    from dynamo.utils import write_json

    check_quickstart(world, episodes, image_size, steps, eval_episodes)
    out = Path(out)
    t0 = time.time()
    data = out / "data" / f"{world}{image_size}-{episodes}ep-s{seed}"
    _say(f"1/4 collecting {episodes} {world} demonstrations at {image_size} px -> {data}")
    store = collect(world, episodes, image_size=image_size, seed=seed, out=data, workers=1)
    _say(f"    {store}")
    cfg = _pretrain_config(steps, seed)
    run_dir = out / "runs" / f"dynamo-{_stage_key(cfg.to_dict(), data.name)}"
    _pretrain_stage(data, run_dir, cfg)
    results = _probe_stage(out, data, run_dir, cfg)
    for name, r in results.items():
        print(f"\n== {name} ==\n{format_probe(r)}")
    summary = _summary(results)
    summary["settings"] = {"world": world, "episodes": episodes, "image_size": image_size, "steps": cfg.steps,
                           "seed": seed, "data": str(data), "run": str(run_dir)}
    print("\n" + summary["table"])
    if policy:
        summary["policy"] = _policy_stage(out, data, run_dir, image_size, world, eval_episodes, seed)
        summary["table"] += "\n\n" + _policy_table(summary["policy"], world)
        print("\n" + _policy_table(summary["policy"], world))
    summary["minutes"] = round((time.time() - t0) / 60, 1)
    write_json(out / "report.json", {k: v for k, v in summary.items() if k != "table"})
    (out / "report.md").write_text(summary["table"] + "\n")
    _say(f"done in {summary['minutes']} min; report: {out / 'report.md'}")
    return summary


def _pretrain_config(steps: int | None, seed: int):
    from dynamo.config import make_config

    overrides = {"seed": seed}
    if steps:
        overrides["steps"] = steps
    return make_config("toy", overrides)


def _pretrain_stage(data: Path, run_dir: Path, cfg):
    """DynaMo on the toy preset (resumed from its checkpoint, skipped when its encoder exists); returns the config."""
    from dynamo.train import pretrain

    if (run_dir / "encoder.safetensors").exists():
        _say(f"2/4 DynaMo encoder already trained: {run_dir}")
    else:
        resume = (run_dir / "ckpt" / "LATEST").exists()
        _say(f"2/4 pretraining DynaMo ({cfg.arch}, {cfg.steps} steps of {cfg.batch_size} windows x {cfg.obs_context} frames)"
             + (" (resuming)" if resume else ""))
        pretrain(cfg, data, run_dir, resume=resume)
    return cfg


def _probe_stage(out: Path, data: Path, run_dir: Path, cfg) -> dict:
    """The probes of DynaMo's encoder and of a random init of its architecture (OUT/probe_<name>.json)."""
    from dynamo.eval.probes import probe
    from dynamo.utils import write_json

    results = {}
    for name, spec in (("dynamo", str(run_dir)), ("random", "random" if cfg.arch == "resnet18" else f"random-arch:{cfg.arch}")):
        key = run_dir.name.split("-", 1)[1] if name == "dynamo" else _stage_key(spec, cfg.seed, data.name)
        path = out / f"probe_{name}-{key}.json"
        if path.exists():
            results[name] = json.loads(path.read_text())
            continue
        _say(f"3/4 probing {name} encoder")
        results[name] = _probe_random_arch(cfg, data) if spec.startswith("random-arch:") else probe(spec, data)
        write_json(path, results[name])
    return results


def _probe_random_arch(cfg, data):
    """Random init of the same (non-ResNet18) architecture as the pretrained encoder."""
    import torch

    from dynamo.data.features import embed_store
    from dynamo.data.store import EpisodeStore
    from dynamo.encoders import build_encoder
    from dynamo.eval.probes import probe_embeddings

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


def _train_policy(data: Path, spec: str, world: str, pol: Path) -> None:
    """An MLP policy on ``spec``'s embeddings in ``pol``, as ``dynamo train-policy --policy mlp --env WORLD`` does it
    (the same checks, files and printed line)."""
    from dynamo.outputs import check_output, input_paths
    from dynamo.policies import train_policy
    from dynamo.utils import default_device

    check_output(str(pol), verb="train-policy", inputs=input_paths(str(data), spec), overwrite=False)
    summary = train_policy(str(data), spec, "mlp", str(pol), env=world, preset=None, overrides={},
                           device=default_device(), progress=False)
    print(f"dynamo train-policy: wrote {pol} (mlp on {summary['encoder']}, "
          f"{summary['logs'].get('steps', 0)} steps in {summary['train_seconds']} s)")


def _policy_stage(out: Path, data: Path, run_dir: Path, image_size: int, world: str, episodes: int = 50,
                  seed: int = 0) -> dict:
    """An MLP policy with action chunks (the world's preset) on DynaMo's frozen embeddings and on a random-init
    encoder's, each rolled out for the same seeded episodes of the toy world."""
    import functools

    from dynamo.eval.rollout import evaluate
    from dynamo.policies.deploy import load_policy
    from dynamo.utils import write_json

    results = {}
    for name, spec in (("dynamo", str(run_dir)), ("random", "random")):
        key = run_dir.name.split("-", 1)[1] if name == "dynamo" else _stage_key(spec, seed, data.name)
        pol = out / "policies" / f"mlp-{name}-{key}"
        if not (pol / "policy.json").exists():
            _say(f"4/4 training an MLP policy on {name} embeddings")
            _train_policy(data, spec, world, pol)
        path = out / f"rollouts_{name}_{episodes}-{key}.json"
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
