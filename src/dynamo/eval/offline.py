"""Offline evaluation on held-out demonstrations: how far are the policy's actions from the demonstrator's?

The real-robot check before a rollout (the paper's Allegro tasks have 6-7 demonstrations each; section 4.2). Each
held-out episode e is replayed through the deployed policy exactly as a robot loop would run it: ``reset()``, then
one ``act(o_t)`` per recorded observation (the policy keeps its own observation history and action queue), giving
predicted actions â_t next to the recorded a_t, t = 0..T_e-1. Per episode and action dimension j:

    MSE_e[j] = (1 / T_e) sum_t (â_t[j] - a_t[j])^2          in the store's action units
    MSE_e    = mean_j MSE_e[j]

and the report's ``mean`` is the average over held-out episodes (each episode counts once, whatever its length).
The ``baseline`` row scores the constant prediction ā = the mean action of the policy's training data, so a number
means something: ``ratio`` = MSE / baseline MSE (< 1: better than knowing only the average action; also per
dimension, ``ratio_per_dim``, which compares dimensions of different units on one scale).

By default the policy runs as deployed, executing ``action_horizon`` actions of each predicted chunk open-loop;
``replan=True`` queries it at every step instead (action_horizon 1), which isolates the prediction of a_t itself.

Hold-out hygiene: :func:`split_store` writes the training demonstrations of a store into their own store (its root
attrs record ``split_of`` and the kept ``episodes``), so an encoder and a policy can be fitted on them and
evaluated on the rest. A report flags held-out episodes the policy was in fact trained on (``train_overlap``).

Outputs (a folder, built beside ``out`` and moved into place; ``out`` must be new, empty or an earlier
eval-offline report, and only its own files are replaced: see :mod:`dynamo.outputs`)::

    report.json            the numbers below
    episode_<e>.png        predicted vs true action over time, one panel per dimension (the baseline dashed)
    mse_per_dim.png        per-dimension MSE of the policy and of the baseline (mean over held-out episodes)

A multi-task store (meta/episode_tasks) adds each held-out episode's ``task`` and ``per_task``, the mean over the
held-out episodes of each task; a task-conditioned policy (BAKU) is told each episode's task by name.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from dynamo.errors import DynamoError
from dynamo.utils import seeded_torch

REPORT = "report.json"


# ---- which episodes ------------------------------------------------------------------------------------------
def parse_episodes(s) -> list[int] | None:
    """'5,6' or '3-5' (inclusive) -> [5, 6] / [3, 4, 5]; None / '' -> None."""
    if s is None or s == "":
        return None
    if isinstance(s, (list, tuple)):
        return [int(x) for x in s]
    out = []
    for part in str(s).split(","):
        part = part.strip()
        if not part:
            continue
        try:
            if "-" in part[1:]:
                a, b = part.split("-", 1)
                out.extend(range(int(a), int(b) + 1))
            else:
                out.append(int(part))
        except ValueError:
            raise DynamoError(f"--episodes {s!r}: expected episode indices like 5,6 or 3-5") from None
    return out


def format_episodes(episodes) -> str:
    """The inverse of parse_episodes: [0, 1, 2, 5, 7, 8] -> '0-2,5,7-8' (a store's 950 episodes print as '0-949')."""
    runs, eps = [], sorted(int(e) for e in episodes)
    for e in eps:
        if runs and e == runs[-1][1] + 1:
            runs[-1][1] = e
        else:
            runs.append([e, e])
    return ",".join(str(a) if a == b else f"{a}-{b}" for a, b in runs)


def held_out_episodes(n_episodes: int, episodes=None, holdout: int | None = None) -> list[int]:
    """The episodes to evaluate: ``episodes`` as given (0-based), or the last ``holdout`` ones (default 1)."""
    if episodes is not None and holdout is not None:
        raise DynamoError("give either --episodes or --holdout, not both")
    if episodes is None:
        k = 1 if holdout is None else int(holdout)
        if not 1 <= k <= n_episodes:
            raise DynamoError(f"--holdout {k}: the dataset has {n_episodes} episodes")
        return list(range(n_episodes - k, n_episodes))
    eps = sorted(set(int(e) for e in episodes))
    bad = [e for e in eps if not 0 <= e < n_episodes]
    if bad or not eps:
        raise DynamoError(f"--episodes {bad or eps}: the dataset has episodes 0..{n_episodes - 1}")
    return eps


def split_store(data, out, held_out: list[int], overwrite: bool = False):
    """Write every episode of ``data`` except ``held_out`` into a new store ``out`` (atomic); returns it.

    The new store keeps the source's root attrs (cameras, fps, ...) and adds ``split_of`` (the source's resolved
    path) and ``episodes`` (the source episode indices it holds), which :func:`evaluate_offline` reads to check that
    the evaluated episodes were not trained on.

    ``out`` must not be ``data`` or lie inside it; an existing ``out`` is replaced (``overwrite``) only when an
    earlier split made it and holds nothing else (see :mod:`dynamo.outputs`).
    """
    from dynamo.data.store import EpisodeStore
    from dynamo.data.writer import EpisodeWriter
    from dynamo.outputs import check_output, mark

    state = check_output(out, verb="eval-offline", inputs=[data], overwrite=overwrite, whole=True,
                         name="--write-train")
    store = EpisodeStore(data)
    held = set(held_out)
    keep = [e for e in range(store.n_episodes) if e not in held]
    if not keep:
        raise DynamoError(f"{data}: holding out {sorted(held)} leaves no training episodes")
    attrs = {k: v for k, v in store.attrs.items() if k != "views"}
    attrs.update(split_of=str(Path(data).resolve()), episodes=keep)
    w = EpisodeWriter(out, view_names=list(store.views), attrs=attrs, overwrite=overwrite or state == "empty")
    tasks = store.episode_tasks()          # a multi-task store's split keeps each episode's task (attrs name them)
    try:
        for e in keep:
            ep = store.episode(e)
            extra = {}
            s, t = int(store.episode_starts[e]), int(store.episode_ends[e])
            for k in store.data.array_keys():   # further per-step arrays the importer kept (depth, timestamps, ...)
                if k not in store.views and k not in ("state", "action") and store.data[k].shape[0] >= store.n_steps:
                    extra[k] = np.asarray(store.data[k][s:t])
            meta = {} if tasks is None else {"episode_tasks": np.int64(tasks[e])}
            w.add_episode(ep["frames"], state=ep.get("state"), action=ep.get("action"), episode_meta=meta, **extra)
    except BaseException:
        w.abort()
        raise
    new = w.commit()
    mark(out, "eval-offline", [p.name for p in Path(out).iterdir()])
    return new


# ---- replay ---------------------------------------------------------------------------------------------------
def episode_task_name(store, e: int) -> str | None:
    """The name of episode ``e``'s task in a multi-task store (attrs ``task_names``), else None."""
    tasks = store.episode_tasks()
    if tasks is None:
        return None
    names = store.attrs.get("task_names") or []
    k = int(tasks[e])
    return str(names[k]) if k < len(names) else str(k)


def replay_episode(policy, store, e: int, replan: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Episode ``e`` of ``store`` through ``policy`` (reset first): (predicted (T, da), recorded (T, da)). torch is
    seeded with ``e`` for the replay, so a sampling policy's (VQ-BeT's codes) report repeats.

    Cameras are matched by name when the policy was trained on a subset of the store's cameras (or another order).
    A task-conditioned policy is given the episode's task by name (a store without tasks cannot be replayed).
    """
    ep = store.episode(e)
    frames, state, true = ep["frames"], ep.get("state"), ep["action"]      # (T, V, H, W, 3), (T, ds), (T, da)
    names = store.attrs.get("cameras") or list(store.views)
    want = getattr(policy, "cameras", None)
    by_name = bool(want) and list(want) != list(names) and set(want) <= set(names)   # e.g. a 1-camera policy, 2-camera store
    obs = (lambda t: dict(zip(names, frames[t]))) if by_name else (lambda t: frames[t])
    saved = policy.action_horizon
    if replan:
        policy.action_horizon = 1
    try:
        policy.reset()
        if getattr(policy.model.config, "goal_conditioned", False):
            policy.set_goal({"pixels": frames[-1], "state": None if state is None else state[-1]})
        if getattr(policy.model, "task_conditioned", False):
            task = episode_task_name(store, e)
            if task is None:
                raise DynamoError(f"{store.path}: the policy is task-conditioned but the store has no tasks "
                                  "(meta/episode_tasks) to give it")
            policy.set_task(task)
        with seeded_torch(e):                                           # a sampling policy's draws repeat per episode
            pred = np.stack([policy.act(obs(t), None if state is None else state[t]) for t in range(len(frames))])
    finally:
        policy.action_horizon = saved
    return pred.astype(np.float32), np.asarray(true, np.float32)


def mse_per_dim(pred: np.ndarray, true: np.ndarray) -> np.ndarray:
    """(T, da), (T, da) -> (da,) mean squared error per action dimension."""
    return ((np.asarray(pred, np.float64) - np.asarray(true, np.float64)) ** 2).mean(0)


def training_mean_action(meta: dict, store, held_out: list[int]) -> tuple[np.ndarray, str]:
    """ā for the baseline: the mean action of the policy's training store, else of the non-held-out episodes."""
    from dynamo.data.store import EpisodeStore

    src = meta.get("data")
    da = int(store.data["action"].shape[1])
    if src and Path(src).exists():
        try:
            train = EpisodeStore(src)
            if train.has_action and train.data["action"].shape[1] == da:
                return train.array("action").mean(0), f"mean action of the policy's training data ({src})"
        except DynamoError:
            pass
    rest = [e for e in range(store.n_episodes) if e not in set(held_out)]
    if not rest:
        raise DynamoError(f"{store.path}: cannot form the mean-action baseline (every episode is held out)")
    acts = np.concatenate([store.episode(e)["action"] for e in rest])
    return acts.mean(0), f"mean action of the episodes not held out ({rest})"


def train_overlap(meta: dict, data, held_out: list[int]) -> list[int] | None:
    """Held-out episodes that the policy was trained on; None when its training data cannot tell."""
    src = meta.get("data")
    if not src:
        return None
    data = Path(data).resolve()
    if Path(src).resolve() == data:
        return list(held_out)   # trained on the whole store
    try:
        from dynamo.data.store import EpisodeStore

        attrs = EpisodeStore(src).attrs
    except DynamoError:
        return None
    if attrs.get("split_of") and Path(attrs["split_of"]).resolve() == data:
        return sorted(set(held_out) & set(int(e) for e in attrs.get("episodes", [])))
    return None


def evaluate_offline(policy_dir, data, episodes=None, holdout: int | None = None, out=None, replan: bool = False,
                     plots: bool = True, device: str = "cpu", progress: bool = False,
                     overrides: dict | None = None) -> dict:
    """Replay the held-out episodes of ``data`` through the policy in ``policy_dir``; see the module doc.
    ``overrides``: run-time settings of the policy to change (``--set``, see ``load_policy``), kept in the report."""
    from tqdm.auto import tqdm

    from dynamo.data.store import EpisodeStore
    from dynamo.outputs import check_output
    from dynamo.policies.deploy import load_policy

    if out is not None:
        check_output(out, verb="eval-offline", inputs=[policy_dir, data], overwrite=True)
    store = EpisodeStore(data)
    if not store.has_action:
        raise DynamoError(f"{data}: no data/action to compare the policy with")
    held = held_out_episodes(store.n_episodes, episodes, holdout)
    policy = load_policy(policy_dir, device=device, overrides=overrides)
    env, env_source = policy_store_env(policy.meta, store, policy_dir)
    da = int(store.data["action"].shape[1])
    if policy.model.config.action_dim != da:
        raise DynamoError(f"{policy_dir}: predicts {policy.model.config.action_dim}-dim actions, {data} has {da}")
    mean_a, mean_src = training_mean_action(policy.meta, store, held)
    names = store.attrs.get("action_names")
    names = list(names) if isinstance(names, (list, tuple)) and len(names) == da else [f"a{j}" for j in range(da)]

    rows, curves = [], {}
    for e in tqdm(held, desc="eval-offline", disable=not progress, leave=False):
        pred, true = replay_episode(policy, store, e, replan=replan)
        m = mse_per_dim(pred, true)
        b = mse_per_dim(np.broadcast_to(mean_a, true.shape), true)
        rows.append({"episode": int(e), "steps": int(len(true)), "mse": float(m.mean()), "baseline_mse": float(b.mean()),
                     "ratio": _ratio(m.mean(), b.mean()), "mse_per_dim": m.tolist(), "baseline_mse_per_dim": b.tolist()})
        if store.episode_tasks() is not None:
            rows[-1]["task"] = episode_task_name(store, e)
        curves[e] = (pred, true)
    m_dim = np.mean([r["mse_per_dim"] for r in rows], 0)
    b_dim = np.mean([r["baseline_mse_per_dim"] for r in rows], 0)
    overlap = train_overlap(policy.meta, data, held)
    report = {
        "policy": str(Path(policy_dir)), "policy_kind": policy.name, "encoder": policy.meta.get("encoder"),
        "env": env, "env_source": env_source, "preset": policy.meta.get("preset"),
        "data": str(Path(data)), "episodes": held, "replan": bool(replan), "action_names": names,
        "action_horizon": 1 if replan else int(policy.action_horizon),
        "per_episode": rows,
        "mean": {"mse": float(m_dim.mean()), "mse_per_dim": m_dim.tolist()},
        "baseline": {"kind": "constant training mean action", "source": mean_src, "action": mean_a.tolist(),
                     "mse": float(b_dim.mean()), "mse_per_dim": b_dim.tolist()},
        "ratio": _ratio(m_dim.mean(), b_dim.mean()),
        "ratio_per_dim": [_ratio(a, b) for a, b in zip(m_dim, b_dim)],
        "per_task": per_task(rows),
        "train_overlap": overlap,
        "held_out": None if overlap is None else not overlap,
        "image_size": {"data": list(store.image_shape), "policy": list(getattr(policy, "image_hw", None) or store.image_shape)},
    }
    if overrides:
        report["overrides"] = dict(overrides)
    if out is not None:
        _write_report(Path(out), report, curves, mean_a, names, plots)
        report["out"] = str(out)
    return report


def policy_store_env(meta: dict, store, policy_dir) -> tuple[str | None, str | None]:
    """(the demonstrations' env, where it came from): the store's recorded env. A policy trained for another env
    (its policy.json) is refused in one line, unless it was trained on this very store (an env asked for on
    purpose, with --preset). A recorded ``env`` that names no env (older policies recorded their preset there:
    pusht-paper, libero) is not compared."""
    from dynamo.data.store import resolve_env
    from dynamo.envs.base import REGISTRY

    env, source = resolve_env(store)
    trained = meta.get("env") if meta.get("env") in REGISTRY else None
    same_store = bool(meta.get("data")) and Path(meta["data"]).resolve() == Path(store.path).resolve()
    if env and trained and trained != env and not same_store:
        raise DynamoError(f"{policy_dir}: trained for env {trained!r} (its policy.json), {store.path} records env "
                          f"{env!r}: replay demonstrations of the policy's env")
    return env, source


def per_task(rows: list[dict]) -> dict | None:
    """{task: {episodes, mse, baseline_mse, ratio}} over the held-out episodes of each task (each episode counts
    once, as in ``mean``); None when the store has no tasks."""
    if not rows or "task" not in rows[0]:
        return None
    out = {}
    for task in dict.fromkeys(r["task"] for r in rows):
        rs = [r for r in rows if r["task"] == task]
        m, b = float(np.mean([r["mse"] for r in rs])), float(np.mean([r["baseline_mse"] for r in rs]))
        out[task] = {"episodes": [r["episode"] for r in rs], "mse": m, "baseline_mse": b, "ratio": _ratio(m, b)}
    return out


def _ratio(a: float, b: float) -> float:
    return float(a / b) if b > 0 else (0.0 if a == 0 else math.inf)


# ---- outputs --------------------------------------------------------------------------------------------------
def _write_report(out: Path, report: dict, curves: dict, mean_a: np.ndarray, names: list[str], plots: bool) -> None:
    from dynamo.outputs import building
    from dynamo.utils import write_json

    with building(out, "eval-offline") as tmp:
        files = []
        if plots:
            for e, (pred, true) in curves.items():
                row = next(r for r in report["per_episode"] if r["episode"] == e)
                name = f"episode_{e:03d}.png"
                plot_episode(tmp / name, pred, true, mean_a, names, title=f"episode {e}: action MSE {row['mse']:.4g} "
                             f"(mean-action baseline {row['baseline_mse']:.4g})", mse=row["mse_per_dim"])
                files.append(name)
            plot_mse_per_dim(tmp / "mse_per_dim.png", report["mean"]["mse_per_dim"], report["baseline"]["mse_per_dim"],
                             names)
            files.append("mse_per_dim.png")
        report["plots"] = files
        write_json(tmp / REPORT, report)


def _figure(w: float, h: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w, h), dpi=100)
    FigureCanvasAgg(fig)          # the Agg backend, without touching pyplot's global state
    return fig


