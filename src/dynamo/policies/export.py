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
``predict(feats (h, D)) -> (p, da)`` so a loop can encode each frame once. A task-conditioned policy (BAKU) takes
one more input, ``task`` (1,) int64, the task's index in the metadata's ``task_names`` (the runner's ``set_task``
accepts a name or an instruction too), and one with temporal ensembling records ``ensemble_k``, which the runner
applies as the deployed policy does.

Beside ``FILE`` a ``FILE.json`` records what the inputs mean (image size, cameras, horizons, action dim); TorchScript
files embed the same JSON as the extra file ``dynamo.json``. Exported in float32, on the CPU.

Deterministic heads are exported: kNN, MLP and BAKU. (VQ-BeT samples codes and Diffusion Policy runs a scheduler loop;
neither traces to a fixed graph yet.) ONNX needs the optional extra ``dynamo[export]`` (onnx, onnxscript; onnxruntime
to run the file).
"""

from __future__ import annotations

import contextlib
import io
import json
import warnings
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn

from dynamo.data.features import feature_row
from dynamo.errors import DynamoError
from dynamo.policies.deploy import ActionQueue, camera_views, check_meta, check_state, load_policy
from dynamo.utils import atomic_path, write_bytes, write_json

FORMATS = ("torchscript", "onnx")
EXPORTABLE = ("knn", "mlp", "baku")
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

    def predict(self, feats: torch.Tensor, task: torch.Tensor | None = None) -> torch.Tensor:
        """raw features (h, D) [, task index (1,) int64] -> raw action chunk (p, da)."""
        h = self.head
        x = h.obs_norm(feats[None])
        out = h.predict_chunk(x, None) if task is None else h.predict_chunk(x, None, task)
        return h.action_norm.unnormalize(out)[0]


class ImagePolicy(_Core):
    def forward(self, images):
        return self.predict(self.encode(images))


class ImageProprioPolicy(_Core):
    def forward(self, images, state):
        return self.predict(self.encode(images, state))


class StatePolicy(_Core):
    def forward(self, state):
        return self.predict(self.encode(None, state))


class TaskImagePolicy(_Core):
    def forward(self, images, task):
        return self.predict(self.encode(images), task)


class TaskImageProprioPolicy(_Core):
    def forward(self, images, state, task):
        return self.predict(self.encode(images, state), task)


class TaskStatePolicy(_Core):
    def forward(self, state, task):
        return self.predict(self.encode(None, state), task)


# a task-conditioned head (baku) takes the task index as its last input
WITH_TASK = {ImagePolicy: TaskImagePolicy, ImageProprioPolicy: TaskImageProprioPolicy, StatePolicy: TaskStatePolicy}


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
    if head.task_conditioned:
        mod = WITH_TASK[type(mod)](mod.encoder, head, k)
        inputs, example = inputs + ["task"], example + (torch.zeros(1, dtype=torch.long),)
    meta = {
        "format_version": 1, "policy": dep.name, "inputs": inputs, "output": "chunk",
        "obs_horizon": h, "pred_horizon": c.pred_horizon, "action_horizon": c.action_horizon,
        "action_dim": c.action_dim, "obs_dim": c.obs_dim, "proprio_dims": k, "n_views": V,
        "image_size": list(hw) if enc is not None else None, "cameras": dep.cameras,
        "encoder": dep.meta.get("encoder"), "weights_hash": dep.meta.get("weights_hash"), "env": dep.env,
        "resize": "PIL bilinear, antialiased (dynamo.data.images.resize_frame), no crop",
        "shapes": {"images": "(h, V, H, W, 3) uint8", "state": "(h, ds) float32", "chunk": "(p, da) float32"},
    }
    if head.task_conditioned:
        meta["shapes"]["task"] = "(1,) int64: the index of the task in task_names"
        meta.update(task_names=dep.task_names, task_instructions=dep.task_instructions)
    if dep.ensemble_k is not None:
        meta.update(temporal_ensemble=True, ensemble_k=dep.ensemble_k)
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
            obs = example[:-1] if "task" in inputs else example      # the per-observation inputs
            feats = mod.encode(None, *obs) if inputs[:1] == ["state"] else mod.encode(*obs)
            methods = {"forward": example, "predict": (feats, *example[len(obs):])}
            if inputs[:1] != ["state"]:
                methods["encode"] = obs
            traced = torch.jit.trace_module(mod, methods, check_trace=False)
            buf = io.BytesIO()        # serialised in memory, written by Python: a full disk is an OSError here
            torch.jit.save(traced, buf, _extra_files={META_FILE: json.dumps(meta)})
            with atomic_path(out) as tmp:
                write_bytes(tmp, buf.getvalue())
        else:
            try:
                import onnx  # noqa: F401
                import onnxscript  # noqa: F401
            except ImportError:
                raise DynamoError("--format onnx needs the onnx and onnxscript packages: pip install 'dynamo[export]'") from None
            prog = torch.onnx.export(mod, example, input_names=inputs, output_names=["chunk"], dynamo=True,
                                     external_data=False, verbose=False)
            with atomic_path(out) as tmp:
                write_bytes(tmp, _onnx_bytes(prog, tmp))
    write_json(out.with_name(out.name + ".json"), meta)
    return meta


def _onnx_bytes(prog, scratch: Path) -> bytes:
    """The ONNX file's bytes (the model proto with its initializers; through ``prog.save`` into memory when this
    torch's program has no ``model_proto``)."""
    proto = getattr(prog, "model_proto", None)
    if proto is not None:
        return proto.SerializeToString()
    prog.save(str(scratch))
    data = scratch.read_bytes()
    scratch.unlink()
    return data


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
    """The metadata of an exported file (FILE.json beside it, or the copy inside a TorchScript file), checked."""
    side = Path(str(path) + ".json")
    if side.is_file():
        try:
            meta = json.loads(side.read_text())
        except (ValueError, UnicodeDecodeError) as e:
            raise DynamoError(f"{side}: corrupt policy metadata, not JSON ({str(e).splitlines()[0][:120]})") from None
        return check_meta(meta, side, required=EXPORT_META)
    return _embedded_meta(path)


