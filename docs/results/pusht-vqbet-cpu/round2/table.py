"""The Push-T pixel column's second round, from the files beside it (python round2/table.py): per-seed final
coverage, mean ± std, success, held-out action error, the policy's training time; then the probes."""
import json, os
import numpy as np
D = os.path.dirname(os.path.abspath(__file__))
def load(p):
    try: return json.load(open(p))
    except Exception: return None
print("| encoder, head input | final coverage, seeds 0 / 1 / 2 | mean ± std | success | held-out action error / mean action's | policy training |")
print("|---|---|---|---|---|---|")
for tag in ("random", "dynamo40"):
    for v in ("plain", "proprio"):
        P = f"vqbet6k_n0.5_{tag}_{v}"
        ev = [(load(f"{D}/eval_{P}_s{s}.json") or {}).get("summary") for s in range(3)]
        c = [e["final_coverage_mean"] for e in ev if e]
        sr = [e["success_rate"] for e in ev if e]
        off = load(f"{D}/offline_{P}.json"); pol = load(f"{D}/policy_{P}.json") or {}
        if not c and not off: continue
        ms = f"{np.mean(c):.3f} ± {np.std(c, ddof=1) if len(c) > 1 else 0:.3f}" if c else ""
        t = pol.get("train_seconds") or pol.get("seconds")
        print(f"| {tag}, {v} | {' / '.join(f'{x:.3f}' for x in c)} | {ms} | {np.mean(sr):.2f} | "
              f"{off['ratio']:.3f} | {f'{t / 60:.1f} min' if t else ''} |" if sr else
              f"| {tag}, {v} | | | | {off['ratio']:.3f} | |")
print()
print("| encoder | R² agent x, y | R² block x, y | R² angle | kNN ratio agent x, y | kNN ratio block x, y | 1-NN action MSE |")
print("|---|---|---|---|---|---|---|")
for tag in ("random", "dynamo40"):
    r = load(f"{D}/probe_{tag}.json")
    if not r: continue
    a, k = r["linear_r2"], r["knn_error_ratio"]
    print(f"| {tag} | {a[0]:.2f}, {a[1]:.2f} | {a[2]:.2f}, {a[3]:.2f} | {a[4]:.2f} | {k[0]:.2f}, {k[1]:.2f} | "
          f"{k[2]:.2f}, {k[3]:.2f} | {r['nn_action_mse']:.0f} |")
