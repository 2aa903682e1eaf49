"""Pictures of the long jobs, so that a run can be judged at a glance (the style of :mod:`dynamo.eval.report`).

    write_curves(run)                  RUN/curves.png: each loss term, embed_dir_std, z_std and lr against step,
                                       from the whole of RUN/log.jsonl (the steps before a resume included)
    probe_png(results)                 R^2 of each state dimension (and kNN error / random), one bar per encoder
    write_probe_plot(path, r, ...)     ``dynamo probe --plot``: the encoder's bars beside a random init's
    success_png(policy, world)         rollout success of each encoder's policy
    frame_strip_png(frames, title)     a few evenly spaced frames of one rollout, the last one included
    html_report(title, sections)       one self-contained HTML page, every picture embedded (base64 PNG)
    stack_png(pngs)                    the same pictures stacked into one PNG

Every picture is drawn with the Agg backend (no display, pyplot's global state untouched) and carries a PNG text
chunk ``dynamo`` naming what it is; an HTML report carries ``<meta name="generator" content="dynamo ...">``.
Ownership is per verb: :func:`write_picture` replaces only a file marked with the same name (:func:`is_own_picture`;
pretrain's :data:`CURVES_TAG`, probe's :data:`PROBE_TAG`, the quickstart's :data:`REPORT_TAG`): any other file of
that path, another verb's picture included, is refused, never overwritten, and every write is atomic (a temporary
sibling, then a rename).
"""

from __future__ import annotations

import base64
import html
import io
import json
import math
import re
from pathlib import Path

import numpy as np

from dynamo.errors import DynamoError
from dynamo.utils import atomic_path, write_bytes

CURVES = "curves.png"
KEY = "dynamo"                                   # the PNG text chunk that marks a picture as dynamo's
HTML_MARK = '<meta name="generator" content="dynamo'
CURVES_TAG, PROBE_TAG, REPORT_TAG = "pretrain curves", "probe", "report"   # the mark's value: whose picture it is
# log.jsonl fields that are not loss terms, and the panels they get
NOT_LOSSES = ("step", "lr", "grad_norm", "frames_per_s", "embed_std", "embed_dir_std", "z_std")


# ---- files: own pictures only, atomically ---------------------------------------------------------------------
def picture_tag(path) -> str | None:
    """What the picture at ``path`` says it is: the value of a PNG's ``dynamo`` text chunk, or ``...`` of an HTML
    report's ``<meta name="generator" content="dynamo ...">``; None for any other file (or none)."""
    p = Path(path)
    try:
        with open(p, "rb") as f:
            head = f.read(4096)
    except OSError:
        return None
    if head.startswith(b"\x89PNG"):
        from PIL import Image

        try:
            with Image.open(p) as im:
                tag = getattr(im, "text", {}).get(KEY)
        except Exception:   # a broken PNG: not provably ours
            return None
        return tag if isinstance(tag, str) else None
    m = re.search(re.escape(HTML_MARK).encode() + rb' ([^"]*)">', head)
    return m.group(1).decode("utf-8", "replace") if m else None


def is_own_picture(path, what: str) -> bool:
    """Whether ``path`` is a picture dynamo wrote as ``what`` (:data:`CURVES_TAG`, :data:`PROBE_TAG`,
    :data:`REPORT_TAG`): another verb's picture is not its own."""
    return picture_tag(path) == what


def check_picture(path, what: str) -> None:
    """Refuse (one line) a picture path that holds a folder or a file that is not dynamo's ``what`` picture, before
    any work."""
    p = Path(path)
    if p.is_dir():
        raise DynamoError(f"{p} is a folder; dynamo writes a picture there, move the folder away")
    if (p.exists() or p.is_symlink()) and not is_own_picture(p, what):
        tag = picture_tag(p)
        whose = f"is dynamo's {tag} picture, not a {what} one" if tag else "was not written by dynamo"
        raise DynamoError(f"{p} {whose}; it is not replaced, move it away or choose another path")


