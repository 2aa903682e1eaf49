"""A reproduced table as files: ``table.md`` (ours beside the paper's), ``table.csv`` (one line per cell) and a bar
plot (``plot.png``: our mean +- std over seeds as bars, the paper's number as a hollow diamond).

A *cell record* (what :func:`write_report` takes) is a dict::

    row, label        representation key and its printed name
    column            env (Tables 1, 4-6) or policy class (Table 3)
    metric            the env's metric name (final_coverage_mean, blocks_in_target_mean, success_rate)
    values            the metric of each finished seed, in seed order
    probe_r2          held-out linear-probe R^2 (mean over state dims) of each seed's representation
    probe_block_r2    the same over the block position dims only
    probe_block_knn   block-position error of the 20 nearest training frames / that of 20 random ones, per seed
    paper             the paper's number (absolute, or % for relative tables) or None
    status            "ok" | "pending" | "weights missing: ..." | "n/a: ..." | "failed: ..."

For relative tables (``relative_to`` = a row key) our number is mean(row) / mean(reference row) in the same column,
in %, with the row's std scaled the same way, as the paper reports Tables 5 and 6.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from dynamo.utils import atomic_path


def _mean_std(v):
    v = [x for x in v if x is not None and np.isfinite(x)]
    if not v:
        return None, None
    return float(np.mean(v)), float(np.std(v))


def summarise(records: list[dict], relative_to: str | None = None) -> list[dict]:
    """Add mean / std (and relative mean / std) to each record; returns new dicts."""
    ref = {}
    if relative_to:
        for r in records:
            if r["row"] == relative_to:
                ref[r["column"]] = _mean_std(r.get("values", []))[0]
    out = []
    for r in records:
        r = dict(r)
        r["mean"], r["std"] = _mean_std(r.get("values", []))
        r["probe_r2_mean"] = _mean_std(r.get("probe_r2", []))[0]
        r["probe_block_r2_mean"] = _mean_std(r.get("probe_block_r2", []))[0]
        r["probe_block_knn_mean"] = _mean_std(r.get("probe_block_knn", []))[0]
        r["relative_mean"] = r["relative_std"] = None
        base = ref.get(r["column"])
        if relative_to and r["mean"] is not None and base:
            r["relative_mean"] = 100.0 * r["mean"] / base
            r["relative_std"] = 100.0 * r["std"] / base
        out.append(r)
    return out


def _fmt(x, nd=2):
    return "—" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{nd}f}"


def _cell_text(r: dict, relative: bool) -> str:
    status = r.get("status", "ok")
    paper = r.get("paper")
    ptxt = "" if paper is None else (f" ({paper:g}%)" if relative else f" ({paper:.2f})")
    if r["mean"] is None:
        return (status if status != "ok" else "pending") + ptxt
    if relative:
        if r["relative_mean"] is None:
            ours = f"{_fmt(r['mean'])} ± {_fmt(r['std'])} (no reference)"
        else:
            ours = f"{r['relative_mean']:.0f} ± {r['relative_std']:.0f}%"
    else:
        ours = f"{_fmt(r['mean'])} ± {_fmt(r['std'])}"
    n = len([v for v in r.get("values", []) if v is not None])
    extra = f" [{n} seed{'s' if n != 1 else ''}]"
    if status not in ("ok",):
        extra += f" {status}"
    return ours + ptxt + extra


def _ordered(records, key):
    seen = []
    for r in records:
        if r[key] not in seen:
            seen.append(r[key])
    return seen


def _layout(records):
    """(row keys, columns, {(row, column): record}, {row: label}) in the records' order."""
    by = {(r["row"], r["column"]): r for r in records}
    return _ordered(records, "row"), _ordered(records, "column"), by, {r["row"]: r["label"] for r in records}


