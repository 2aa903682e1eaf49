"""The kitchen pixel column's tables from the files beside it (python pixels/table.py): per-seed tasks, mean ± std,
the 0-4 histogram at seed 0, held-out action error, probes by state group, tasks completed per row."""
import glob, json, os, statistics as st
import numpy as np
D = os.path.dirname(os.path.abspath(__file__))
G = {"arm 0-8": range(0, 9), "knobs + light 9-18": range(9, 19), "doors + kettle 19-25": range(19, 26)}
def load(p):
    try: return json.load(open(p))
    except Exception: return None
print("| encoder, head | tasks, seeds 0 / 1 / 2 | mean ± std | 0/1/2/3/4 tasks, seed 0 | held-out ratio |")
print("|---|---|---|---|---|")
for tag in ("random", "random_init1", "dynamo", "dynamo_ps1", "dynamo15k", "dynamo15k_ps1"):   # dynamo_ps1: the second pretraining seed
    # (run_pretrainseed.sh); dynamo15k: 15,500 pretraining steps (40 epochs), run_pixels.sh with STEPS=15500;
    # dynamo15k_ps1: its second pretraining seed (SEED=1 run_pixels15k.sh); random_init1: --encoder random:1
    for v in ("plain", "proprio"):
        P = f"vqbet_px_{tag}_{v}"
        ev = [(load(f"{D}/eval_{P}_s{s}.json") or {}).get("summary") for s in range(3)]
        t = [e["tasks_completed_mean"] for e in ev if e]
        if not t and not os.path.exists(f"{D}/{P}"): continue
        h = ev[0]["tasks_completed_hist"] if ev[0] else None
        hs = " / ".join(str(round(x * ev[0]["episodes"])) for x in h) if h else ""
        off = load(f"{D}/offline_{P}/report.json")
        ms = f"{np.mean(t):.2f} ± {np.std(t, ddof=1) if len(t) > 1 else 0:.2f}" if t else ""
        print(f"| {tag}, {v} | {' / '.join(f'{x:.2f}' for x in t)} | {ms} | {hs} | {off['ratio']:.3f} |" if off else
              f"| {tag}, {v} | {' / '.join(f'{x:.2f}' for x in t)} | {ms} | {hs} | |")
print()
print("| encoder | " + " | ".join(f"R² {g}" for g in G) + " | " + " | ".join(f"kNN ratio {g}" for g in G) + " | 1-NN action MSE / mean | embed_dir_std |")
print("|---|" + "---|" * (2 * len(G) + 2))
for tag in ("random", "random_init1", "dynamo", "dynamo_ps1", "dynamo15k", "dynamo15k_ps1", "random_split1", "dynamo_ps1_split1"):   # split1: probe --seed 1
    r = load(f"{D}/probe_px_{tag}.json")
    if not r: continue
    r2 = np.array(r["linear_r2"]); kr = np.array(r["knn_error_ratio"])
    print(f"| {tag} | " + " | ".join(f"{np.mean(r2[list(i)]):.2f} (median {np.median(r2[list(i)]):.2f})" for i in G.values()) + " | "
          + " | ".join(f"{np.mean(kr[list(i)]):.2f}" for i in G.values())
          + f" | {r['nn_action_mse']:.3f} / {r['mean_action_mse']:.3f} | {r['embed_dir_std']:.3f} |")
print()
from collections import Counter
names = ["kettle", "microwave", "slide cabinet", "hinge cabinet", "top burner", "bottom burner", "light switch"]
print("| encoder, head | episodes | " + " | ".join(names) + " |")
print("|---|---|" + "---|" * len(names))
for tag in ("random", "random_init1", "dynamo", "dynamo_ps1", "dynamo15k", "dynamo15k_ps1"):
    for v in ("plain", "proprio"):
        c = Counter(); n = 0
        for s in range(3):
            e = load(f"{D}/eval_vqbet_px_{tag}_{v}_s{s}.json")
            if not e: continue
            for ep in e["episodes"]: n += 1; c.update(ep["completed"])
        if n: print(f"| {tag}, {v} | {n} | " + " | ".join(str(c[k]) for k in names) + " |")
