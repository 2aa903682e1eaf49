"""Small shared helpers: atomic writes, JSON, file hashes, seeding, device/dtype choice, worker processes."""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import multiprocessing as mp
import os
import random
import shutil
import signal
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Callable

import numpy as np


NAME_MAX = 255   # bytes in one file name (Linux, macOS)


def sibling(path, prefix: str = "", suffix: str = "", reserve: int = 0) -> Path:
    """``path``'s sibling named ``prefix + name + suffix`` (a temporary, a partial store, a lock), with the name cut
    and 8 hex digits of its hash put in when the whole would pass the 255-byte limit of a file name, so that every
    legal name has its siblings. ``reserve``: bytes a caller appends afterwards (a pid)."""
    p = Path(path)
    name = p.name
    if len((prefix + name + suffix).encode()) + reserve <= NAME_MAX:
        return p.with_name(prefix + name + suffix)
    digest = hashlib.sha256(name.encode()).hexdigest()[:8]
    room = NAME_MAX - reserve - len((prefix + suffix).encode()) - 9
    cut = name.encode()[:max(room, 0)].decode(errors="ignore")
    return p.with_name(f"{prefix}{cut}~{digest}{suffix}")


def pid_alive(pid: int) -> bool:
    """Whether a process ``pid`` exists (one of another user counts as alive)."""
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, ValueError):
        return True
    return True


def temp_sibling(final, tag: str = ".tmp") -> Path:
    """The temporary of ``final`` for this process, ``.NAME.tmpPID`` (within the name limit); the temporaries of the
    same name left by processes that are gone (SIGKILL, power loss) are removed first."""
    stem = sibling(final, ".", tag, reserve=10)
    remove_stale(stem)
    return stem.with_name(f"{stem.name}{os.getpid()}")


def remove_stale(stem: Path) -> None:
    """Remove the siblings ``STEM<pid>`` of ``stem`` whose process is gone."""
    try:
        names = [n for n in os.listdir(stem.parent) if n.startswith(stem.name)]
    except OSError:
        return
    for n in names:
        pid = n[len(stem.name):]
        if not pid.isdigit() or int(pid) == os.getpid() or pid_alive(int(pid)):
            continue
        p = stem.parent / n
        with contextlib.suppress(OSError):
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p)
            else:
                p.unlink()


@contextlib.contextmanager
def atomic_path(final: str | os.PathLike):
    """Yield a temporary path beside ``final``; on success rename it over ``final`` (files or folders)."""
    final = Path(final)
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_sibling(final)
    try:
        yield tmp
        os.replace(tmp, final)
    except OSError as e:   # name the destination the user gave, not its temporary sibling
        if e.filename is not None and Path(e.filename) == tmp and e.errno is not None:
            raise type(e)(e.errno, e.strerror, str(final)) from None
        raise
    finally:
        if tmp.exists():
            if tmp.is_dir():
                shutil.rmtree(tmp)
            else:
                tmp.unlink()


def write_bytes(path, data: bytes) -> None:
    """Write ``data`` to ``path`` with Python's own file I/O. Every file the package writes goes through here (or
    through :func:`save_tensors`), so a full disk or a refused write is an OSError naming the path, for the command
    line's one-line error, and never a native library's exception or abort (safetensors, torch.jit)."""
    try:
        with open(path, "wb") as f:
            f.write(data)
    except OSError as e:
        if e.filename is None and e.errno is not None:      # write() / close() name no file
            raise OSError(e.errno, e.strerror or os.strerror(e.errno), str(path)) from None
        raise


def write_text(path, text: str) -> None:
    write_bytes(path, text.encode())


def save_tensors(path, tensors: dict, metadata: dict | None = None) -> None:
    """``tensors`` as a safetensors file at ``path`` (serialised in memory, written by :func:`write_bytes`)."""
    from safetensors.torch import save

    write_bytes(path, save(tensors, metadata=metadata))


def write_json(path, obj) -> None:
    with atomic_path(path) as tmp:
        write_text(tmp, json.dumps(obj, indent=2, default=_json_default))