EXPORT_META = ("obs_horizon", "action_horizon", "inputs")


def _embedded_meta(path) -> dict:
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
    try:
        meta = json.loads(extra[META_FILE])
    except (ValueError, UnicodeDecodeError):
        raise DynamoError(f"{path}: corrupt policy metadata ({META_FILE} inside it is not JSON)") from None
    return check_meta(meta, f"{path} ({META_FILE})", required=EXPORT_META)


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
        self.obs_inputs = [i for i in self.inputs if i != "task"]      # one per observation; the task once per query
        self.ensemble_k = float(self.meta["ensemble_k"]) if self.meta.get("temporal_ensemble") else None
        self.task = None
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
            k = int(m.get("proprio_dims") or 0)
            full = int(m.get("obs_dim") or 0) - k if "images" not in self.inputs else 0
            s = check_state(state, dims=full if full > 0 else None, at_least=k, where="exported policy")
            obs.append(s[:k] if "images" in self.inputs else s)
        return tuple(obs)

    def set_task(self, task) -> None:
        """A task-conditioned policy's task: its index, name or instruction (``task_names`` in the metadata)."""
        from dynamo.policies.tasks import resolve_task

        names = list(self.meta.get("task_names") or [])
        self.task = None if task is None else resolve_task(task, names, self.meta.get("task_instructions") or names)

    def _task(self) -> np.ndarray:
        if self.task is None:
            raise DynamoError("exported policy: this policy is task-conditioned: set_task(index, name or instruction) "
                              f"first; tasks: {self.meta.get('task_names')}")
        return np.array([self.task], np.int64)

    def chunk(self, history: list[tuple]) -> np.ndarray:
        """The action chunk (p, da) for a history of h observations (tuples in input order)."""
        stacked = [np.stack([o[i] for o in history]) for i in range(len(self.obs_inputs))]
        if "task" in self.inputs:
            stacked.append(self._task())
        if self.format == "onnx":
            out = self.session.run(["chunk"], dict(zip(self.inputs, stacked)))[0]
        else:
            with torch.no_grad():
                out = self.module(*[torch.from_numpy(np.ascontiguousarray(x)) for x in stacked]).numpy()
        return np.asarray(out, np.float32)

    def act(self, images=None, state=None, task=None) -> np.ndarray:
        """One observation -> one action (da,): TorchScript encodes each frame once and keeps features; ONNX (one
        graph) keeps the raw observations and encodes the history at each query."""
        if task is not None:
            self.set_task(task)
        o = self._observation(images, state)
        if self.format == "torchscript" and "images" in self.inputs:
            with torch.no_grad():
                o = self.module.encode(*[torch.from_numpy(np.ascontiguousarray(x))[None] for x in o])[0]   # (D,)
            return self.next_action(o, self._predict)
        return self.next_action(o, self.chunk)

    @torch.no_grad()
    def _predict(self, feats: list[torch.Tensor]) -> np.ndarray:
        """The chunk (p, da) for a history of h features (TorchScript's ``predict``)."""
        if "task" in self.inputs:
            return self.module.predict(torch.stack(feats), torch.from_numpy(self._task())).numpy()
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
    task = None
    if "task" in run.inputs:
        run.set_task(0)
        task = torch.tensor([0])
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
        ref = dep.model.act_chunk(torch.stack(feats)[None], None, task)[0].numpy()
        worst = max(worst, float(np.abs(got - ref).max()))
    return worst