def write_picture(path, data: bytes, what: str) -> Path:
    """Write ``data`` (PNG or HTML bytes) to ``path`` atomically, replacing only dynamo's ``what`` picture."""
    check_picture(path, what)
    with atomic_path(path) as tmp:
        write_bytes(tmp, data)
    return Path(path)


def discard_picture(path, what: str) -> None:
    """Remove ``path`` when it is dynamo's ``what`` picture (a run started afresh: its old picture would mislead)."""
    p = Path(path)
    if p.is_file() and not p.is_symlink() and is_own_picture(p, what):
        p.unlink()


def new_figure(w: float, h: float, dpi: int = 110):
    """A matplotlib Figure of ``w`` x ``h`` inches on the Agg canvas."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w, h), dpi=dpi)
    FigureCanvasAgg(fig)          # the Agg backend, without touching pyplot's global state
    return fig


def figure_png(fig, what: str) -> bytes:
    """The figure as PNG bytes, marked with the text chunk ``dynamo: what``."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", metadata={KEY: what, "Software": "dynamo"})
    return buf.getvalue()


# ---- pretraining curves -------------------------------------------------------------------------------------
def read_log(path) -> list[dict]:
    """The records of a run's log.jsonl, one per step in step order; a step logged twice (a run killed after its
    last checkpoint, then resumed) keeps its latest record; a torn last line is skipped."""
    by_step = {}
    try:
        lines = Path(path).read_text().splitlines()
    except FileNotFoundError:
        return []
    for line in lines:
        try:
            r = json.loads(line)
        except ValueError:
            continue
        if isinstance(r, dict) and isinstance(r.get("step"), (int, float)):
            by_step[int(r["step"])] = r
    return [by_step[s] for s in sorted(by_step)]


def _series(records: list[dict], key: str):
    pts = [(r["step"], r[key]) for r in records if isinstance(r.get(key), (int, float)) and math.isfinite(r[key])]
    return (np.array([p[0] for p in pts]), np.array([p[1] for p in pts])) if pts else None


