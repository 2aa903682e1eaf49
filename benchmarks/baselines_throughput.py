"""Training speed of every objective in the shared trainer, in encoder images per second, measured in one run.

"Encoder images" counts every image the online encoder sees per step (BYOL/MoCo: 2 augmented views per
frame; TCN: anchor, positive, negative; DynaMo/RPT/inverse_gt: every frame of the window; MAE: one masked
frame), which is the unit the mini-scale budgets are equal in. Also prints each method's ratio to DynaMo.

    python benchmarks/baselines_throughput.py [--data /work/data/toy64] [--batch 32] [--steps 3] [--arch resnet18]
"""

import argparse
import json
import tempfile
import time

import torch

from dynamo.config import make_config
from dynamo.train import Trainer

IMAGES_PER_SAMPLE = {  # online-encoder images per batch element, per camera view
    "dynamo": None, "rpt": None, "inverse_gt": None, "dynamo_gt": None,   # = window length
    "byol": 2, "byol_t": 2, "moco": 2, "tcn_sv": 3, "mae": 1,
}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", default="/work/data/toy64")
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--steps", type=int, default=3)
    ap.add_argument("--arch", default="resnet18")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--methods", default="dynamo,byol,byol_t,moco,tcn_sv,rpt,mae,inverse_gt,dynamo_gt")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    rates = {}
    for m in a.methods.split(","):
        arch = dict(arch="vit_tiny", arch_kwargs={}) if m == "mae" else dict(arch=a.arch)
        cfg = make_config("pusht", dict(method=m, batch_size=a.batch, steps=a.steps + 1, warmup_epochs=0,
                                        ckpt_every=10_000, log_every=1, bf16="off", **arch))
        with tempfile.TemporaryDirectory() as d:
            tr = Trainer(cfg, a.data, d, device="cpu", progress=False, log=lambda *x: None)
        per = IMAGES_PER_SAMPLE[m] or tr.objective.window
        obj, opt = tr.objective.train(), tr.opt

        def step(i):  # the trainer's inner loop without logging and checkpoints
            out = obj(tr.windows.load(tr.windows.batch(i)))
            opt.zero_grad(set_to_none=True)
            out["loss"].backward()
            opt.step()
            obj.on_step(i + 1, a.steps + 1)

        step(0)                                           # warm-up
        t = time.perf_counter()
        for i in range(1, a.steps + 1):
            step(i)
        dt = (time.perf_counter() - t) / a.steps
        rates[m] = a.batch * per * tr.store.n_views / dt
    base = rates.get("dynamo")
    print(json.dumps({"arch": a.arch, "batch": a.batch, "threads": a.threads,
                      "encoder_images_per_s": {k: round(v, 1) for k, v in rates.items()},
                      "vs_dynamo": {k: round(v / base, 2) for k, v in rates.items()} if base else None}))


if __name__ == "__main__":
    main()
