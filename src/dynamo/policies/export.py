"""Export a trained policy (frozen encoder + head) as one TorchScript or ONNX file, for a robot loop without dynamo.

The exported module is stateless: it maps the last ``h = obs_horizon`` observations to the next action chunk,

    images (h, V, H, W, 3) uint8   [+ state (h, ds) float32]   ->   chunk (p, da) float32

where the images are the V cameras at the training size ``image_size`` (resize them as the importers do: PIL bilinear
with antialiasing, ``dynamo.data.images.resize_frame``) and ``state`` is given only when the policy uses
proprioception (``proprio_dims`` > 0). A policy trained with ``--encoder state`` takes ``state`` alone. Inside:

    f_i = concat_v encoder(images[i, v])  [ ++ state[i, :proprio_dims] ]        (h, D)
    chunk = unnormalize_a( head( normalize_f(f) ) )                            (p, da)

(for ``--encoder state``: f_i = state[i] [ ++ state[i, :proprio_dims] ]); the features are
``dynamo.data.features.feature_row``, the function the embedding cache and the deployed policy use, traced.
The caller keeps the history (repeat the first observation at episode start) and executes the first
``action_horizon`` actions of each chunk, as :class:`dynamo.policies.deploy.DeployedPolicy` does;
:func:`load_exported` gives exactly that loop (``reset()`` / ``act(images, state=None)``, the same
:class:`~dynamo.policies.deploy.ActionQueue`) around an exported file.
TorchScript files also carry ``encode(images (n, V, H, W, 3)[, state (n, ds)]) -> (n, D)`` and
``predict(feats (h, D)) -> (p, da)`` so a loop can encode each frame once.

Beside ``FILE`` a ``FILE.json`` records what the inputs mean (image size, cameras, horizons, action dim); TorchScript
files embed the same JSON as the extra file ``dynamo.json``. Exported in float32, on the CPU.

Deterministic heads are exported: kNN and MLP. (VQ-BeT samples codes and Diffusion Policy runs a scheduler loop;
neither traces to a fixed graph yet.) ONNX needs the optional extra ``dynamo[export]`` (onnx, onnxscript; onnxruntime
to run the file).
"""

from __future__ import annotations

import contextlib
import json
import warnings
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn

from dynamo.data.features import feature_row
from dynamo.errors import DynamoError
from dynamo.policies.deploy import ActionQueue, camera_views, load_policy
from dynamo.utils import atomic_path, write_json

FORMATS = ("torchscript", "onnx")
EXPORTABLE = ("knn", "mlp")
META_FILE = "dynamo.json"


class _Core(nn.Module):
    """Encoder + normalisers + head, as pure tensor functions (no dataclass config at run time)."""

    def __init__(self, encoder: nn.Module | None, head: nn.Module, proprio_dims: int):
        super().__init__()
        self.encoder = encoder
        self.head = head
        self.proprio_dims = int(proprio_dims)

    def encode(self, images: torch.Tensor | None, state: torch.Tensor | None = None) -> torch.Tensor:
        """images (n, V, H, W, 3) uint8 (None for ``--encoder state``) [, state (n, ds)] -> features (n, D)."""
        emb = None
        if self.encoder is not None:
            n = images.shape[0]
            x = images.permute(0, 1, 4, 2, 3).flatten(0, 1)                    # (n V, 3, H, W)
            emb = self.encoder(x).float().reshape(n, -1)                        # (n, V E)
        return feature_row(emb, state, self.proprio_dims)

    def predict(self, feats: torch.Tensor) -> torch.Tensor:
        """raw features (h, D) -> raw action chunk (p, da)."""
        h = self.head
        return h.action_norm.unnormalize(h.predict_chunk(h.obs_norm(feats[None]), None))[0]


class ImagePolicy(_Core):
    def forward(self, images):
        return self.predict(self.encode(images))


class ImageProprioPolicy(_Core):
    def forward(self, images, state):
        return self.predict(self.encode(images, state))


class StatePolicy(_Core):
    def forward(self, state):
        return self.predict(self.encode(None, state))


