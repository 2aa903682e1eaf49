"""dynamo reproduce: one of the paper's comparison tables (1, 3, 4, 5, 6), every stage cached under REPORT.

For each cell (representation x env or policy class x seed) the stages are

    collect   expert demonstrations of the env            REPORT/data/D/   D = <env><px>px-<N>ep   (once per env)
    pretrain  the representation (self-supervised rows)   REPORT/runs/D/<row>-s<seed>-<hash>/      (resumes ckpt/)
    probe     held-out linear-probe R^2, kNN error        REPORT/probes/D/<rep>.json
    policy    policy head on the frozen embeddings        REPORT/policies/D/<rep>-<policy>-s<seed>-<hash>/
    eval      rollouts with the env's metric              REPORT/evals/D/<policy folder>-<hash>.json

Each output is written atomically and its name hashes the settings that made it, so a rerun skips every finished
stage (and a changed budget makes new ones), and an interrupted pretraining run resumes from its checkpoint. Every
stage (run or skipped) is logged to REPORT/stages.jsonl with its duration; the durations of finished stages give
the time-left estimate on the progress line. At the end (and on Ctrl-C) REPORT/table.md, table.csv, plot.png,
neighbours.png (Fig. 2), budgets.json and results.json are written from whatever has finished.

Rows whose weights file is missing are kept and marked "weights missing" (with the file they need); a stage that
fails marks its cell "failed: ..." (traceback in REPORT/errors.log) and the run goes on to the next cell.
"""

from __future__ import annotations

import functools
import hashlib
import json
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from dynamo.errors import DynamoError


def add_parser(sub):
    p = sub.add_parser("reproduce", help="the paper's comparison tables (1, 3, 4, 5, 6), cached and resumable",
                       description=__doc__.split("\n\n")[0])
    p.add_argument("--table", type=int, required=True, choices=[1, 3, 4, 5, 6])
    p.add_argument("--scale", default="mini", choices=["mini", "paper"],
                   help="mini: a 2-core CPU (budgets in dynamo.reproduce.MINI_BUDGETS); paper: the paper's settings (GPU)")
    p.add_argument("--envs", default=None, help="comma list of pusht, toy, blockpush (default: pusht; Table 5: toy)")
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
    from dynamo.outputs import claimed

    overrides = parse_sets(args.set)
    weights = {k: getattr(args, k) for k in ("imagenet", "r3m", "vc1", "mvp") if getattr(args, k)}
    # the output rule (dynamo.outputs): REPORT is new, empty or an earlier reproduce's, which a rerun continues
    with claimed(args.out, verb="reproduce", resume=True):
        result = reproduce(args.table, scale=args.scale, envs=_csv(args.envs), seeds=args.seeds, out=args.out,
                           policies=_csv(args.policy), methods=_csv(args.methods), proprio=args.proprio,
                           weights=weights, budget_overrides=overrides, share_pretraining=args.share_pretraining,
                           device=args.device, progress=not args.no_progress, dry_run=args.dry_run,
                           timings_from=args.timings_from)
    print(result["table_text"])
    if args.json:
        print_json({k: v for k, v in result.items() if k not in ("table_text",)})
    return 1 if result["failed"] else 0


# ---- stages ---------------------------------------------------------------------------------------------------
@dataclass(eq=False)
class Stage:
    kind: str                        # collect | pretrain | probe | policy | eval
    name: str                        # what the progress line says
    done: Path                       # exists <=> the stage has finished
    fn: Callable[[], None]
    group: str = ""                  # the method: stages of one kind and group take about as long
    deps: list = field(default_factory=list)
    units: float | None = None       # its size (images, episodes, steps): estimates scale seconds per unit
    error: str | None = None
    ran: bool = False

    def finished(self) -> bool:
        return self.done.exists()


def _short_hash(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:8]


def _fmt_time(s: float) -> str:
    return f"{s:.0f} s" if s < 90 else (f"{s / 60:.0f} min" if s < 5400 else f"{s / 3600:.1f} h")


