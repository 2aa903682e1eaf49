"""Tasks completed against passes over the training windows, the kitchen state row on 100 and on 566 DART demos
(the committed evaluations beside this folder): `python fork/passes.py` writes fork/passes.png and prints the points."""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

H = Path(__file__).resolve().parent.parent
BATCH = 128
ROWS = {  # demos: [(prior steps, windows, evaluation files)]
    100: [(3000, 27750, "budget/eval_vqbet_state_n01_s3000_s{}.summary.json"),
          (6000, 27750, "start/eval_vqbet_state_n01_s6000_t01_s{}.json"),
          (24000, 27750, "budget/eval_vqbet_state_n01_24k_s{}.summary.json")],
    566: [(6000, 156039, "evals/eval_vqbet_state_b_566n01_t0.1_s{}.summary.json"),
          (34000, 156039, "fork/eval_vqbet_state_n01_566_34k_s{}.json")],
}


def tasks(pattern: str) -> list[float]:
    out = []
    for s in range(3):
        d = json.loads((H / pattern.format(s)).read_text())
        out.append(float(d.get("summary", d)["tasks_completed_mean"]))
    return out


fig, ax = plt.subplots(figsize=(5, 3.6))
for demos, rows in ROWS.items():
    x, m, e = [], [], []
    for steps, windows, pattern in rows:
        t = tasks(pattern)
        x.append(steps * BATCH / windows)
        m.append(np.mean(t))
        e.append(np.std(t, ddof=1))
        print(f"{demos} demos, {steps} steps ({x[-1]:.1f} passes): {' / '.join(f'{v:.2f}' for v in t)} -> {m[-1]:.2f} +- {e[-1]:.2f}")
    ax.errorbar(x, m, yerr=e, marker="o", capsize=3, label=f"{demos} DART demos")
ax.axhline(3.0, color="gray", ls=":", lw=1)
ax.text(4.5, 3.05, "target 3.0", color="gray", fontsize=8)
ax.set_xscale("log")
ax.set_xlabel("passes over the training windows\n(prior steps x 128 / windows)", fontsize=9)
ax.set_ylabel("tasks completed (of 4), 3 x 50")
ax.set_title("Kitchen, VQ-BeT on the state (the `kitchen` head)", fontsize=9)
ax.legend(fontsize=8)
fig.tight_layout()
fig.savefig(Path(__file__).with_suffix(".png"), dpi=120)
