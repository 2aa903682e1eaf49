"""dynamo export: a policy folder (frozen encoder + head) as one TorchScript or ONNX file for a robot loop.

    dynamo export runs/sponge-knn --format torchscript --out sponge.pt
    dynamo export runs/sponge-knn --format onnx --out sponge.onnx        (pip install 'dynamo[export]')

The file maps the last obs_horizon observations, images (h, V, H, W, 3) uint8 at the training size
[+ state (h, ds)], to the next action chunk (p, da); FILE.json beside it says what the inputs mean.
dynamo.policies.export.load_exported(FILE) runs it with the same reset() / act(images) loop as
dynamo.load_policy. See dynamo.policies.export for details.
"""

from __future__ import annotations

import argparse


def add_parser(sub):
    p = sub.add_parser("export", help="export encoder + policy as TorchScript / ONNX",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("policy", help="policy folder (dynamo train-policy --out)")
    p.add_argument("--format", default="torchscript", choices=["torchscript", "onnx"])
    p.add_argument("--out", required=True, help="file to write (FILE.json is written beside it)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace FILE and FILE.json when an earlier export wrote them")
    p.add_argument("--check", action="store_true",
                   help="run the exported file and the Python policy on the same random images; report the difference")
    p.add_argument("--json", action="store_true", help="print the export metadata as JSON (last line)")
    p.set_defaults(func=run)
    return p


def _export_meta(side) -> bool:
    """Whether ``side`` is the FILE.json an earlier `dynamo export` wrote."""
    import json
    from pathlib import Path

    try:
        m = json.loads(Path(side).read_text())
    except (OSError, ValueError):
        return False
    return isinstance(m, dict) and isinstance(m.get("shapes"), dict) and m.get("format") in ("torchscript", "onnx")


def claim_files(args) -> None:
    """The output rule (dynamo.outputs) for export: FILE and FILE.json are new, or (with --overwrite) an earlier
    export's, known by its FILE.json; neither may lie inside the policy folder."""
    from dynamo.outputs import check_file_output

    side = str(args.out) + ".json"
    _check_writable(args.out)            # before the lock (which makes the folder)
    check_file_output(args.out, verb="export", inputs=[args.policy], overwrite=args.overwrite,
                      is_own=lambda p: _export_meta(side))
    check_file_output(side, verb="export", inputs=[args.policy], overwrite=args.overwrite, is_own=_export_meta,
                      name="--out (its FILE.json)")


def _check_writable(out) -> None:
    """Refuse, before tracing, an --out whose folder cannot be written (torch.jit would fail there with no path)."""
    import os
    from pathlib import Path

    from dynamo.errors import DynamoError

    d = Path(os.path.abspath(str(out))).parent
    while not d.exists() and d != d.parent:
        d = d.parent
    if not d.is_dir() or not os.access(d, os.W_OK | os.X_OK):
        raise DynamoError(f"--out {out}: the folder {d} cannot be written (read-only or no permission)")


def run(args) -> int:
    from pathlib import Path

    from dynamo.cli import print_json
    from dynamo.policies.export import check_export, export_policy

    claim_files(args)
    meta = export_policy(args.policy, args.format, args.out)
    size = Path(args.out).stat().st_size / 2**20
    ins = ", ".join(meta["inputs"])
    print(f"dynamo export: wrote {args.out} ({args.format}, {size:.1f} MiB; {meta['policy']}: ({ins}) -> chunk "
          f"({meta['pred_horizon']}, {meta['action_dim']}), execute {meta['action_horizon']}) and {args.out}.json")
    out = dict(meta, out=str(args.out), mib=round(size, 2))
    if args.check:
        diff = check_export(args.policy, args.out)
        print(f"dynamo export: max |exported - python| action difference over 16 random steps: {diff:.3g}")
        out["check_max_abs_diff"] = diff
    if args.json:
        print_json(out)
    return 0
