"""Block Pushing, the preset-or-budget experiment (run_target.sh; python target/table.py): held-out probes of random
init, DynaMo with the paper's EMA preset (../evals, run_pixels.sh), with the SimSiam target, at 40 epochs, at
96 px, and pretrained on 900 other demos (collect --seed 1), all probed on the same 100 demos (seed 0). State dims: effector x, y; red block x, y, yaw; green block x, y, yaw; targets."""
import json, os
D = os.path.dirname(os.path.abspath(__file__))
E = os.path.join(D, "..", "evals")
ROWS = (("random init (README's probe, run_pixels.sh)", f"{E}/probe_random.json"),
        ("random init (store re-collected, probed again)", f"{D}/probe_random.json"),
        ("DynaMo, EMA preset (README, run_pixels.sh)", f"{E}/probe_dynamo.json"),
        ("DynaMo, SimSiam target, no fd dropout, 8 epochs (run_target.sh 1)", f"{D}/probe_dynamo_simsiam.json"),
        ("DynaMo, EMA preset, 40 epochs (run_target.sh 2)", f"{D}/probe_dynamo_bp40.json"),
        ("random init, 96 px (run_target.sh 3)", f"{D}/probe_random_96.json"),
        ("DynaMo, EMA preset, 8 epochs, 96 px (run_target.sh 3)", f"{D}/probe_dynamo_bp8_96.json"),
        ("DynaMo, EMA preset, 2 epochs of 810 other demos (run_diverse.sh)", f"{D}/probe_dynamo_bp2_900.json"))
print("| encoder (frozen, both views; 64 px unless said) | R² effector x, y | R² red block x, y | R² green block x, y | R² yaws (red, green) | 20-NN error / random pairs, red x, y; green x, y | 1-NN action MSE / mean action's | embed_dir_std |")
print("|---|---|---|---|---|---|---|---|")
for name, p in ROWS:
    if not os.path.exists(p): continue
    r = json.load(open(p)); a, k = r["linear_r2"], r["knn_error_ratio"]
    print(f"| {name} | {a[0]:.2f}, {a[1]:.2f} | {a[2]:.2f}, {a[3]:.2f} | {a[5]:.2f}, {a[6]:.2f} | {a[4]:.2f}, {a[7]:.2f} | "
          f"{k[2]:.2f}, {k[3]:.2f}; {k[5]:.2f}, {k[6]:.2f} | {r['nn_action_mse'] / r['mean_action_mse']:.2f} | "
          f"{r.get('embed_dir_std', float('nan')):.2f} |")
