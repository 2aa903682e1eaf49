"""One of the paper's comparison tables (1, 3, 4, 5, 6), every stage cached under REPORT (``dynamo reproduce``).

For each cell (representation x env or policy class x seed) the stages are

    collect   expert demonstrations of the env            REPORT/data/D/   D = <env><px>px-<N>ep   (once per env)
    pretrain  the representation (self-supervised rows)   REPORT/runs/D/<row>-s<seed>-<hash>/      (resumes ckpt/)
    probe     held-out linear-probe R^2, kNN error        REPORT/probes/D/<rep>.json
    policy    policy head on the frozen embeddings        REPORT/policies/D/<rep>-<policy>-s<seed>-<hash>/
    eval      rollouts with the env's metric              REPORT/evals/D/<policy folder>-<hash>.json

Each output is written atomically and its name hashes the settings that made it, so a rerun skips every finished
stage (and a changed budget makes new ones), and an interrupted pretraining run resumes from its checkpoint. Every
stage (run or skipped) is logged to REPORT/stages.jsonl with its duration (:mod:`dynamo.experiments.stages`); the
durations of finished stages give the time-left estimate on the progress line. At the end (and on Ctrl-C)
REPORT/table.md, table.csv, plot.png, neighbours.png (Fig. 2), budgets.json and results.json are written from
whatever has finished (:mod:`dynamo.experiments.results`).

Rows whose weights file is missing are kept and marked "weights missing" (with the file they need); a stage that
fails marks its cell "failed: ..." (traceback in REPORT/errors.log) and the run goes on to the next cell.
"""

from __future__ import annotations

import functools
import itertools
from dataclasses import dataclass, field
from pathlib import Path

from dynamo.errors import DynamoError
from dynamo.experiments import tables as R
from dynamo.experiments.results import write_outputs
from dynamo.experiments.stages import Runner, Stage, _short_hash, failure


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


@dataclass
class Run:
    """One run's checked settings, and what planning its cells gathers (pretraining budgets, weights files' hashes)."""

    tab: R.Table
    scale: str
    b: dict                          # the scale's budget with the overrides
    envs: list
    rows: list
    pols: list
    seeds: int
    out: Path
    proprio: bool
    weights: dict
    share_pretraining: bool
    device: str
    progress: bool
    budgets: dict = field(default_factory=dict)     # env -> row -> the pretraining budget split (budgets.json)
    hashes: dict = field(default_factory=dict)      # weights file -> its hash (part of the cache keys)

    def settings(self) -> dict:
        """What settings.json records."""
        return {"table": self.tab.number, "scale": self.scale, "envs": self.envs, "seeds": self.seeds,
                "rows": self.rows, "policies": self.pols, "proprio": self.proprio,
                "share_pretraining": self.share_pretraining, "weights": self.weights, "budget": self.b}


@dataclass
class EnvData:
    """One env's demonstrations: the store every cell of the env trains and evaluates on, and its collect stage."""

    env: str
    size: int                        # px, square
    episodes: int
    n_views: int
    max_steps: int                   # the env's own step limit
    data: Path
    collect: Stage

    @property
    def px(self) -> float:
        return (self.size / 64) ** 2     # per-image cost relative to 64 px, for the estimates


def reproduce(table: int, scale: str = "mini", envs=None, seeds: int = 1, out="report", policies=None, methods=None,
              proprio: bool = False, weights: dict | None = None, budget_overrides: dict | None = None,
              share_pretraining: bool = False, device: str | None = None, progress: bool = True, say=print,
              dry_run: bool = False, timings_from=()) -> dict:
    """Run (or continue) one table; returns a summary dict (records, paths, failed count, table text)."""
    from dynamo.utils import write_json

    run = check_run(table, scale, envs, seeds, out, policies, methods, proprio, weights, budget_overrides,
                    share_pretraining, device, progress)
    runner = Runner(run.out, say, timings_from)
    cells = plan(run, runner)
    if dry_run:                      # writes nothing: a finished report stays as it was
        return runner.plan_summary()
    run.out.mkdir(parents=True, exist_ok=True)
    write_json(run.out / "settings.json", run.settings())
    write_json(run.out / "budgets.json", run.budgets)
    interrupted = False
    try:
        runner.run()
    except KeyboardInterrupt:
        interrupted = True
        say("[reproduce] interrupted: writing the report from what has finished; rerun the same command to continue")
    result = write_outputs(run.out, run.tab, run.scale, run.envs, cells, run.budgets, run.proprio, run.device,
                           run.share_pretraining)
    if interrupted:
        raise KeyboardInterrupt
    result.update(stages=len(runner.stages), **{f"stages_{k}": v for k, v in runner.counts.items()})
    return result