class Runner:
    """Runs stages in order, skipping finished ones; logs each to stages.jsonl; estimates the time left."""

    def __init__(self, out: Path, say=print, timings_from=()):
        self.out, self.say = out, say
        self.log_path = out / "stages.jsonl"
        self.history = self._read(self.log_path)
        self.borrowed = [h for p in timings_from for h in self._read(Path(p) / "stages.jsonl" if Path(p).is_dir() else Path(p))]
        self.stages: dict[str, Stage] = {}
        self.counts = {"ran": 0, "cached": 0, "failed": 0}

    @staticmethod
    def _read(path: Path) -> list:
        out = []
        if path.is_file():
            for line in path.read_text().splitlines():
                try:
                    out.append(json.loads(line))
                except json.JSONDecodeError:
                    pass  # a line cut by a kill
        return out

    def add(self, stage: Stage) -> Stage:
        return self.stages.setdefault(str(stage.done), stage)     # cells share their pretraining / probe stages

    def _record(self, st: Stage, seconds: float, status: str):
        rec = {"kind": st.kind, "group": st.group, "name": st.name, "output": str(st.done.relative_to(self.out)),
               "units": st.units, "status": status, "seconds": round(seconds, 2), "time": time.strftime("%Y-%m-%dT%H:%M:%S")}
        self.history.append(rec)
        self.counts[status] = self.counts.get(status, 0) + 1
        with open(self.log_path, "a") as f:
            f.write(json.dumps(rec) + "\n")

    def estimate(self, pending: list[Stage]) -> tuple[float, int]:
        """(seconds for the pending stages whose kind has a timing, number of pending stages without one).

        A stage's time is the median seconds per unit of the finished stages of its kind and method (else of its
        kind) times its units, or their median seconds when units are unknown. This run's own timings first, then
        those borrowed with --timings-from.
        """
        import numpy as np

        def rate(st, runs):
            for same in ([h for h in runs if h["kind"] == st.kind and h.get("group") == st.group],
                         [h for h in runs if h["kind"] == st.kind]):
                per = [h["seconds"] / h["units"] for h in same if h.get("units")]
                if st.units and per:
                    return float(np.median(per)) * st.units
                if same and not st.units:
                    return float(np.median([h["seconds"] for h in same]))
            return None

        own = [h for h in self.history if h["status"] == "ran"]
        borrowed = [h for h in self.borrowed if h["status"] == "ran"]
        total, unknown = 0.0, 0
        for st in pending:
            t = rate(st, own)
            t = rate(st, borrowed) if t is None else t
            if t is None:
                unknown += 1
            else:
                total += t
        return total, unknown

    def plan_summary(self) -> dict:
        """What a run would do: every stage with its state, and the estimate (nothing is run)."""
        order = list(self.stages.values())
        pending = [s for s in order if not s.finished()]
        secs, unknown = self.estimate(pending)
        lines = [f"{'done ' if s.finished() else 'to do'}  {s.kind:8s} {s.name}" for s in order]
        lines.append(f"{len(order) - len(pending)} of {len(order)} stages finished; the rest: ~{_fmt_time(secs)}"
                     + (f" (+{unknown} stage(s) of a kind not timed yet)" if unknown else ""))
        counts = {}
        for s in pending:
            counts[s.kind] = counts.get(s.kind, 0) + 1
        return {"table_text": "\n".join(lines), "failed": 0, "stages": len(order), "pending": counts,
                "estimate_s": round(secs), "untimed_stages": unknown}

    def run(self) -> None:
        order = list(self.stages.values())
        n = len(order)
        for i, st in enumerate(order):
            if st.finished():
                self._record(st, 0.0, "cached")
                continue
            bad = next((d for d in st.deps if d.error), None)
            if bad is not None:
                st.error = bad.error
                continue
            pending = [s for s in order[i:] if not s.finished() and not any(d.error for d in s.deps)]
            secs, unknown = self.estimate(pending)
            left = f"~{_fmt_time(secs)} left" + (f" (+{unknown} stage(s) not timed yet)" if unknown else "")
            self.say(f"[reproduce {time.strftime('%H:%M:%S')}] stage {i + 1}/{n}: {st.name} | {left}")
            t0 = time.time()
            try:
                st.fn()
            except DynamoError as e:
                st.error = f"failed: {e}"
            except (KeyboardInterrupt, SystemExit):
                raise
            except Exception as e:  # a bug in one cell must not lose the others: logged, marked, next cell
                st.error = f"failed: {type(e).__name__}: {str(e).splitlines()[0][:200] if str(e) else ''}"
                with open(self.out / "errors.log", "a") as f:
                    f.write(f"--- {time.strftime('%Y-%m-%dT%H:%M:%S')} {st.name}\n{traceback.format_exc()}\n")
            if st.error:
                self.say(f"[reproduce] {st.name}: {st.error}")
                self._record(st, time.time() - t0, "failed")
            else:
                st.ran = True
                self._record(st, time.time() - t0, "ran")


