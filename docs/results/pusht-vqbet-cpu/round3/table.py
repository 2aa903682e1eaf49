"""The Push-T pixel column's third round (python round3/table.py): a second pretraining seed of the 40-epoch DynaMo
and a second random init under round 2's head, beside round 2's runs (../round2), then both seeds pooled.
Per-seed final coverage, mean ± std, held-out action error; then the probes."""
import json, os
import numpy as np
D = os.path.dirname(os.path.abspath(__file__))
R2 = os.path.join(D, "..", "round2")
RUNS = (("random init (torch seed 0)", R2, "random"), ("random init (torch seed 1)", D, "random_ps1"),
        ("DynaMo 40 ep (pretraining seed 0)", R2, "dynamo40"), ("DynaMo 40 ep (pretraining seed 1)", D, "dynamo40_ps1"))
def load(p):
    try: return json.load(open(p))
    except Exception: return None
def cov(d, tag, v):
    P = f"vqbet6k_n0.5_{tag}_{v}"
    ev = [(load(f"{d}/eval_{P}_s{s}.json") or {}).get("summary") for s in range(3)]
    return [e["final_coverage_mean"] for e in ev if e], load(f"{d}/offline_{P}.json")
ms = lambda c: f"{np.mean(c):.3f} ± {np.std(c, ddof=1) if len(c) > 1 else 0:.3f}" if c else ""
for v, name in (("proprio", "+ agent position (--proprio 2)"), ("plain", "plain")):
    print(f"\n**{name}**\n")
    print("| encoder | final coverage, eval seeds 0 / 1 / 2 | mean ± std | held-out action error / mean action's |")
    print("|---|---|---|---|")
    pooled = {}
    for label, d, tag in RUNS:
        c, off = cov(d, tag, v)
        pooled.setdefault(label.split(" (")[0], []).extend(c)
        print(f"| {label} | {' / '.join(f'{x:.3f}' for x in c)} | {ms(c)} | {off['ratio']:.3f} |" if off else
              f"| {label} | {' / '.join(f'{x:.3f}' for x in c)} | {ms(c)} | |")
    for k, c in pooled.items():
        print(f"| {k}, both seeds ({len(c)} evaluations) | min {min(c):.3f}, max {max(c):.3f} | {ms(c)} | |" if c else "")
    # paired by evaluation seed (the same 50 initial states): every DynaMo run against every random init
    per = {tag: cov(d, tag, v)[0] for _, d, tag in RUNS}
    diffs = [per[a][s] - per[b][s] for a in ("dynamo40", "dynamo40_ps1") for b in ("random", "random_ps1")
             for s in range(3) if len(per[a]) > s and len(per[b]) > s]
    if diffs:
        print(f"\nPaired by evaluation seed, DynaMo minus random init over {len(diffs)} pairs (2 x 2 runs x 3 seeds "
              f"where present): mean {np.mean(diffs):+.3f}, min {min(diffs):+.3f}, max {max(diffs):+.3f}, "
              f"{sum(d > 0 for d in diffs)} of {len(diffs)} positive.")
# the probes, all with this round's probe (features nearly constant in training left out): five random inits (torch
# seeds 0-4) and both DynaMo pretraining seeds, on data64's held-out episodes of split 0 (`dynamo probe`'s default)
# and of split 1 (`--seed 1`: the episodes pretraining seed 1 held out, which pretraining seed 0 trained on)
names = [("random init, torch seed 0", "random")] + [(f"random init, torch seed {i}", f"random_{i}") for i in range(1, 5)] + [
    ("DynaMo 40 ep, pretraining seed 0", "runs_dynamo40"), ("DynaMo 40 ep, pretraining seed 1", "runs_dynamo40_ps1")]
for title, suffix in (("Split 0 (the default):", ""),
                      ("Split 1 (`--seed 1`, held-out episodes 0, 3, 13, 21, 23, 72, 78, 81, 85, 94):", "_split1")):
    print(f"\n{title}\n")
    print("| encoder (probes/) | R² agent x, y | R² block x, y | R² angle | kNN ratio agent x, y | kNN ratio block x, y | 1-NN action MSE |")
    print("|---|---|---|---|---|---|---|")
    for label, n in names:
        r = load(f"{D}/probes/probe_{n}{suffix}.json")
        if not r: continue
        a, k = r["linear_r2"], r["knn_error_ratio"]
        print(f"| {label} | {a[0]:.2f}, {a[1]:.2f} | {a[2]:.2f}, {a[3]:.2f} | {a[4]:.2f} | {k[0]:.2f}, {k[1]:.2f} | "
              f"{k[2]:.2f}, {k[3]:.2f} | {r['nn_action_mse']:.0f} |")
