"""Cached, resumable stages: a Stage is done when its output exists, so a rerun skips it.

The :class:`Runner` runs stages in order, skips the finished ones, logs every stage (run, cached or failed) to
``OUT/stages.jsonl`` with its duration, and estimates the time left from those durations (this run's, then those
of other reports given with ``--timings-from``). A stage that fails is marked, its traceback goes to
``OUT/errors.log``, and the stages that need it are skipped; the others go on.
"""

from __future__ import annotations

import hashlib
import json
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from dynamo.errors import DynamoError


@dataclass(eq=False)
class Stage:
    kind: str                        # collect | pretrain | probe | policy | eval
    name: str                        # what the progress line says
    done: Path                       # exists <=> the stage has finished
    fn: Callable[[], None]
    group: str = ""                  # the method: stages of one kind and group take about as long
    deps: list = field(default_factory=list)
    units: float | None = None       # its size (images, episodes, steps): estimates scale seconds per unit
    error: str | None = None
    ran: bool = False

    def finished(self) -> bool:
        return self.done.exists()


def _short_hash(obj) -> str:
    """8 hex digits of the settings that make an output: part of its name, so changed settings make a new one."""
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:8]


def _fmt_time(s: float) -> str:
    return f"{s:.0f} s" if s < 90 else (f"{s / 60:.0f} min" if s < 5400 else f"{s / 3600:.1f} h")


def failure(e: BaseException) -> str:
    """A cell's status for an unexpected exception: its type and the first line of its message."""
    return f"failed: {type(e).__name__}: {str(e).splitlines()[0][:200] if str(e) else ''}"


def _read_log(path: Path) -> list:
    out = []
    if path.is_file():
        for line in path.read_text().splitlines():
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:
                pass  # a line cut by a kill
    return out


_RECORD = {"kind": str, "status": str, "seconds": (int, float)}


def _is_record(h) -> bool:
    return isinstance(h, dict) and all(isinstance(h.get(k), t) and not isinstance(h.get(k), bool)
                                       for k, t in _RECORD.items())


def _borrowed_log(p) -> list:
    """The stage records of another report (``--timings-from REPORT`` or REPORT/stages.jsonl); a path that is
    missing, or holds no stage record of dynamo reproduce, is a DynamoError naming it."""
    path = Path(p) / "stages.jsonl" if Path(p).is_dir() else Path(p)
    if not path.is_file():
        raise DynamoError(f"--timings-from {p}: no such report or stages.jsonl ({path} is missing)")
    try:
        recs = _read_log(path)
    except (OSError, UnicodeDecodeError) as e:
        raise DynamoError(f"--timings-from {p}: cannot be read ({getattr(e, 'strerror', None) or e})") from None
    good = [h for h in recs if _is_record(h)]
    if not good:
        raise DynamoError(f"--timings-from {p}: {path} holds no stage timings of dynamo reproduce (lines with "
                          "kind, status and seconds)")
    return good


def _seconds(st: Stage, runs: list) -> float | None:
    """The median seconds per unit of the finished runs of ``st``'s kind and method (else of its kind) times its
    units, or their median seconds when its units are unknown; None when no run of its kind is timed."""
    for same in ([h for h in runs if h["kind"] == st.kind and h.get("group") == st.group],
                 [h for h in runs if h["kind"] == st.kind]):
        per = [h["seconds"] / h["units"] for h in same if h.get("units")]
        if st.units and per:
            return float(np.median(per)) * st.units
        if same and not st.units:
            return float(np.median([h["seconds"] for h in same]))
    return None


