"""The kitchen state row against the prior's budget and regularisation (python budget/table.py): the `kitchen` VQ-BeT
default (CPU GPT, windows 10 / 1, temperature 0.1) on the 100-demo DART store, each variant's 3 x 50 rollouts,
training-window error split (benchmarks/vqbet_errors.py) and held-out action error (10 DART demos, eval-offline)."""
import json, os, re, statistics as st
D = os.path.dirname(os.path.abspath(__file__))
ROWS = (("3,000 prior steps", "s3000"), ("**6,000 prior steps (the `kitchen` default), retrained here**", "s6000"),
        ("6,000, head training seed 1", "hs1"), ("24,000 prior steps", "24k"),
        ("6,000, GPT dropout 0.1 (default 0)", "drop01"), ("6,000, input noise 0.2 (default 0.05)", "noise02"),
        ("6,000, a window of 20 observations (default 10)", "win20"))
print("| `kitchen` head on 100 DART demos (state) | tasks, eval seeds 0 / 1 / 2 | mean ± std | 0 / 1 / 2 / 3 / 4 tasks (of 50), seed 0 "
      "| training windows: argmax / sampled error | code acc. 1 / 2 | held-out action error / mean action's |")
print("|---|---|---|---|---|---|---|")
for name, k in ROWS:
    P = f"vqbet_state_n01_{k}"
    ev = [f"{D}/eval_{P}_s{s}.summary.json" for s in range(3)]
    if not all(os.path.exists(e) for e in ev): continue
    ev = [json.load(open(e)) for e in ev]
    t = [e["tasks_completed_mean"] for e in ev]
    h = " / ".join(str(round(x * ev[0]["episodes"])) for x in ev[0]["tasks_completed_hist"])
    err = open(f"{D}/vqbet_errors_{P}.txt").read()
    am, sm = re.search(r"argmax ([\d.]+)\s+sampled ([\d.]+)", err).groups()
    c1, c2 = re.search(r"code accuracy \(argmax\) ([\d.]+) ([\d.]+)", err).groups()
    off = f"{D}/offline_{P}.json"
    ho = f"{json.load(open(off))['ratio']:.3f}" if os.path.exists(off) else "–"
    print(f"| {name} | {' / '.join(f'{x:.2f}' for x in t)} | {st.mean(t):.2f} ± {st.stdev(t):.2f} | {h} | {am} / {sm} | {c1} / {c2} | {ho} |")