# ---- the run --------------------------------------------------------------------------------------------------
@dataclass(eq=False)
class Cell:
    row: str
    column: str
    env: str
    policy: str
    seed: int
    status: str = "ok"               # or weights missing / n/a, decided when planned
    data: Path | None = None         # the env's store
    spec: str | None = None          # encoder spec once known
    probe: Stage | None = None
    eval: Stage | None = None


def reproduce(table: int, scale: str = "mini", envs=None, seeds: int = 1, out="report", policies=None, methods=None,
              proprio: bool = False, weights: dict | None = None, budget_overrides: dict | None = None,
              share_pretraining: bool = False, device: str | None = None, progress: bool = True, say=print,
              dry_run: bool = False, timings_from=()) -> dict:
    """Run (or continue) one table; returns a summary dict (records, paths, failed count, table text)."""
    from dynamo.experiments import tables as R
    from dynamo.envs.base import get_spec
    from dynamo.utils import default_device, file_hash, write_json

    tab = R.get_table(table)
    b = R.budget(scale, budget_overrides)
    envs = list(envs or tab.default_envs)
    for e in envs:
        if e not in R.ENV_METRIC:
            raise DynamoError(f"--envs {e}: reproduce knows {', '.join(R.ENV_METRIC)}")
        get_spec(e)
    rows = list(tab.rows)
    if methods:
        unknown = [m for m in methods if m not in tab.rows]
        if unknown:
            raise DynamoError(f"--methods {','.join(unknown)}: not rows of Table {tab.number} ({', '.join(tab.rows)})")
        rows = [r for r in tab.rows if r in methods or r == tab.relative_to]
    if tab.columns == "policies":
        pols = policies or list(R.POLICY_CLASSES)
    else:
        pols = policies or [b["policy"]]
        if len(pols) > 1:
            raise DynamoError(f"Table {tab.number} has env columns: give one --policy (Table 3 compares policy classes)")
    for p in pols:
        if p not in R.POLICY_CLASSES:
            raise DynamoError(f"--policy {p}: known {', '.join(R.POLICY_CLASSES)}")
    weights = dict(weights or {})
    device = device or default_device()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "settings.json", {"table": tab.number, "scale": scale, "envs": envs, "seeds": seeds, "rows": rows,
                                       "policies": pols, "proprio": proprio, "share_pretraining": share_pretraining,
                                       "weights": weights, "budget": b})
    runner = Runner(out, say, timings_from)
    cells: list[Cell] = []
    budgets: dict = {}
    hashes: dict = {}

    def weights_status(key):
        path = weights.get(key)
        if not path:
            return f"weights missing: give --{key} PATH ({R.PUBLISHED[key]})"
        if not Path(path).is_file():
            return f"weights missing: {path} not found ({R.PUBLISHED[key]})"
        return None

    for env in envs:
        spec_env = get_spec(env)
        size, n_eps = int(R.per_env(b, "image_size", env)), int(R.per_env(b, "episodes", env))
        data = out / "data" / f"{env}{size}px-{n_eps}ep"
        px = (size / 64) ** 2                       # per-image cost relative to 64 px, for the estimates
        collect_st = runner.add(Stage("collect", f"collect {n_eps} {env} demos at {size} px", data,
                                      functools.partial(_collect, env, n_eps, size, data, progress), env,
                                      units=n_eps))
        n_views = spec_env.n_views
        for seed in range(int(seeds)):
            pseed = 0 if share_pretraining else seed
            for row in rows:
                rep = R.REPS[row]
                for pol in pols:
                    column = (pol if len(envs) == 1 else f"{pol} ({env})") if tab.columns == "policies" else env
                    cell = Cell(row, column, env, pol, seed, data=data)
                    cells.append(cell)
                    if rep.min_views > n_views:
                        cell.status = f"n/a: needs {rep.min_views} camera views, {env} has {n_views}"
                        continue
                    if rep.weights and weights_status(rep.weights):
                        cell.status = weights_status(rep.weights)
                        continue
                    deps = [collect_st]
                    if rep.kind == "state":
                        cell.spec, key = "state", "state"
                    elif rep.kind == "random":
                        cell.spec, key = f"random:{pseed}", f"random-s{pseed}"
                    elif rep.kind == "weights":
                        path = weights[rep.weights]
                        if path not in hashes:
                            hashes[path] = file_hash(path, 8)
                        cell.spec, key = f"{rep.weights}:{path}", f"{rep.name}-{hashes[path]}"
                    else:
                        try:
                            cfg, window = R.pretrain_config(rep, env, pseed, b, n_views, R.ACTION_DIM[env], weights)
                        except Exception as e:  # a method that cannot be configured: its row says why
                            cell.status = f"failed: {type(e).__name__}: {str(e).splitlines()[0][:200] if str(e) else ''}"
                            continue
                        budgets.setdefault(env, {})[row] = R.budget_split(cfg, window, n_views)
                        key = f"{rep.name}-s{pseed}-{_short_hash([cfg.to_dict(), data.name])}"
                        run_dir = out / "runs" / data.name / key
                        cell.spec = str(run_dir)
                        split = budgets[env][row]
                        what = (f"{split['steps']} steps x {split['batch']} x {split['per_sample']} x {n_views} = "
                                f"{split['images']} encoder images"
                                if "steps" in split else f"{split['epochs']} epochs")
                        deps = [runner.add(Stage("pretrain", f"pretrain {env}/{row} seed {pseed} ({what})",
                                                 run_dir / "encoder.safetensors",
                                                 functools.partial(_pretrain, cfg, data, run_dir, device, progress,
                                                                   bool(b.get("keep_checkpoints", True))),
                                                 rep.method, [collect_st],
                                                 units=split["images"] * px if "images" in split else None))]
                    ppath = out / "probes" / data.name / f"{key}.json"
                    if rep.kind != "state":
                        cell.probe = runner.add(Stage("probe", f"probe {env}/{row} seed {pseed}", ppath,
                                                      functools.partial(_probe, cell.spec, data, device, ppath), "",
                                                      deps, units=n_eps * px))
                    po = R.policy_overrides(b, pol, env, seed, proprio)
                    ppreset = R.per_env(b, "policy_preset", env)
                    pdir = out / "policies" / data.name / f"{key}-{pol}-s{seed}-{_short_hash([po, ppreset, _preset_row(pol, ppreset)])}"
                    pst = runner.add(Stage("policy", f"{pol} policy on {env}/{row} seed {seed}", pdir / "policy.json",
                                           functools.partial(_policy, data, cell.spec, pol, pdir, ppreset,
                                                             po, device, progress), pol, deps,
                                           units=po.get("steps")))
                    episodes, workers = int(R.per_env(b, "eval_episodes", env)), int(b["eval_workers"])
                    max_steps = b.get("eval_max_steps")
                    edev = device if b.get("eval_device", "cpu") == "auto" else b.get("eval_device", "cpu")
                    epath = out / "evals" / data.name / f"{pdir.name}-{_short_hash([episodes, size, max_steps])}.json"
                    cell.eval = runner.add(Stage("eval", f"eval {env}/{row}/{pol} seed {seed} ({episodes} episodes)",
                                                 epath, functools.partial(_eval, env, pdir, episodes, seed, workers,
                                                                          size, max_steps, edev, epath, progress),
                                                 env, [pst], units=episodes * int(max_steps or spec_env.max_steps)))
    write_json(out / "budgets.json", budgets)
    if dry_run:
        return runner.plan_summary()
    interrupted = False
    try:
        runner.run()
    except KeyboardInterrupt:
        interrupted = True
        say("[reproduce] interrupted: writing the report from what has finished; rerun the same command to continue")
    result = _write_outputs(out, tab, scale, cells, envs, b, budgets, proprio, device, share_pretraining)
    if interrupted:
        raise KeyboardInterrupt
    result.update(stages=len(runner.stages), **{f"stages_{k}": v for k, v in runner.counts.items()})
    return result


