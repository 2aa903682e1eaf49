"""One deployed ``act()`` step on the CPU at 224 px, with 1 and 4 camera views (issue 7: goal < 50 ms).

The policy is the Allegro setting of the paper: a ResNet18 encoder (random weights: the speed does not depend on
them) and a kNN head over ~1000 training frames (the Allegro tasks have 543-1034 frames), 23-dim actions. Each timed
call re-plans (action_horizon 1), so every step pays for the encoder and the neighbour search; with the default
chunk execution most steps only pop the queue.

Rows, each the median (and 90th percentile) over ``--n`` calls after warm-up:

    encoder      the bare encoder forward on (V, 3, 224, 224), the same precision and memory layout as act() uses
                 (images arrive HWC, so the permuted batch has channels-last strides: oneDNN's fast path)
    encoder nchw the same forward on a contiguous NCHW batch (for reference: often slower on the CPU)
    act          DeployedPolicy.act(images) with images already at 224 px
    act+resize   act() on 480x640 camera frames (PIL resize to 224, as the importer resized the training data)
    torchscript  the exported file (dynamo export) driven by load_exported(...).act(images)

and the ratio of each to the bare encoder. act() runs the encoder under bf16 autocast where
``dynamo.utils.bf16_supported`` says the CPU is fast at it (AMX / AVX512-BF16); ``--fp32`` turns that off.

    python benchmarks/act_latency.py                  # 1 thread (this machine's rule), both view counts
    python benchmarks/act_latency.py --threads 4 --fp32
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import torch


def timeit(fn, n: int, warmup: int = 3) -> tuple[float, float]:
    for _ in range(warmup):
        fn()
    ts = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        ts.append((time.perf_counter() - t0) * 1e3)
    ts.sort()
    return statistics.median(ts), ts[min(len(ts) - 1, int(0.9 * len(ts)))]


def make_policy(views: int, n_keys: int, action_dim: int, size: int):
    """A DeployedPolicy: ResNet18 (random) + kNN over n_keys random training features."""
    from dynamo.encoders import load_encoder
    from dynamo.policies.deploy import DeployedPolicy
    from dynamo.policies.knn.configuration import KNNConfig
    from dynamo.policies.knn.modeling import KNNPolicy

    enc = load_encoder("random")
    cfg = KNNConfig(obs_dim=views * enc.embed_dim, action_dim=action_dim, k=5, pred_horizon=8, action_horizon=1)
    head = KNNPolicy(cfg)
    g = torch.Generator().manual_seed(0)
    head.keys = torch.randn(n_keys, cfg.obs_dim, generator=g)
    head.values = torch.rand(n_keys, cfg.pred_horizon, action_dim, generator=g) * 2 - 1
    meta = {"encoder": "random", "weights_hash": enc.weights_hash, "image_size": [size, size], "n_views": views,
            "cameras": [f"cam{v}" for v in range(views)]}
    return DeployedPolicy(head, meta, enc)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--views", default="1,4")
    ap.add_argument("--size", type=int, default=224)
    ap.add_argument("--n", type=int, default=20)
    ap.add_argument("--keys", type=int, default=1000)
    ap.add_argument("--fp32", action="store_true", help="no bf16 autocast, even where the CPU supports it")
    ap.add_argument("--no-export", action="store_true", help="skip the TorchScript row")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)

    import dynamo.utils
    from dynamo.data.features import autocast

    if args.fp32:
        dynamo.utils.bf16_supported = lambda device: False
    bf16 = dynamo.utils.bf16_supported("cpu")
    print(f"act() latency on CPU: {args.size} px, kNN over {args.keys} frames, 23-dim actions, "
          f"{torch.get_num_threads()} thread(s), encoder in {'bf16 autocast' if bf16 else 'float32'}, "
          f"torch {torch.__version__}")
    print(f"{'views':>5} {'row':>12} {'median ms':>10} {'p90 ms':>8} {'x encoder':>10} {'< 50 ms':>8}")
    rng = np.random.default_rng(0)
    for V in [int(v) for v in args.views.split(",")]:
        pol = make_policy(V, args.keys, 23, args.size)
        imgs = rng.integers(0, 256, (V, args.size, args.size, 3), dtype=np.uint8)
        cams = {f"cam{v}": rng.integers(0, 256, (480, 640, 3), dtype=np.uint8) for v in range(V)}
        x = torch.from_numpy(imgs).permute(0, 3, 1, 2)          # (V, 3, H, W) with HWC strides, as act() feeds it
        x_nchw = x.contiguous()

        @torch.no_grad()
        def encoder(inp):
            with autocast("cpu"):
                pol.encoder(inp)

        rows = {"encoder": timeit(lambda: encoder(x), args.n), "encoder nchw": timeit(lambda: encoder(x_nchw), args.n)}
        rows["act"] = timeit(lambda: pol.act(imgs), args.n)
        rows["act+resize"] = timeit(lambda: pol.act(cams), args.n)
        if not args.no_export:
            rows["torchscript"] = _torchscript_row(pol, imgs, args.n)
        base = rows["encoder"][0]
        for name, (med, p90) in rows.items():
            ok = "" if name.startswith("encoder") else ("yes" if med < 50 else "no")
            print(f"{V:>5} {name:>12} {med:>10.1f} {p90:>8.1f} {med / base:>10.2f} {ok:>8}")


def _torchscript_row(pol, imgs, n):
    """Save the benchmark policy as a folder, export it, time the exported runner (float32 by construction)."""
    from safetensors.torch import save_file

    from dynamo.policies.pretrained import save_policy
    from dynamo.policies.export import export_policy, load_exported

    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        run = d / "enc"
        run.mkdir()
        save_file({k: v.contiguous() for k, v in pol.encoder.state_dict().items()}, str(run / "encoder.safetensors"))
        (run / "encoder.json").write_text('{"arch": "resnet18"}')
        from dynamo.encoders import load_encoder

        meta = dict(pol.meta, encoder=str(run), weights_hash=load_encoder(str(run)).weights_hash)
        save_policy(pol.model, d / "pol", meta)
        export_policy(d / "pol", "torchscript", d / "pol.pt")
        runner = load_exported(d / "pol.pt")
        runner.action_horizon = 1
        return timeit(lambda: runner.act(imgs), n)


if __name__ == "__main__":
    main()
