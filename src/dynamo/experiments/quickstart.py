"""The main job on the embedded toy world, about 10 minutes on a 2-core CPU (``dynamo quickstart``).

1. collect scripted demonstrations of the toy world (a small block, a large distracting arm)
2. pretrain an encoder with DynaMo (preset ``toy``)
3. probe DynaMo's encoder and a random-init one on held-out episodes: can they see the block?
4. train an MLP policy (action chunks) on DynaMo's frozen embeddings and on random init's, roll both out in the toy
   world and print their success rates side by side; write videos
5. draw the report: OUT/report.html (self-contained) and OUT/report.png, the whole job at a glance (success bars,
   probe bars, the Fig. 2 neighbour grid, the frames of a successful rollout, the pretraining curves)

Every stage is skipped when its output already exists, so an interrupted quickstart continues where it stopped.
Each stage's output is named by what decides it (as ``dynamo reproduce`` names its stages): the data by world, image
size, episodes and seed; the encoder run by those and the pretraining steps; the probes, policies and rollouts by
the run they use. A rerun with another ``--world``, ``--seed``, ``--episodes`` or ``--steps`` makes new stages
beside the old ones, never reuses theirs. Its progress and tables are printed as it goes; OUT/report.md,
OUT/report.json, OUT/report.html and OUT/report.png hold the result of the latest run.
"""

from __future__ import annotations

import json
import time
from pathlib import Path


# the worlds whose state the probes and the policy table read (block_x, block_y, agent_*, arm_*)
WORLDS = ("toy_fixed_arm", "toy_fixed", "toy_robot", "toy", "toy_jumpy")
REPORT_PICTURES = ("report.html", "report.png")    # the whole job at a glance (:func:`_report_stage`)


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
    from dynamo.eval.plots import REPORT_TAG, check_picture
    from dynamo.eval.probes import format_probe
    from dynamo.utils import atomic_path, write_json, write_text

    check_quickstart(world, episodes, image_size, steps, eval_episodes)
    out = Path(out)
    for name in REPORT_PICTURES:          # a report.html / report.png dynamo did not write is refused before any work
        check_picture(out / name, REPORT_TAG)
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
    drawn = _drawn_report(out, summary)               # read before report.json is replaced
    with atomic_path(out / "report.md") as tmp:       # the tables first: a picture's failure never loses them
        write_text(tmp, summary["table"] + "\n")
    write_json(out / "report.json", {k: v for k, v in summary.items() if k != "table"})
    if drawn:
        _say(f"report already drawn for these results: {out / 'report.html'}")
        summary["pictures"] = drawn
    else:
        _say(f"drawing the report: {out / 'report.html'}, {out / 'report.png'}")
        summary["pictures"] = _report_stage(out, data, run_dir, cfg, results, summary.get("policy"), world,
                                            image_size, summary["table"])
        summary["pictures"]["key"] = _report_key(summary)
    summary["minutes"] = round((time.time() - t0) / 60, 1)
    write_json(out / "report.json", {k: v for k, v in summary.items() if k != "table"})
    _say(f"done in {summary['minutes']} min; report: {out / 'report.md'}, {out / 'report.html'}")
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
    from dynamo.eval.probes import probe_random_init

    return probe_random_init(data, cfg.arch, cfg.arch_kwargs, init_seed=cfg.seed)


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


# ---- the report: every result as pictures on one page ---------------------------------------------------------
def _report_stage(out: Path, data: Path, run_dir: Path, cfg, probes: dict, policy: dict | None, world: str,
                  image_size: int, text: str = "") -> dict:
    """OUT/report.html (self-contained: every picture embedded) and OUT/report.png (the same pictures stacked):
    the success of both policies, the probe bars, the Fig. 2 neighbour grid, a rollout's frames and DynaMo's
    training curves (also drawn in RUN/curves.png); ``text`` (the tables of report.md) heads the page. Returns
    {name: path}."""
    from dynamo.eval import plots

    sections = []
    if policy:
        sections.append(("Rollouts: success of each encoder's policy", plots.success_png(policy, world),
                         "An MLP policy (the world's preset) on each frozen encoder's embeddings, the same seeded "
                         "episodes for both."))
    sections.append(("Probes: what each embedding holds of the state",
                     plots.probe_png({"dynamo": probes["dynamo"], "random init": probes["random"]},
                                     f"{world}: held-out episodes of {data.name}"),
                     "Left: out-of-sample R^2 of a ridge probe per state dimension. Right: the state error of the "
                     "20 nearest training frames in embedding space over that of 20 random ones (1: blind to it)."))
    png, info = _neighbours(data, run_dir, cfg)
    ratio = ", ".join(f"{m} {v:.2f}" for m, v in info["block_error_ratio"].items())
    sections.append(("Fig. 2: nearest neighbours of a held-out frame", png,
                     "Row per encoder: the query, then its 20 nearest training frames, nearest first."
                     + (f" Block error of the neighbours over that of random frames: {ratio}." if ratio else "")))
    if policy:
        strip, caption = _rollout_strip(out, run_dir, world, image_size, policy["dynamo"])
        sections.append(("A rollout of the DynaMo policy", strip, caption))
    curves = plots.write_curves(run_dir)
    if curves is not None:
        sections.append(("DynaMo pretraining", curves.read_bytes(), f"Every logged step of {run_dir}/log.jsonl."))
    title = f"dynamo quickstart: DynaMo vs random init on {world}"
    html_path = plots.write_picture(out / "report.html", plots.html_report(title, sections, text), plots.REPORT_TAG)
    png_path = plots.write_picture(out / "report.png", plots.stack_png([s[1] for s in sections]), plots.REPORT_TAG)
    return {"html": str(html_path), "png": str(png_path), "curves": str(curves) if curves else None}