# ---- what each stage does -------------------------------------------------------------------------------------
def _collect(env, episodes, size, data, progress):
    from dynamo.envs.collect import collect

    collect(env, episodes, image_size=size, seed=0, out=data, workers=1, progress=progress)


def _pretrain(cfg, data, run_dir, device, progress, keep_checkpoints=True):
    import shutil

    from dynamo.train import pretrain

    pretrain(cfg, data, run_dir, resume=True, device=device, progress=progress, log=print)
    if not keep_checkpoints and (run_dir / "encoder.safetensors").is_file():
        shutil.rmtree(run_dir / "ckpt", ignore_errors=True)    # only a resume needs them; the stage is done


def _embeddings(spec, data, device):
    from dynamo.data.store import EpisodeStore
    from dynamo.encoders import load_encoder
    from dynamo.data.features import embed_store

    store = EpisodeStore(data)
    return store, embed_store(store, load_encoder(spec, device=device), device=device)   # cached beside the store


def _probe(spec, data, device, path):
    from dynamo.eval.probes import probe
    from dynamo.utils import write_json

    write_json(path, probe(spec, data, device=device))      # embeddings cached beside the store, shared with policies


def _preset_row(policy: str, preset) -> dict:
    """The policy's preset row as it is now (part of the policy folder's key: a row whose values change is retrained)."""
    import importlib

    from dynamo.policies.base import policy_class

    mod = importlib.import_module(policy_class(policy).config_class.__module__)
    return dict(getattr(mod, "PRESETS", {}).get(preset, {}))