class Runner:
    """Runs stages in order, skipping finished ones; logs each to stages.jsonl; estimates the time left."""

    def __init__(self, out: Path, say=print, timings_from=()):
        self.out, self.say = out, say
        self.log_path = out / "stages.jsonl"
        self.history = [h for h in _read_log(self.log_path) if _is_record(h)]
        self.borrowed = [h for p in timings_from for h in _borrowed_log(p)]
        self.stages: dict[str, Stage] = {}
        self.counts = {"ran": 0, "cached": 0, "failed": 0}

    def add(self, stage: Stage) -> Stage:
        return self.stages.setdefault(str(stage.done), stage)     # cells share their pretraining / probe stages

    def _record(self, st: Stage, seconds: float, status: str):
        rec = {"kind": st.kind, "group": st.group, "name": st.name, "output": str(st.done.relative_to(self.out)),
               "units": st.units, "status": status, "seconds": round(seconds, 2), "time": time.strftime("%Y-%m-%dT%H:%M:%S")}
        self.history.append(rec)
        self.counts[status] = self.counts.get(status, 0) + 1
        with open(self.log_path, "a") as f:
            f.write(json.dumps(rec) + "\n")

    def estimate(self, pending: list[Stage]) -> tuple[float, int]:
        """(seconds for the pending stages whose kind has a timing, number of pending stages without one).

        Each stage's time is :func:`_seconds`, from this run's own timings first, then those borrowed with
        --timings-from.
        """
        own = [h for h in self.history if h["status"] == "ran"]
        borrowed = [h for h in self.borrowed if h["status"] == "ran"]
        total, unknown = 0.0, 0
        for st in pending:
            t = _seconds(st, own)
            t = _seconds(st, borrowed) if t is None else t
            if t is None:
                unknown += 1
            else:
                total += t
        return total, unknown

    def plan_summary(self) -> dict:
        """What a run would do: every stage with its state, and the estimate (nothing is run)."""
        order = list(self.stages.values())
        pending = [s for s in order if not s.finished()]
        secs, unknown = self.estimate(pending)
        lines = [f"{'done ' if s.finished() else 'to do'}  {s.kind:8s} {s.name}" for s in order]
        lines.append(f"{len(order) - len(pending)} of {len(order)} stages finished; the rest: ~{_fmt_time(secs)}"
                     + (f" (+{unknown} stage(s) of a kind not timed yet)" if unknown else ""))
        counts = {}
        for s in pending:
            counts[s.kind] = counts.get(s.kind, 0) + 1
        return {"table_text": "\n".join(lines), "failed": 0, "stages": len(order), "pending": counts,
                "estimate_s": round(secs), "untimed_stages": unknown}

    def run(self) -> None:
        order = list(self.stages.values())
        for i, st in enumerate(order):
            if st.finished():
                self._record(st, 0.0, "cached")
                continue
            bad = next((d for d in st.deps if d.error), None)
            if bad is not None:
                st.error = bad.error
                continue
            pending = [s for s in order[i:] if not s.finished() and not any(d.error for d in s.deps)]
            secs, unknown = self.estimate(pending)
            left = f"~{_fmt_time(secs)} left" + (f" (+{unknown} stage(s) not timed yet)" if unknown else "")
            self.say(f"[reproduce {time.strftime('%H:%M:%S')}] stage {i + 1}/{len(order)}: {st.name} | {left}")
            self._run_one(st)

    def _run_one(self, st: Stage) -> None:
        """Run one stage; an error marks it (and, through its deps, the stages after it) instead of stopping."""
        t0 = time.time()
        try:
            st.fn()
        except DynamoError as e:
            st.error = f"failed: {e}"
        except (KeyboardInterrupt, SystemExit):
            raise
        except Exception as e:  # a bug in one cell must not lose the others: logged, marked, next cell
            st.error = failure(e)
            with open(self.out / "errors.log", "a") as f:
                f.write(f"--- {time.strftime('%Y-%m-%dT%H:%M:%S')} {st.name}\n{traceback.format_exc()}\n")
        if st.error:
            self.say(f"[reproduce] {st.name}: {st.error}")
            self._record(st, time.time() - t0, "failed")
        else:
            st.ran = True
            self._record(st, time.time() - t0, "ran")
