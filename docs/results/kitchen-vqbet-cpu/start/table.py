"""The first-task table of run_start.sh: per variant, tasks over evaluation seeds 0-2 (mean ± std), the first task
completed over the 150 rollouts, and the tasks of the rollouts that start with the kettle against the others.
`python table.py [EVAL_DIR] [--data STORE]` (EVAL_DIR: this folder; STORE: the demos, for their first tasks)."""

from __future__ import annotations

import argparse
import collections
import json
import re
from pathlib import Path

import numpy as np

ap = argparse.ArgumentParser()
ap.add_argument("evals", nargs="?", default=str(Path(__file__).parent))
ap.add_argument("--data", default=None)
a = ap.parse_args()

if a.data:
    from dynamo.data.store import EpisodeStore

    s = EpisodeStore(a.data)
    names = s.root.attrs["task_names"]
    first = collections.Counter(names[i].split(", ")[0] for i in s.episode_tasks())
    print(f"demos ({len(s.episode_tasks())}), first planned task:", ", ".join(f"{k} {v}" for k, v in first.most_common()))

runs = collections.defaultdict(dict)
for f in sorted(Path(a.evals).glob("eval_*_s[0-9].json")):
    m = re.match(r"eval_(.+)_s(\d)\.json", f.name)
    runs[m.group(1)][int(m.group(2))] = json.loads(f.read_text())["episodes"]
print("| variant | tasks, eval seeds 0 / 1 / 2 | mean ± std | first task (of 150): kettle / other, most common | "
      "tasks after a kettle start / another start |")
print("|---|---|---|---|---|")
for name, by_seed in runs.items():
    per = [np.mean([e["tasks_completed"] for e in by_seed[s]]) for s in sorted(by_seed)]
    eps = [e for s in sorted(by_seed) for e in by_seed[s]]
    firsts = collections.Counter(e["completed"][0] if e["completed"] else "none" for e in eps)
    kettle = [e["tasks_completed"] for e in eps if e["completed"][:1] == ["kettle"]]
    other = [e["tasks_completed"] for e in eps if e["completed"][:1] != ["kettle"]]
    common = ", ".join(f"{k} {v}" for k, v in firsts.most_common(4))
    print(f"| {name} | {' / '.join(f'{p:.2f}' for p in per)} | {np.mean(per):.2f} ± {np.std(per, ddof=1) if len(per) > 1 else 0:.2f} "
          f"| {len(kettle)} / {len(other)}: {common} | {np.mean(kettle) if kettle else float('nan'):.2f} / "
          f"{np.mean(other) if other else float('nan'):.2f} |")