def check_run(table, scale, envs, seeds, out, policies, methods, proprio, weights, budget_overrides,
              share_pretraining, device, progress) -> Run:
    """The table, budget, envs, rows (``methods``, plus the reference row of a relative table) and policy classes,
    checked before anything is written."""
    from dynamo.envs.base import get_spec
    from dynamo.utils import default_device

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
    return Run(tab, scale, b, envs, rows, pols, seeds, Path(out), proprio, dict(weights or {}), share_pretraining,
               device or default_device(), progress)


# ---- planning: every cell and the stages it needs -------------------------------------------------------------
def plan(run: Run, runner: Runner) -> list[Cell]:
    """Every cell of the table in order (env, seed, row, policy), its stages added to ``runner`` (which keeps one
    copy of a stage that cells share: the collection, a pretraining, a probe)."""
    cells = []
    for env in run.envs:
        ed = env_data(run, runner, env)
        for seed, row, pol in itertools.product(range(int(run.seeds)), run.rows, run.pols):
            cells.append(plan_cell(run, runner, ed, seed, row, pol))
    return cells


def env_data(run: Run, runner: Runner, env: str) -> EnvData:
    from dynamo.envs.base import get_spec

    spec = get_spec(env)
    size, n_eps = int(R.per_env(run.b, "image_size", env)), int(R.per_env(run.b, "episodes", env))
    data = run.out / "data" / f"{env}{size}px-{n_eps}ep"
    collect = runner.add(Stage("collect", f"collect {n_eps} {env} demos at {size} px", data,
                               functools.partial(_collect, env, n_eps, size, data, run.progress), env, units=n_eps))
    return EnvData(env, size, n_eps, spec.n_views, spec.max_steps, data, collect)


def weights_status(weights: dict, key: str) -> str | None:
    """Why a row that needs weights file ``key`` cannot run (None: the file is there)."""
    from dynamo.encoders.pretrained import PUBLISHED

    path = weights.get(key)
    if not path:
        return f"weights missing: give --{key} PATH ({PUBLISHED[key]})"
    if not Path(path).is_file():
        return f"weights missing: {path} not found ({PUBLISHED[key]})"
    return None


def plan_cell(run: Run, runner: Runner, ed: EnvData, seed: int, row: str, pol: str) -> Cell:
    """One cell and its stages, [pretrain ->] probe, policy -> eval; or a status saying why it has none."""
    rep = R.REPS[row]
    if run.tab.columns == "policies":
        column = pol if len(run.envs) == 1 else f"{pol} ({ed.env})"
    else:
        column = ed.env
    cell = Cell(row, column, ed.env, pol, seed, data=ed.data)
    if rep.min_views > ed.n_views:
        cell.status = f"n/a: needs {rep.min_views} camera views, {ed.env} has {ed.n_views}"
        return cell
    missing = weights_status(run.weights, rep.weights) if rep.weights else None
    if missing:
        cell.status = missing
        return cell
    pseed = 0 if run.share_pretraining else seed
    if rep.kind == "ssl":
        try:
            cfg, window = R.pretrain_config(rep, ed.env, pseed, run.b, ed.n_views, R.ACTION_DIM[ed.env], run.weights)
        except Exception as e:  # a method that cannot be configured: its row says why
            cell.status = failure(e)
            return cell
        cell.spec, key, deps = pretrain_stage(run, runner, ed, rep, pseed, cfg, window)
    else:
        cell.spec, key = given_representation(run, rep, pseed)
        deps = [ed.collect]
    if rep.kind != "state":
        ppath = run.out / "probes" / ed.data.name / f"{key}.json"
        cell.probe = runner.add(Stage("probe", f"probe {ed.env}/{row} seed {pseed}", ppath,
                                      functools.partial(_probe, cell.spec, ed.data, run.device, ppath), "", deps,
                                      units=ed.episodes * ed.px))
    cell.eval = policy_and_eval_stages(run, runner, ed, cell, key, deps)
    return cell


def given_representation(run: Run, rep: R.Rep, pseed: int) -> tuple[str, str]:
    """(encoder spec, cache key) of a row that is not pretrained here: the state, a random init, a weights file."""
    from dynamo.utils import file_hash

    if rep.kind == "state":
        return "state", "state"
    if rep.kind == "random":
        return f"random:{pseed}", f"random-s{pseed}"
    path = run.weights[rep.weights]
    if path not in run.hashes:
        run.hashes[path] = file_hash(path, 8)
    return f"{rep.weights}:{path}", f"{rep.name}-{run.hashes[path]}"