def _save(fig, path: Path) -> None:
    from dynamo.utils import atomic_path

    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")


def plot_episode(path, pred: np.ndarray, true: np.ndarray, mean_a: np.ndarray | None, names: list[str],
                 title: str = "", mse=None) -> None:
    """Predicted (orange) vs recorded (black) action over time, one panel per dimension; PNG written atomically."""
    T, da = true.shape
    ncol = min(4, da)
    nrow = math.ceil(da / ncol)
    fig = _figure(3.2 * ncol, 1.9 * nrow + 0.6)
    t = np.arange(T)
    for j in range(da):
        ax = fig.add_subplot(nrow, ncol, j + 1)
        ax.plot(t, true[:, j], color="black", lw=1.2, label="recorded")
        ax.plot(t, pred[:, j], color="tab:orange", lw=1.2, label="policy")
        if mean_a is not None:
            ax.axhline(float(mean_a[j]), color="gray", ls="--", lw=0.8, label="train mean")
        ax.set_title(f"{names[j]}" + (f"  mse {mse[j]:.3g}" if mse is not None else ""), fontsize=8)
        ax.tick_params(labelsize=7)
        if j == 0:
            ax.legend(fontsize=6, loc="best")
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    _save(fig, Path(path))


def plot_mse_per_dim(path, mse: list[float], baseline: list[float], names: list[str]) -> None:
    da = len(mse)
    fig = _figure(max(4.0, 0.35 * da + 1.5), 3.0)
    ax = fig.add_subplot(1, 1, 1)
    x = np.arange(da)
    ax.bar(x - 0.2, mse, 0.4, color="tab:orange", label="policy")
    ax.bar(x + 0.2, baseline, 0.4, color="gray", label="train-mean baseline")
    ax.set_xticks(x, names, rotation=90 if da > 8 else 0, fontsize=7)
    ax.set_ylabel("action MSE")
    if max(list(mse) + list(baseline) + [0]) > 0:
        ax.set_yscale("log")
    ax.legend(fontsize=7)
    fig.tight_layout()
    _save(fig, Path(path))