def _report_key(summary: dict) -> str:
    """What decides the pictures: the results and settings of the summary (its stages' outputs)."""
    return _stage_key({k: v for k, v in summary.items() if k not in ("minutes", "pictures")})


def _drawn_report(out: Path, summary: dict) -> dict | None:
    """The pictures of the latest report.json when they were drawn from these very results and are all there
    (a rerun that finds every stage done then draws nothing), else None."""
    from dynamo.eval.plots import CURVES_TAG, REPORT_TAG, is_own_picture

    try:
        old = json.loads((out / "report.json").read_text()).get("pictures") or {}
    except (OSError, ValueError, AttributeError):
        return None
    files = [(out / name, REPORT_TAG) for name in REPORT_PICTURES]
    files += [(Path(old["curves"]), CURVES_TAG)] if old.get("curves") else []
    if old.get("key") != _report_key(summary) or not all(is_own_picture(f, what) for f, what in files):
        return None
    return old


def _neighbours(data: Path, run_dir: Path, cfg) -> tuple[bytes, dict]:
    """The Fig. 2 grid of DynaMo's and random init's embeddings (cached beside the data by the probes)."""
    from dynamo.data.features import embed_store
    from dynamo.data.store import EpisodeStore
    from dynamo.encoders import load_encoder
    from dynamo.eval.neighbours import neighbour_png
    from dynamo.eval.probes import random_init_encoder

    store = EpisodeStore(data)
    # random init as the probe stage made it (the same weights, so the embeddings come from the cache)
    random = (load_encoder("random") if cfg.arch == "resnet18"
              else random_init_encoder(cfg.arch, cfg.arch_kwargs, cfg.seed))
    embs = {"dynamo": embed_store(store, load_encoder(str(run_dir)), batch_size=256),
            "random init": embed_store(store, random, batch_size=256)}
    names = list(store.attrs.get("state_names") or [])
    block = [names.index(n) for n in ("block_x", "block_y") if n in names]
    return neighbour_png(store, embs, k=20, block_dims=block or None)


def _rollout_strip(out: Path, run_dir: Path, world: str, image_size: int, summary: dict) -> tuple:
    """(PNG, caption) of the frames of the first successful rollout of the DynaMo policy, found by replaying the
    evaluation's episodes in order (the same seeds, so the same episodes); the first episode when none succeeded."""
    import numpy as np

    from dynamo.envs import base as envs
    from dynamo.envs.episode import run_episode
    from dynamo.eval.plots import frame_strip_png
    from dynamo.eval.rollout import eval_seed
    from dynamo.policies.deploy import load_policy

    pol = out / "policies" / f"mlp-dynamo-{run_dir.name.split('-', 1)[1]}"
    policy, env = load_policy(str(pol)), envs.make_env(world, image_size=image_size)
    if hasattr(policy, "bind_env"):
        policy.bind_env(env)
    tries = int(summary["episodes"]) if summary["success_rate"] > 0 else 1
    for i in range(tries):
        run = run_episode(env, policy, eval_seed(0, i), envs.get_spec(world).max_steps, record=True)
        ok = envs.episode_metrics(world, run["infos"])["success"]
        if ok:
            break
    frames = np.concatenate([run["frames"], run["final_obs"]["pixels"][None]])
    what = "succeeded" if ok else f"failed (no rollout of {summary['episodes']} succeeded)"
    title = f"DynaMo policy, evaluation episode {i} (env seed {eval_seed(0, i)}): {what} in {len(run['infos'])} steps"
    return frame_strip_png(frames, title), title + "; evenly spaced frames, the last observation included."