def build_module(policy_dir) -> tuple[nn.Module, dict, tuple, list[str]]:
    """(module, metadata, example inputs, input names) for a policy folder."""
    dep = load_policy(policy_dir, device="cpu")
    c = dep.model.config
    if dep.name not in EXPORTABLE:
        raise DynamoError(f"{policy_dir}: export supports {', '.join(EXPORTABLE)} policies, not {dep.name} "
                          "(its inference samples or loops; deploy it with dynamo.load_policy)")
    if c.goal_conditioned:
        raise DynamoError(f"{policy_dir}: export of goal-conditioned policies is not supported yet")
    head = dep.model.float().eval()
    enc = dep.encoder.float().eval() if dep.encoder is not None else None
    h, k = c.obs_horizon, dep.proprio_dims
    hw = tuple(dep.image_hw or (0, 0))
    V = dep.n_views
    if enc is None:
        ds = c.obs_dim - k                                   # the state; its first k dims are appended again
        mod, inputs = StatePolicy(None, head, k), ["state"]
        example = (torch.zeros(h, ds),)
    else:
        images = torch.zeros(h, V, hw[0], hw[1], 3, dtype=torch.uint8)
        if k:
            mod, inputs = ImageProprioPolicy(enc, head, k), ["images", "state"]
            example = (images, torch.zeros(h, k))
        else:
            mod, inputs = ImagePolicy(enc, head, 0), ["images"]
            example = (images,)
    meta = {
        "format_version": 1, "policy": dep.name, "inputs": inputs, "output": "chunk",
        "obs_horizon": h, "pred_horizon": c.pred_horizon, "action_horizon": c.action_horizon,
        "action_dim": c.action_dim, "obs_dim": c.obs_dim, "proprio_dims": k, "n_views": V,
        "image_size": list(hw) if enc is not None else None, "cameras": dep.cameras,
        "encoder": dep.meta.get("encoder"), "weights_hash": dep.meta.get("weights_hash"), "env": dep.env,
        "resize": "PIL bilinear, antialiased (dynamo.data.images.resize_frame), no crop",
        "shapes": {"images": "(h, V, H, W, 3) uint8", "state": "(h, ds) float32", "chunk": "(p, da) float32"},
    }
    return mod.eval().requires_grad_(False), meta, example, inputs


def export_policy(policy_dir, fmt: str, out) -> dict:
    """Write ``out`` (and ``out``.json) for the policy in ``policy_dir``; returns the metadata written."""
    if fmt not in FORMATS:
        raise DynamoError(f"--format {fmt!r}: choose one of {', '.join(FORMATS)}")
    mod, meta, example, inputs = build_module(policy_dir)
    meta["format"] = fmt
    out = Path(out)
    with torch.no_grad(), _quiet():
        if fmt == "torchscript":
            feats = mod.encode(None, *example) if inputs == ["state"] else mod.encode(*example)
            methods = {"forward": example, "predict": (feats,)}
            if inputs != ["state"]:
                methods["encode"] = example
            traced = torch.jit.trace_module(mod, methods, check_trace=False)
            with atomic_path(out) as tmp:
                torch.jit.save(traced, str(tmp), _extra_files={META_FILE: json.dumps(meta)})
        else:
            try:
                import onnx  # noqa: F401
                import onnxscript  # noqa: F401
            except ImportError:
                raise DynamoError("--format onnx needs the onnx and onnxscript packages: pip install 'dynamo[export]'") from None
            with atomic_path(out) as tmp:
                prog = torch.onnx.export(mod, example, input_names=inputs, output_names=["chunk"], dynamo=True,
                                         external_data=False, verbose=False)
                prog.save(str(tmp))
    write_json(out.with_name(out.name + ".json"), meta)
    return meta