def format_report(r: dict) -> str:
    """The report as a small text table (the per-task lines of at most ``MAX_TASK_LINES`` tasks)."""
    from dynamo.eval.rollout import MAX_TASK_LINES

    lines = [f"{'episode':>8} {'steps':>6} {'mse':>10} {'baseline':>10} {'ratio':>7}"]
    for row in r["per_episode"]:
        lines.append(f"{row['episode']:>8} {row['steps']:>6} {row['mse']:>10.4g} {row['baseline_mse']:>10.4g} {row['ratio']:>7.3f}")
    lines.append(f"{'mean':>8} {'':>6} {r['mean']['mse']:>10.4g} {r['baseline']['mse']:>10.4g} {r['ratio']:>7.3f}")
    tasks = r.get("per_task") or {}
    if len(tasks) > MAX_TASK_LINES:                 # many tasks: their table stays in the report's JSON
        lines.append(f"{len(tasks)} tasks: per-task numbers in --out/--json")
    else:
        for task, t in tasks.items():
            lines.append(f"task {task}: {len(t['episodes'])} episode(s), mse {t['mse']:.4g}, baseline "
                         f"{t['baseline_mse']:.4g}, ratio {t['ratio']:.3f}")
    worst = np.argsort(r["mean"]["mse_per_dim"])[::-1][:5]
    lines.append("largest per-dimension MSE: " + ", ".join(
        f"{r['action_names'][j]} {r['mean']['mse_per_dim'][j]:.3g} (baseline {r['baseline']['mse_per_dim'][j]:.3g})"
        for j in worst))
    if r.get("train_overlap"):
        lines.append(f"warning: the policy was trained on episode(s) {r['train_overlap']}: these numbers are not held out")
    return "\n".join(lines)
