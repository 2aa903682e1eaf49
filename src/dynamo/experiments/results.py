"""A reproduce run's report from whatever stages have finished: REPORT/table.md, table.csv, plot.png (through
:func:`dynamo.eval.report.write_report`), neighbours.png (Fig. 2) and results.json.

Each (row, column) of the table gathers its cells (one per seed) into one record: the metric of every finished
evaluation, the probe numbers of every distinct representation, and a status naming what is missing or failed.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from dynamo.experiments import tables as R


def _read_json(path: Path):
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None


def _finished(stage) -> dict | None:
    """The JSON output of a finished stage (None: no such stage, not finished, or unreadable)."""
    return _read_json(stage.done) if stage is not None and stage.finished() else None


def _cell_error(c) -> str | None:
    for st in (c.eval, c.probe):
        if st is not None and st.error:
            return st.error
    return None


def table_records(tab, cells) -> tuple[list[dict], int]:
    """One cell record (:mod:`dynamo.eval.report`) per (row, column), in the cells' order; and the failed cells."""
    groups: dict = {}
    for c in cells:
        groups.setdefault((c.row, c.column), []).append(c)
    records, failed = [], 0
    for cs in groups.values():
        rec, n_failed = _record(tab, cs)
        records.append(rec)
        failed += n_failed
    return records, failed


def _record(tab, cs) -> tuple[dict, int]:
    """The record of one (row, column) from its cells (one per seed), and how many of them failed."""
    row, column, env, pol = cs[0].row, cs[0].column, cs[0].env, cs[0].policy
    metric, bd = R.ENV_METRIC[env], R.BLOCK_DIMS[env]
    values, r2, br2, bknn, statuses, probed, failed = [], [], [], [], [], set(), 0
    for c in sorted(cs, key=lambda c: c.seed):
        if c.status != "ok":
            statuses.append(c.status)
            failed += c.status.startswith("failed")
            continue
        err = _cell_error(c)
        if err:
            failed += 1
            statuses.append(err)
        pr = _finished(c.probe)
        if pr and c.probe.done not in probed:          # one value per representation (shared pretraining: 1)
            probed.add(c.probe.done)
            r2.append(pr["linear_r2_mean"])
            br2.append(float(np.mean([pr["linear_r2"][i] for i in bd])))
            bknn.append(float(sum(pr["knn_error"][i] for i in bd) / max(sum(pr["knn_error_random"][i] for i in bd), 1e-12)))
        ev = _finished(c.eval)
        if ev:
            values.append(float(ev["summary"][metric]))
        elif not err:
            statuses.append("pending")
    status = "ok" if not statuses else "; ".join(dict.fromkeys(statuses))
    paper_col = pol if tab.columns == "policies" else env
    paper = tab.paper.get(row, {}).get(paper_col) if (tab.columns == "envs" or env == "pusht") else None
    return {"row": row, "label": R.REPS[row].label, "column": column, "env": env, "policy": pol, "metric": metric,
            "values": values, "probe_r2": r2, "probe_block_r2": br2, "probe_block_knn": bknn, "paper": paper,
            "status": status}, failed


def table_notes(tab, scale, envs, cells, budgets, proprio, share_pretraining) -> list[str]:
    """The paragraphs above the table: scale, metric, policy, what the probe columns mean, the pretraining budgets."""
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
        parts = [f"{row} {s['steps']}x{s['batch']}x{s['per_sample']}x{s['views']}={s['images']}" if "steps" in s
                 else f"{row} {s['epochs']} epochs (batch {s['batch']})" for row, s in per.items()]
        notes.append(f"Pretraining budget on {env} (steps x batch x online-encoder images per sample x views = "
                     "encoder images; per sample: DynaMo/RPT the window, BYOL/MoCo 2 views, TCN 3, MAE 1): "
                     + ", ".join(parts) + ".")
    return notes


def _embeddings(spec, data, device):
    from dynamo.data.features import embed_store
    from dynamo.data.store import EpisodeStore
    from dynamo.encoders import load_encoder

    store = EpisodeStore(data)
    return store, embed_store(store, load_encoder(spec, device=device), device=device)   # cached beside the store


def neighbours(out: Path, env: str, cells, device) -> dict | None:
    """Fig. 2 for ``env``: the seed-0 representations whose probe finished (their embeddings are cached)."""
    embs, store = {}, None
    for c in cells:
        label = R.REPS[c.row].label
        if c.env != env or c.seed != 0 or c.probe is None or not c.probe.finished() or label in embs:
            continue
        try:
            store, embs[label] = _embeddings(c.spec, c.data, device)
        except Exception as e:  # the figure is a view of finished stages; never lose the table for it
            print(f"[reproduce] neighbour figure: skipped {c.row} ({type(e).__name__}: {e})")
    if not embs:
        return None
    from dynamo.eval.neighbours import neighbour_figure

    return neighbour_figure(store, embs, out / "neighbours.png", k=20, block_dims=R.BLOCK_DIMS[env])


def write_outputs(out: Path, tab, scale, envs, cells, budgets, proprio, device, share_pretraining=False) -> dict:
    """The report files; returns the summary that results.json holds, plus ``table_text`` (table.md)."""
    from dynamo.eval.report import write_report
    from dynamo.utils import write_json

    records, failed = table_records(tab, cells)
    notes = table_notes(tab, scale, envs, cells, budgets, proprio, share_pretraining)
    rep = write_report(out, f"Table {tab.number} ({scale} scale): {tab.title}", records, relative_to=tab.relative_to,
                       notes=notes)
    nn = neighbours(out, envs[0], cells, device)
    text = (out / "table.md").read_text()
    summary = {"table": tab.number, "scale": scale, "out": str(out), "table_md": str(rep["table_md"]),
               "table_csv": str(rep["table_csv"]), "plot": str(rep["plot"]),
               "neighbours": str(out / "neighbours.png") if nn else None, "failed": failed,
               "records": rep["records"], "budgets": budgets, "neighbour_figure": nn}
    write_json(out / "results.json", summary)
    summary["table_text"] = text
    return summary
