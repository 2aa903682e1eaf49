"""`dynamo import FORMAT SRC --out DATA`: datasets people already have -> EpisodeStore.

    dynamo import lerobot  ~/lerobot/pusht --out data/pusht --cameras observation.image
    dynamo import lerobot  lerobot/pusht --out data/pusht            (a Hub repo id: the Hugging Face cache, online once)
    dynamo import hdf5     robomimic/lift/ph/image.hdf5 --out data/lift --cameras agentview,robot0_eye_in_hand
    dynamo import video    recordings/allegro --out data/allegro --image-size 224
    dynamo import zarr     pusht_cchi_v7_replay.zarr                 (no --out: validate in place, no copy)

Streaming, one episode in memory at a time; the output appears only when complete (DATA.partial
while writing, removed on error). See ``dynamo.data.formats`` for the exact layouts read.
"""

from __future__ import annotations

from pathlib import Path

from dynamo.errors import DynamoError


LAYOUTS = """layouts read (full details: pydoc dynamo.data.formats.<lerobot|zarr_dp|hdf5|video>):
  lerobot  meta/info.json + data/**.parquet + videos/**.mp4 (v2.0/v2.1: one file per episode;
           v3.0: packed files, offsets in meta/episodes/*.parquet); image features in parquet work too
  zarr     data/<camera> (N,H,W,3), data/action, data/<state keys>, meta/episode_ends (Diffusion Policy)
  hdf5     data/demo_<n>/{actions, states, obs/<cam>_image|_rgb} (robomimic, LIBERO);
           episode_<n>/{observations, actions} (Minari); observations + actions + terminals/timeouts (D4RL)
  video    SRC/**/<episode>/{actions.npy|csv, [states.npy|csv], <cam>.mp4 | <cam>/*.png | <cam>.npy};
           streams of different rates are aligned by <name>_timestamps.npy or a CSV time column
"""


def add_parser(sub):
    from dynamo.data.formats import FORMATS

    import argparse

    p = sub.add_parser("import", help="convert a LeRobot / zarr / HDF5 / video-folder dataset into an episode store",
                       description=__doc__, epilog=LAYOUTS, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("format", choices=list(FORMATS), help="source layout")
    p.add_argument("src", help="source dataset (folder or file); lerobot: also a Hugging Face Hub dataset repo id "
                               "ORG/NAME (when ORG is no local folder), read from the Hub's cache (HF_HUB_CACHE) and "
                               "downloaded there once (HF_HUB_OFFLINE=1: the cache only)")
    p.add_argument("--revision", help="lerobot from the Hub: the branch, tag or commit to read (default: main)")
    p.add_argument("--out", help="output store folder (required except for `zarr`, which then only validates)")
    p.add_argument("--cameras", help="comma list of cameras = views, in order (default: all the source has)")
    p.add_argument("--action-key", help="action array / column / file stem (comma list: concatenated)")
    p.add_argument("--state-key", help="state array(s) / column(s) / file stem (comma list: concatenated)")
    p.add_argument("--image-size", help="resize frames to S x S (or HxW), PIL bilinear with antialiasing, no crop")
    p.add_argument("--fps", type=float, help="resample to this rate by timestamps (lerobot, video): nearest step to each 1/fps")
    p.add_argument("--every", type=int, default=1, help="keep every n-th step (any format; actions are picked, not summed)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace --out when an earlier `dynamo import` wrote it (only once the import succeeds)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print a JSON summary as the last line")
    p.set_defaults(func=run)
    return p


def _summary(store, copied=True) -> dict:
    return {
        "path": str(store.path), "episodes": store.n_episodes, "steps": store.n_steps, "views": store.views,
        "cameras": store.attrs.get("cameras"), "image_size": list(store.image_shape),
        "state_dim": int(store.data["state"].shape[1]) if store.has_state else 0,
        "action_dim": int(store.data["action"].shape[1]) if store.has_action else 0, "copied": copied,
    }


def run(args) -> int:
    from dynamo.cli import print_json
    from dynamo.data.formats import import_dataset

    if args.out is None:
        if args.format != "zarr":
            raise DynamoError(f"import {args.format}: --out DATA is required")
        if args.cameras or args.action_key or args.state_key or args.image_size or args.fps or args.every != 1 \
                or args.revision:
            raise DynamoError("import zarr: --cameras / --action-key / --state-key / --image-size / --fps / --every "
                              "/ --revision need --out (a copy)")
        from dynamo.data.formats.zarr_dp import validate

        info = validate(args.src)
        print(f"{args.src}: opens as an episode store with no copy: {info['episodes']} episodes, {info['steps']} steps, "
              f"views {info['views']}, image {tuple(info['image_size'])}, state={info['state']}, action={info['action']}")
    else:
        from dynamo.outputs import check_output, mark

        state = check_output(args.out, verb="import", inputs=[args.src], overwrite=args.overwrite, whole=True)
        store = import_dataset(args.format, args.src, args.out, cameras=args.cameras, action_key=args.action_key,
                               state_key=args.state_key, image_size=args.image_size, fps=args.fps, every=args.every,
                               progress=not args.no_progress, revision=args.revision,
                               overwrite=args.overwrite or state == "empty")
        mark(args.out, "import", [p.name for p in Path(args.out).iterdir()])
        info = _summary(store)
        print(f"{store.path}: {info['episodes']} episodes, {info['steps']} steps, views {info['views']} "
              f"(cameras {info['cameras']}), image {tuple(info['image_size'])}, "
              f"state dim {info['state_dim']}, action dim {info['action_dim']}")
    if args.json:
        print_json(info)
    return 0