@contextlib.contextmanager
def _quiet():
    """torch.jit's deprecation notices and the tracer's notes on the (fixed) batch of one are not the user's concern."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)
        warnings.simplefilter("ignore", torch.jit.TracerWarning)
        warnings.simplefilter("ignore", UserWarning)
        yield


# ---- running an exported file ---------------------------------------------------------------------------------
def read_meta(path) -> dict:
    side = Path(str(path) + ".json")
    if side.is_file():
        return json.loads(side.read_text())
    if str(path).endswith(".onnx"):
        raise DynamoError(f"{path}: no {side.name} beside it (written by dynamo export)")
    extra = {META_FILE: ""}
    try:
        with _quiet():
            torch.jit.load(str(path), map_location="cpu", _extra_files=extra)
    except Exception as e:
        raise DynamoError(f"{path}: not a TorchScript file ({type(e).__name__})") from None
    if not extra[META_FILE]:
        raise DynamoError(f"{path}: not a file written by dynamo export (no {META_FILE})")
    return json.loads(extra[META_FILE])


class ExportedRunner(ActionQueue):
    """``reset()`` / ``act(images, state=None)`` around an exported file: history + action queue, like DeployedPolicy."""

    def __init__(self, path):
        path = Path(path)
        if not path.is_file():
            raise DynamoError(f"{path}: no such exported policy")
        self.meta = read_meta(path)
        self.format = self.meta.get("format") or ("onnx" if path.suffix == ".onnx" else "torchscript")
        self.obs_horizon, self.action_horizon = int(self.meta["obs_horizon"]), int(self.meta["action_horizon"])
        self.inputs = list(self.meta["inputs"])
        if self.format == "onnx":
            try:
                import onnxruntime as ort
            except ImportError:
                raise DynamoError("running an ONNX policy needs onnxruntime: pip install onnxruntime") from None
            self.session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
        else:
            with _quiet():
                self.module = torch.jit.load(str(path), map_location="cpu").eval()
        self.reset()

    def _observation(self, images, state) -> tuple:
        m = self.meta
        if isinstance(images, dict) and state is None:
            state = images.get("state")
        obs = []
        if "images" in self.inputs:
            obs.append(camera_views(images, int(m["n_views"]), m.get("image_size"), m.get("cameras")))
        if "state" in self.inputs:
            if state is None:
                raise DynamoError("exported policy: this policy needs the state: act(images, state=...)")
            s = np.asarray(state, np.float32).reshape(-1)
            obs.append(s[: m["proprio_dims"]] if "images" in self.inputs else s)
        return tuple(obs)

    def chunk(self, history: list[tuple]) -> np.ndarray:
        """The action chunk (p, da) for a history of h observations (tuples in input order)."""
        stacked = [np.stack([o[i] for o in history]) for i in range(len(self.inputs))]
        if self.format == "onnx":
            out = self.session.run(["chunk"], dict(zip(self.inputs, stacked)))[0]
        else:
            with torch.no_grad():
                out = self.module(*[torch.from_numpy(np.ascontiguousarray(x)) for x in stacked]).numpy()
        return np.asarray(out, np.float32)

    def act(self, images=None, state=None) -> np.ndarray:
        """One observation -> one action (da,): TorchScript encodes each frame once and keeps features; ONNX (one
        graph) keeps the raw observations and encodes the history at each query."""
        o = self._observation(images, state)
        if self.format == "torchscript" and "images" in self.inputs:
            with torch.no_grad():
                o = self.module.encode(*[torch.from_numpy(np.ascontiguousarray(x))[None] for x in o])[0]   # (D,)
            return self.next_action(o, self._predict)
        return self.next_action(o, self.chunk)

    @torch.no_grad()
    def _predict(self, feats: list[torch.Tensor]) -> np.ndarray:
        """The chunk (p, da) for a history of h features (TorchScript's ``predict``)."""
        return self.module.predict(torch.stack(feats)).numpy()


def load_exported(path) -> ExportedRunner:
    return ExportedRunner(path)


@torch.no_grad()
def check_export(policy_dir, path, n: int = 16, seed: int = 0) -> float:
    """Largest |exported - Python| action-chunk difference over ``n`` random observation histories (float32 both)."""
    dep = load_policy(policy_dir, device="cpu")
    run = load_exported(path)
    m, rng = run.meta, np.random.default_rng(seed)
    k = int(m["proprio_dims"])
    images = "images" in run.inputs
    worst = 0.0
    for _ in range(n):
        hist = []
        for _ in range(run.obs_horizon):
            o = []
            if images:
                o.append(rng.integers(0, 256, (m["n_views"], *m["image_size"], 3), dtype=np.uint8))
            if "state" in run.inputs:
                o.append(rng.normal(size=(k if images else m["obs_dim"] - k,)).astype(np.float32))
            hist.append(tuple(o))
        got = run.chunk(hist)
        feats = []
        for o in hist:                                          # the Python modules, in float32 (no autocast)
            emb = dep.encoder.float()(torch.from_numpy(o[0]).permute(0, 3, 1, 2)).reshape(-1) if images else None
            feats.append(feature_row(emb, torch.from_numpy(o[-1]) if "state" in run.inputs else None, k))
        ref = dep.model.act_chunk(torch.stack(feats)[None])[0].numpy()
        worst = max(worst, float(np.abs(got - ref).max()))
    return worst