def pretrain_stage(run: Run, runner: Runner, ed: EnvData, rep: R.Rep, pseed: int, cfg, window: int):
    """(encoder spec, cache key, [the pretraining stage]) of a self-supervised row; records its budget split."""
    split = R.budget_split(cfg, window, ed.n_views)
    run.budgets.setdefault(ed.env, {})[rep.name] = split
    key = f"{rep.name}-s{pseed}-{_short_hash([cfg.to_dict(), ed.data.name])}"
    run_dir = run.out / "runs" / ed.data.name / key
    what = (f"{split['steps']} steps x {split['batch']} x {split['per_sample']} x {ed.n_views} = "
            f"{split['images']} encoder images" if "steps" in split else f"{split['epochs']} epochs")
    job = functools.partial(_pretrain, cfg, ed.data, run_dir, run.device, run.progress,
                            bool(run.b.get("keep_checkpoints", True)))
    st = runner.add(Stage("pretrain", f"pretrain {ed.env}/{rep.name} seed {pseed} ({what})",
                          run_dir / "encoder.safetensors", job, rep.method, [ed.collect],
                          units=split["images"] * ed.px if "images" in split else None))
    return str(run_dir), key, [st]


def policy_and_eval_stages(run: Run, runner: Runner, ed: EnvData, cell: Cell, key: str, deps: list) -> Stage:
    """Add the cell's policy stage and its rollouts; returns the eval stage."""
    b, env, pol, seed = run.b, ed.env, cell.policy, cell.seed
    po = R.policy_overrides(b, pol, env, seed, run.proprio)
    ppreset = R.per_env(b, "policy_preset", env)
    pdir = run.out / "policies" / ed.data.name / f"{key}-{pol}-s{seed}-{_short_hash([po, ppreset, _preset_row(pol, ppreset)])}"
    pst = runner.add(Stage("policy", f"{pol} policy on {env}/{cell.row} seed {seed}", pdir / "policy.json",
                           functools.partial(_policy, ed.data, cell.spec, pol, pdir, env, ppreset, po, run.device,
                                             run.progress), pol, deps, units=po.get("steps")))
    episodes, workers = int(R.per_env(b, "eval_episodes", env)), int(b["eval_workers"])
    max_steps = b.get("eval_max_steps")
    edev = run.device if b.get("eval_device", "cpu") == "auto" else b.get("eval_device", "cpu")
    epath = run.out / "evals" / ed.data.name / f"{pdir.name}-{_short_hash([episodes, ed.size, max_steps])}.json"
    job = functools.partial(_eval, env, pdir, episodes, seed, workers, ed.size, max_steps, edev, epath, run.progress)
    return runner.add(Stage("eval", f"eval {env}/{cell.row}/{pol} seed {seed} ({episodes} episodes)", epath, job,
                            env, [pst], units=episodes * int(max_steps or ed.max_steps)))


def _preset_row(policy: str, preset) -> dict:
    """The policy's preset row as it is now (part of the policy folder's key: a row whose values change is retrained)."""
    import importlib

    from dynamo.policies import policy_class

    mod = importlib.import_module(policy_class(policy).config_class.__module__)
    return dict(getattr(mod, "PRESETS", {}).get(preset, {}))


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


def _probe(spec, data, device, path):
    from dynamo.eval.probes import probe
    from dynamo.utils import write_json

    write_json(path, probe(spec, data, device=device))      # embeddings cached beside the store, shared with policies


def _policy(data, spec, policy, pdir, env, preset, overrides, device, progress):
    """The cell's policy for ``env`` (the store's own): the budget's ``preset`` row where the policy has one, else
    its generic defaults (never the env's row by default: the budget names the row)."""
    from dynamo.policies import train_policy
    from dynamo.policies.factory import NO_PRESET, policy_presets

    row = preset if preset in policy_presets(policy) else NO_PRESET
    train_policy(data, spec, policy, pdir, env=env, preset=row, overrides=overrides, device=device, progress=progress)


def _eval(env, pdir, episodes, seed, workers, size, max_steps, device, epath, progress):
    from dynamo.eval.rollout import evaluate
    from dynamo.policies.deploy import load_policy

    evaluate(env, functools.partial(load_policy, str(pdir), device=device), episodes, seed=seed, workers=workers,
             image_size=size, max_steps=max_steps, out=epath, progress=progress)