def _policy(data, spec, policy, pdir, preset, overrides, device, progress):
    from dynamo.policies import train_policy

    train_policy(data, spec, policy, pdir, env=preset, overrides=overrides, device=device, progress=progress)


def _eval(env, pdir, episodes, seed, workers, size, max_steps, device, epath, progress):
    from dynamo.eval.rollout import evaluate
    from dynamo.policies.deploy import load_policy

    evaluate(env, functools.partial(load_policy, str(pdir), device=device), episodes, seed=seed, workers=workers, image_size=size,
             max_steps=max_steps, out=epath, progress=progress)


# ---- the report -----------------------------------------------------------------------------------------------
def _read_json(path: Path):
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None


def _cell_error(c: Cell) -> str | None:
    for st in (c.eval, c.probe):
        if st is not None and st.error:
            return st.error
    return None


def _write_outputs(out: Path, tab, scale, cells, envs, b, budgets, proprio, device, share_pretraining=False) -> dict:
    import numpy as np

    from dynamo.experiments import tables as R
    from dynamo.eval.report import write_report
    from dynamo.utils import write_json

    groups: dict = {}
    for c in cells:
        groups.setdefault((c.row, c.column), []).append(c)
    records, failed = [], 0
    for (row, column), cs in groups.items():
        env, pol = cs[0].env, cs[0].policy
        metric = R.ENV_METRIC[env]
        values, r2, br2, bknn, statuses, probed = [], [], [], [], [], set()
        for c in sorted(cs, key=lambda c: c.seed):
            if c.status != "ok":
                statuses.append(c.status)
                failed += c.status.startswith("failed")
                continue
            err = _cell_error(c)
            if err:
                failed += 1
                statuses.append(err)
            pr = _read_json(c.probe.done) if c.probe is not None and c.probe.finished() else None
            if pr and c.probe.done not in probed:          # one value per representation (shared pretraining: 1)
                probed.add(c.probe.done)
                r2.append(pr["linear_r2_mean"])
                bd = R.BLOCK_DIMS[env]
                br2.append(float(np.mean([pr["linear_r2"][i] for i in bd])))
                bknn.append(float(sum(pr["knn_error"][i] for i in bd) / max(sum(pr["knn_error_random"][i] for i in bd), 1e-12)))
            ev = _read_json(c.eval.done) if c.eval is not None and c.eval.finished() else None
            if ev:
                values.append(float(ev["summary"][metric]))
            elif not err:
                statuses.append("pending")
        status = "ok" if not statuses else "; ".join(dict.fromkeys(statuses))
        paper_col = pol if tab.columns == "policies" else env
        paper = tab.paper.get(row, {}).get(paper_col) if (tab.columns == "envs" or env == "pusht") else None
        records.append({"row": row, "label": R.REPS[row].label, "column": column, "env": env, "policy": pol,
                        "metric": metric, "values": values, "probe_r2": r2, "probe_block_r2": br2, "probe_block_knn": bknn,
                        "paper": paper,
                        "status": status})

    pol_names = sorted({c.policy for c in cells})
    notes = [
        f"Scale **{scale}**; mean ± std over seeds; the paper's number in parentheses "
        f"({'% of full DynaMo' if tab.relative_to else 'absolute'}). Metric: "
        + "; ".join(f"{e}: {R.METRIC_LABEL[e]}" for e in envs) + ".",
        f"Policy: {', '.join(pol_names)} on the frozen embeddings"
        + (" + proprioception (agent position)" if proprio else " alone (no proprioception)") + ".",
        "Probe (does the encoder see the block?): block R² = ridge regression from the frozen embedding to the block "
        "position, fit on training episodes, R² on held-out episodes (1 = read exactly); block kNN = mean block-position "
        "error of the 20 nearest training frames in embedding space / that of 20 random frames (0 = exact, 1 = blind). "
        "table.csv also has the R² mean over all state dims.",
    ]
    if share_pretraining:
        notes.append("Pretraining shared (--share-pretraining): each representation is pretrained once (seed 0), so "
                     "the probe columns are one run; the seeds vary the policy's training and the evaluation episodes.")
    for env, per in budgets.items():
        parts = []
        for row, s in per.items():
            parts.append(f"{row} {s['steps']}x{s['batch']}x{s['per_sample']}x{s['views']}={s['images']}" if "steps" in s
                         else f"{row} {s['epochs']} epochs (batch {s['batch']})")
        notes.append(f"Pretraining budget on {env} (steps x batch x online-encoder images per sample x views = "
                     "encoder images; per sample: DynaMo/RPT the window, BYOL/MoCo 2 views, TCN 3, MAE 1): "
                     + ", ".join(parts) + ".")
    title = f"Table {tab.number} ({scale} scale): {tab.title}"
    rep = write_report(out, title, records, relative_to=tab.relative_to, notes=notes)

    nn = None
    env0 = envs[0]
    embs, store = {}, None
    for c in cells:
        if c.env == env0 and c.seed == 0 and c.probe is not None and c.probe.finished() \
                and R.REPS[c.row].label not in embs:
            try:
                store, embs[R.REPS[c.row].label] = _embeddings(c.spec, c.data, device)
            except Exception as e:  # the figure is a view of finished stages; never lose the table for it
                print(f"[reproduce] neighbour figure: skipped {c.row} ({type(e).__name__}: {e})")
    if embs:
        from dynamo.eval.neighbours import neighbour_figure

        nn = neighbour_figure(store, embs, out / "neighbours.png", k=20, block_dims=R.BLOCK_DIMS[env0])
    text = (out / "table.md").read_text()
    summary = {"table": tab.number, "scale": scale, "out": str(out), "table_md": str(rep["table_md"]),
               "table_csv": str(rep["table_csv"]), "plot": str(rep["plot"]),
               "neighbours": str(out / "neighbours.png") if nn else None, "failed": failed,
               "records": rep["records"], "budgets": budgets, "neighbour_figure": nn}
    write_json(out / "results.json", summary)
    summary["table_text"] = text
    return summary