def _json_default(o):
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def file_hash(path, n: int = 16) -> str:
    """The first ``n`` hex digits of a file's SHA-256, streamed in 1 MiB blocks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()[:n]


def seed_everything(seed: int) -> None:
    import torch

    random.seed(seed)
    np.random.seed(seed % (2**32))
    torch.manual_seed(seed)


@contextlib.contextmanager
def seeded_torch(seed: int):
    """Run the block with torch's CPU generator seeded with ``seed``, the caller's generator state restored after
    (a sampling policy's draws then depend on the episode alone); nothing when torch was never imported."""
    torch = sys.modules.get("torch")
    if torch is None:
        yield
        return
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(int(seed))
        yield


def default_device() -> str:
    import torch

    return "cuda" if torch.cuda.is_available() else "cpu"


def bf16_supported(device: str) -> bool:
    """bf16 autocast: on CUDA when the card supports it; on CPUs with AMX / AVX512-BF16 (fast there)."""
    import torch

    if str(device).startswith("cuda"):
        return torch.cuda.is_bf16_supported()
    try:
        flags = Path("/proc/cpuinfo").read_text()
    except OSError:
        return False
    return ("amx_bf16" in flags) or ("avx512_bf16" in flags)


def make_adamw(params, lr: float, betas=(0.9, 0.999), weight_decay: float = 0.0) -> "torch.optim.Optimizer":
    """AdamW with the fused kernel where this torch has it for the device (on 2 CPU cores the step of ResNet18 +
    the two transformers takes 15 ms fused against 63 ms unfused), else the default implementation."""
    import torch

    params = list(params)
    try:
        return torch.optim.AdamW(params, lr=lr, betas=betas, weight_decay=weight_decay, fused=True)
    except (RuntimeError, TypeError, ValueError):
        return torch.optim.AdamW(params, lr=lr, betas=betas, weight_decay=weight_decay)


# ---- worker processes (collect, rollout) ---------------------------------------------------------
@contextlib.contextmanager
def worker_pool(workers: int, initializer: Callable | None = None, initargs: tuple = ()):
    """A ProcessPoolExecutor of spawned workers that ignore Ctrl-C (the parent handles it). When the parent
    stops early (interrupt, error, or it has what it needs) the workers are terminated at once rather than
    left to finish their episode; when it dies, even by SIGKILL, they die with it (Linux: PR_SET_PDEATHSIG, which
    fires when the thread that started them ends: make the pool in the thread that lives as long as the work)."""
    pool = ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"), initializer=_worker_init,
                               initargs=(initializer, initargs, os.getpid()))
    try:
        yield pool
    except BaseException:
        for proc in list((getattr(pool, "_processes", None) or {}).values()):
            proc.terminate()
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    pool.shutdown(wait=True)


def _worker_init(initializer, initargs, parent: int | None = None):
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    die_with_parent(parent)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    if initializer is not None:
        initializer(*initargs)


def die_with_parent(parent: int | None = None) -> None:
    """Have the kernel SIGKILL this process when its parent dies (Linux prctl PR_SET_PDEATHSIG; elsewhere a
    no-op). ``parent``: the pid the parent had; if it is already gone (it died before this ran), exit now."""
    import sys

    if not sys.platform.startswith("linux"):
        return
    import ctypes

    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGKILL, 0, 0, 0)   # 1 = PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        return
    if parent is not None and os.getppid() != parent:
        os._exit(1)


# ---- training helpers shared by the pretraining loop and policy fitting ---------------------------------------
def lr_factor(step: int, total: int, warmup: int, schedule: str = "cosine", floor: float = 0.0) -> float:
    """The learning-rate multiplier at ``step`` of ``total``: linear warmup over ``warmup`` steps, then a cosine
    from 1 down to ``floor`` (``schedule="constant"``: always 1)."""
    if schedule == "constant":
        return 1.0
    if warmup > 0 and step < warmup:
        return (step + 1) / warmup
    progress = (step - warmup) / max(1, total - warmup)
    return floor + (1.0 - floor) * 0.5 * (1.0 + math.cos(math.pi * min(1.0, progress)))


def tensorboard_writer(log_dir):
    """A TensorBoard SummaryWriter for ``log_dir``, or None when ``log_dir`` is None or tensorboard is missing
    (the JSON logs are kept either way)."""
    if log_dir is None:
        return None
    try:
        from torch.utils.tensorboard import SummaryWriter
    except Exception:
        return None
    return SummaryWriter(str(log_dir))


def progress_bar(total: int, desc: str, enabled: bool = True, initial: int = 0, unit: str = "it", **kw):
    """The one tqdm bar style of every loop (on stderr, width follows the terminal)."""
    import sys

    from tqdm import tqdm

    return tqdm(total=total, initial=initial, desc=desc, unit=unit, disable=not enabled, dynamic_ncols=True,
                file=sys.stderr, **kw)