def write_markdown(path, title: str, records: list[dict], relative_to: str | None = None, notes: list[str] = ()) -> str:
    rows, cols, by, labels = _layout(records)
    rel = relative_to is not None
    envs = _ordered(records, "env") if all("env" in r for r in records) else []
    head = ["Representation"]
    head += [f"{c}: ours{' (% of ' + labels.get(relative_to, relative_to) + ')' if rel else ''} (paper)" for c in cols]
    head += [f"{e}: probe block R² / block kNN" for e in envs]     # one per env: the representation, not the policy
    lines = [f"# {title}", ""]
    lines += list(notes) + ([""] if notes else [])
    lines.append("| " + " | ".join(head) + " |")
    lines.append("|" + "---|" * len(head))
    for row in rows:
        cells = [labels[row]]
        for c in cols:
            r = by.get((row, c))
            cells.append("" if r is None else _cell_text(r, rel))
        for e in envs:
            r = next((r for r in records if r["row"] == row and r["env"] == e and r["probe_block_r2_mean"] is not None),
                     None)
            cells.append("—" if r is None else f"{_fmt(r['probe_block_r2_mean'])} / {_fmt(r['probe_block_knn_mean'])}")
        lines.append("| " + " | ".join(cells) + " |")
    text = "\n".join(lines) + "\n"
    with atomic_path(path) as tmp:
        Path(tmp).write_text(text)
    return text


CSV_FIELDS = ["row", "label", "column", "metric", "n_seeds", "mean", "std", "values", "paper", "relative_mean",
              "relative_std", "probe_r2_mean", "probe_block_r2_mean", "probe_block_knn_mean", "status"]


def write_csv(path, records: list[dict]) -> None:
    with atomic_path(path) as tmp:
        with open(tmp, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=CSV_FIELDS)
            w.writeheader()
            for r in records:
                vals = [v for v in r.get("values", []) if v is not None]
                w.writerow({
                    "row": r["row"], "label": r["label"], "column": r["column"], "metric": r.get("metric", ""),
                    "n_seeds": len(vals), "mean": r["mean"], "std": r["std"],
                    "values": " ".join(f"{v:.4f}" for v in vals), "paper": r.get("paper"),
                    "relative_mean": r["relative_mean"], "relative_std": r["relative_std"],
                    "probe_r2_mean": r["probe_r2_mean"], "probe_block_r2_mean": r["probe_block_r2_mean"],
                    "probe_block_knn_mean": r["probe_block_knn_mean"],
                    "status": r.get("status", "ok"),
                })


def write_plot(path, title: str, records: list[dict], relative_to: str | None = None) -> None:
    """Grouped bars: one group per column, one bar per row (ours, std as error bar), paper as black markers."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows, cols, by, labels = _layout(records)
    rel = relative_to is not None
    width = 0.8 / max(1, len(rows))
    fig, axes = plt.subplots(1, len(cols), figsize=(max(4.0, 0.45 * len(rows) + 1.5) * len(cols), 3.8), squeeze=False)
    for ax, c in zip(axes[0], cols):
        for i, row in enumerate(rows):
            r = by.get((row, c))
            if r is None:
                continue
            m, s = (r["relative_mean"], r["relative_std"]) if rel else (r["mean"], r["std"])
            x = i * width
            if m is not None:
                ax.bar(x, m, width * 0.9, yerr=s or 0.0, capsize=2, color=f"C{i % 10}", ecolor="0.4",
                       label=labels[row])
            else:
                ax.text(x, 0, "×", ha="center", va="bottom", fontsize=8, color="grey")
            if r.get("paper") is not None:
                ax.plot(x, r["paper"], marker="D", color="k", markerfacecolor="none", markersize=6, linestyle="none")
        ax.set_xticks([i * width for i in range(len(rows))])
        ax.set_xticklabels([labels[r] for r in rows], rotation=60, ha="right", fontsize=7)
        metric = next((r.get("metric") for r in records if r["column"] == c), "")
        ax.set_title(f"{c}" + (f" ({metric})" if metric else ""), fontsize=9)
        ax.set_ylabel("% of full DynaMo" if rel else "ours (bars, ± std) vs paper (◇)", fontsize=8)
        ax.set_ylim(bottom=0.0)
    import textwrap

    fig.suptitle("\n".join(textwrap.wrap(title, 60)), fontsize=9)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(str(tmp), dpi=110, format="png")
    plt.close(fig)


def write_report(out, title: str, records: list[dict], relative_to: str | None = None,
                 notes: list[str] = ()) -> dict:
    """``out``/table.md, table.csv, plot.png from cell records (see module doc). Returns {name: path}."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    recs = summarise(records, relative_to)
    write_markdown(out / "table.md", title, recs, relative_to, notes)
    write_csv(out / "table.csv", recs)
    write_plot(out / "plot.png", title, recs, relative_to)
    return {"table_md": out / "table.md", "table_csv": out / "table.csv", "plot": out / "plot.png", "records": recs}