def curves_png(records: list[dict], title: str = "") -> bytes:
    """Panels against step: the loss terms (log scale when all positive), embed_dir_std (and embed_std), z_std, lr."""
    losses = sorted({k for r in records for k in r if k not in NOT_LOSSES}, key=lambda k: (k != "loss", k))
    panels = [("loss terms", losses), ("embedding spread", ["embed_dir_std", "embed_std"]),
              ("transition latent z std", ["z_std"]), ("learning rate", ["lr"])]
    panels = [(t, [k for k in keys if _series(records, k) is not None]) for t, keys in panels]
    panels = [(t, keys) for t, keys in panels if keys]
    if not panels:
        raise DynamoError("the run's log.jsonl holds no scalars to draw")
    fig = new_figure(3.4 * len(panels), 3.0)
    for i, (name, keys) in enumerate(panels):
        ax = fig.add_subplot(1, len(panels), i + 1)
        positive = True
        for j, k in enumerate(keys):
            x, y = _series(records, k)
            ax.plot(x, y, color=f"C{j % 10}", lw=1.2, marker="." if len(x) < 30 else None, label=k)
            positive &= bool((y > 0).all())
        if name == "loss terms" and positive:
            ax.set_yscale("log")
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("step", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    span = f"steps {records[0]['step']}-{records[-1]['step']}, {len(records)} logged"
    fig.suptitle(f"{title}  ({span})" if title else span, fontsize=9)
    fig.subplots_adjust(left=0.06, right=0.985, bottom=0.16, top=0.82, wspace=0.3)   # not tight_layout: 1 s less
    return figure_png(fig, CURVES_TAG)


def write_curves(run) -> Path | None:
    """Draw RUN/curves.png from the whole of RUN/log.jsonl (None, nothing written, when it has no records)."""
    run = Path(run)
    records = read_log(run / "log.jsonl")
    if not records:
        return None
    title = run.name
    try:
        cfg = json.loads((run / "config.json").read_text()).get("config", {})
        title = f"{run.name}: {cfg.get('method', '?')} ({cfg.get('arch', '?')}, preset {cfg.get('preset', '?')})"
    except (OSError, ValueError, AttributeError):
        pass
    return write_picture(run / CURVES, curves_png(records, title), CURVES_TAG)


# ---- probes, success, frames --------------------------------------------------------------------------------
def probe_png(results: dict[str, dict], title: str = "") -> bytes:
    """Grouped bars per state dimension, one bar per encoder (``results``: name -> a probe result): held-out
    linear R^2 (higher is better) and kNN state error / that of random frames (lower is better)."""
    first = next(iter(results.values()))
    n = len(first["linear_r2"])
    names = first.get("state_names") or [f"s{i}" for i in range(n)]
    width = 0.8 / max(1, len(results))
    fig = new_figure(max(6.0, 0.55 * n * len(results) + 2.0), 3.6)
    panels = (("linear probe R² (held out, higher is better)", lambda r: r["linear_r2"]),
              ("kNN state error / random frames (lower is better)",
               lambda r: np.asarray(r["knn_error"]) / np.maximum(np.asarray(r["knn_error_random"]), 1e-12)))
    for p, (label, value) in enumerate(panels):
        ax = fig.add_subplot(1, 2, p + 1)
        for i, (enc, r) in enumerate(results.items()):
            v = np.asarray(value(r), dtype=float)
            mean = f" (mean {r['linear_r2_mean']:.2f})" if p == 0 else ""
            ax.bar(np.arange(n) + (i - (len(results) - 1) / 2) * width, v, width * 0.9, color=f"C{i % 10}",
                   label=enc + mean)
        ax.axhline(1.0 if p else 0.0, color="0.4", lw=0.8, ls="--")
        ax.set_xticks(np.arange(n))
        ax.set_xticklabels(names, rotation=45, ha="right", fontsize=7)
        ax.set_title(label, fontsize=9)
        ax.tick_params(labelsize=7)
        if p == 0:                       # R^2 has no floor: below -1 the bars are cut (the title says so)
            low = min(float(np.min(r["linear_r2"])) for r in results.values())
            ax.set_ylim(max(-1.0, min(0.0, low - 0.05)), 1.0)
            if low < -1.0:
                ax.set_title(label + "; cut at -1", fontsize=9)
        ax.legend(fontsize=7, loc="best")
    if title:
        fig.suptitle(title, fontsize=9)
    fig.subplots_adjust(left=0.06, right=0.985, bottom=0.22, top=0.86 if title else 0.92, wspace=0.15)
    return figure_png(fig, PROBE_TAG)


def write_probe_plot(path, result: dict, encoder: str, data, k: int = 20, val_fraction: float = 0.1, seed: int = 0,
                     device=None) -> dict | None:
    """Draw ``result`` (the probe of ``encoder`` on ``data``) beside the probe of a random init of its architecture
    on the same data and split, computed here, into ``path``; returns that baseline (None: ``encoder`` is a random
    init itself, or one of an architecture its loader does not name (one line says so), drawn alone)."""
    from dynamo.eval.probes import probe_random_init, random_init_arch

    arch = random_init_arch(encoder)
    base = None
    if arch is not None:
        base = probe_random_init(data, arch[0], arch[1], k=k, val_fraction=val_fraction, seed=seed, device=device)
    elif not (str(encoder) == "random" or str(encoder).startswith("random:")):
        print(f"no random init of {encoder}'s architecture is known: its bars are drawn alone")
    results = {Path(str(encoder)).name or str(encoder): result, **({base["encoder"]: base} if base else {})}
    write_picture(path, probe_png(results, f"probes on {Path(str(data)).name} (held-out episodes)"), PROBE_TAG)
    return base


def success_png(policy: dict[str, dict], world: str) -> bytes:
    """One bar per encoder: the success rate of its policy over the same seeded rollouts (n of N written on it)."""
    fig = new_figure(max(3.5, 1.3 * len(policy) + 1.5), 3.2)
    ax = fig.add_subplot(1, 1, 1)
    for i, (enc, r) in enumerate(policy.items()):
        rate, n = float(r["success_rate"]), int(r["episodes"])
        ax.bar(i, rate, 0.7, color=f"C{i % 10}")
        ax.text(i, rate + 0.02, f"{rate:.2f} ({round(rate * n)}/{n})", ha="center", va="bottom", fontsize=8)
    ax.set_xticks(range(len(policy)))
    ax.set_xticklabels([f"{enc} embeddings" for enc in policy], fontsize=8)
    ax.set_ylim(0.0, 1.1)
    ax.set_ylabel("success rate", fontsize=8)
    ax.set_title(f"MLP policy rollouts on {world}", fontsize=9)
    ax.tick_params(labelsize=7)
    fig.subplots_adjust(left=0.16, right=0.97, bottom=0.12, top=0.9)
    return figure_png(fig, "success")


def frame_strip_png(frames: np.ndarray, title: str = "", n: int = 8) -> bytes:
    """``n`` evenly spaced frames of a rollout ((T, V, H, W, 3) or (T, H, W, 3) uint8, views side by side), the
    first and the last among them, each titled with its step."""
    from dynamo.eval.video import tile_views

    frames = tile_views(np.asarray(frames))
    idx = np.unique(np.linspace(0, len(frames) - 1, min(n, len(frames))).round().astype(int))
    h, w = frames.shape[1:3]
    fig = new_figure(1.4 * len(idx) * w / h + 0.2, 1.75)
    for j, t in enumerate(idx):
        ax = fig.add_subplot(1, len(idx), j + 1)
        ax.imshow(frames[t], interpolation="nearest")
        ax.set_title(f"t={t}", fontsize=7)
        ax.axis("off")
    if title:
        fig.suptitle(title, fontsize=8)
    fig.subplots_adjust(left=0.01, right=0.99, bottom=0.02, top=0.72 if title else 0.85, wspace=0.05)
    return figure_png(fig, "frames")


# ---- one page ----------------------------------------------------------------------------------------------
def html_report(title: str, sections: list[tuple[str, bytes, str]], text: str = "") -> bytes:
    """A self-contained HTML page: ``text`` (the tables, preformatted), then per section (heading, PNG bytes,
    caption) its picture embedded as base64."""
    parts = ["<!DOCTYPE html>", f'{HTML_MARK} {REPORT_TAG}">', '<meta charset="utf-8">',
             f"<title>{html.escape(title)}</title>",
             "<style>body{font-family:sans-serif;max-width:1400px;margin:1em auto;padding:0 1em}"
             "img{max-width:100%;border:1px solid #ddd}p{color:#444;font-size:0.9em}</style>",
             f"<h1>{html.escape(title)}</h1>"] + ([f"<pre>{html.escape(text)}</pre>"] if text else [])
    for heading, png, caption in sections:
        data = base64.b64encode(png).decode()
        parts += [f"<h2>{html.escape(heading)}</h2>", f'<img alt="{html.escape(heading)}" '
                  f'src="data:image/png;base64,{data}">', f"<p>{html.escape(caption)}</p>"]
    return ("\n".join(parts) + "\n").encode()


def stack_png(pngs: list[bytes], what: str = REPORT_TAG) -> bytes:
    """The PNGs stacked top to bottom on white, each centred, as one PNG marked ``dynamo: what``."""
    from PIL import Image, PngImagePlugin

    ims = [Image.open(io.BytesIO(p)).convert("RGB") for p in pngs]
    width = max(im.width for im in ims)
    out = Image.new("RGB", (width, sum(im.height for im in ims) + 10 * (len(ims) - 1)), "white")
    y = 0
    for im in ims:
        out.paste(im, ((width - im.width) // 2, y))
        y += im.height + 10
    info = PngImagePlugin.PngInfo()
    info.add_text(KEY, what)
    buf = io.BytesIO()
    out.save(buf, format="PNG", pnginfo=info)
    return buf.getvalue()
