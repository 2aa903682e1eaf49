"""`dynamo collect ENV --episodes N --image-size S --seed K --out DATA [--workers W]`: scripted-expert
demonstrations -> EpisodeStore (Diffusion Policy's zarr layout). Rerun the same command to resume a
killed collection."""

from __future__ import annotations

import time
from pathlib import Path


def add_parser(sub):
    p = sub.add_parser("collect", help="scripted-expert demonstrations -> episode store",
                       description=__doc__.split("\n\n")[0])
    from dynamo.envs.base import REGISTRY       # names only: building an env's module is left to the run
    p.add_argument("env", help=f"environment name: {', '.join(sorted(REGISTRY))}")
    p.add_argument("--episodes", type=int, required=True, help="number of successful episodes to keep")
    p.add_argument("--image-size", type=int, default=96, help="frame size in px (96 for CPU work, 224 as in the paper)")
    p.add_argument("--seed", type=int, default=0, help="dataset seed K: candidate i uses env seed K*100000+i")
    p.add_argument("--out", required=True, help="output store folder (written atomically)")
    p.add_argument("--workers", type=int, default=1, help="parallel worker processes")
    p.add_argument("--state-only", action="store_true",
                   help="simulate without pixels (blockpush, kitchen; several times faster): a store for policies "
                        "on --encoder state, its frames all zeros, refused by anything that encodes images")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="an env's collect setting: kitchen --set orders=8 (plan the demos from 8 task orders "
                        "instead of all 840), --set action_noise=0.1 (execute the expert's action plus noise, "
                        "record the clean one), --set handover=3 (the expert's moves hand over at 3 x their "
                        "tolerance)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print a JSON summary as the last line")
    p.set_defaults(func=run)
    return p


def _claim(out: Path) -> str:
    """The output rule (dynamo.outputs) for collect, which never writes into an existing --out: a rerun finds
    its own store complete (or resumes DATA.partial) and changes nothing. An existing file, or a folder that
    another verb made, is refused; an unmarked non-empty folder is left to collect(), which accepts only the same
    dataset, complete, and refuses anything else; an empty folder is removed so that the store can take its place."""
    from dynamo.outputs import MARKER, acquire, check_inputs, check_output, read_marker

    check_inputs(out)
    acquire(out, "collect")          # one writer at a time: a second collect of --out is refused, naming the first
    if out.is_dir() and read_marker(out) is None and any(p.name != MARKER for p in out.iterdir()):
        return "unmarked"
    state = check_output(out, verb="collect", resume=True)
    if state == "empty":
        (out / MARKER).unlink(missing_ok=True)
        out.rmdir()
    return state


def run(args) -> int:
    from dynamo.cli import print_json
    from dynamo.config import parse_sets
    from dynamo.data.writer import partial_path
    from dynamo.envs.collect import collect
    from dynamo.outputs import mark, read_marker

    t0 = time.perf_counter()
    out = Path(args.out)
    state = _claim(out)
    existed = out.exists()
    resumed = (not existed) and partial_path(out).exists()
    try:
        store = collect(args.env, args.episodes, image_size=args.image_size, seed=args.seed, out=args.out,
                        workers=args.workers, progress=not args.no_progress, state_only=args.state_only,
                        options=parse_sets(args.set))
    except BaseException:
        if state == "empty" and not out.exists():
            out.mkdir()          # the user's empty folder, as it was
        raise
    if read_marker(out) is None:
        mark(out, "collect", [p.name for p in out.iterdir()])
    dt = time.perf_counter() - t0
    lengths = store.episode_lengths
    summary = {"out": str(store.path), "env": args.env, "episodes": store.n_episodes, "steps": store.n_steps,
               "mean_length": float(lengths.mean()), "image_size": args.image_size, "seconds": round(dt, 2),
               "resumed": resumed, "already_complete": existed, "state_only": not store.has_pixels,
               "env_options": store.attrs.get("env_options", {})}
    what = f"{store.n_episodes} episodes ({store.n_steps} steps, mean length {lengths.mean():.0f})"
    if existed:
        print(f"{store.path}: already complete, {what}")
    else:
        print(f"{'resumed and completed' if resumed else 'wrote'} {what} in {store.path} ({dt:.1f} s)")
    if args.json:
        print_json(summary)
    return 0
