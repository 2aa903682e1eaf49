"""Tasks of a multi-task store and of a task-conditioned policy: the task table, lookup, instruction embeddings.

A store's task table (:func:`store_tasks`) is ``meta/episode_tasks`` (each episode's index) with the attrs
``task_names`` / ``task_instructions``; a task-conditioned policy records the names and instructions in its
policy.json (``task_names`` / ``task_instructions``), and :func:`resolve_task` turns what a caller hands it (the
index, the name, or the instruction, case and spacing ignored) into that index. Anything else is a DynamoError.

:func:`encode_instructions` embeds instruction strings with a sentence encoder the user has on disk, through the
``sentence-transformers`` package (the optional extra ``dynamo[tasks]``); it runs at training time only, the policy
keeps the embeddings of its tasks as a buffer.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dynamo.errors import DynamoError


def store_tasks(store) -> tuple[np.ndarray, list[str], list[str]] | None:
    """(episode task indices (E,), task names, instructions) of a store, or None for a store without tasks."""
    tasks = store.episode_tasks()
    if tasks is None:
        return None
    names = [str(n) for n in (store.attrs.get("task_names") or [])]
    instr = [str(n) for n in (store.attrs.get("task_instructions") or names)]
    n = int(tasks.max()) + 1 if len(tasks) else 0
    if len(names) < n or len(instr) != len(names) or (len(tasks) and tasks.min() < 0):
        raise DynamoError(f"{store.path}: meta/episode_tasks indexes {n} tasks but attrs task_names has {len(names)} "
                          f"and task_instructions {len(instr)}")
    return tasks, names, instr


def _norm(s: str) -> str:
    return " ".join(str(s).lower().replace("_", " ").split()).rstrip(".")


def resolve_task(task, names: list[str], instructions: list[str] | None = None) -> int:
    """A task given as its index, name or instruction -> its index into ``names``; unknown -> DynamoError."""
    instructions = list(instructions or names)
    n = len(names)
    if isinstance(task, (int, np.integer)) and not isinstance(task, bool):
        if 0 <= int(task) < n:
            return int(task)
    elif isinstance(task, str):
        for table in (names, instructions):
            if task in table:
                return table.index(task)
        want = _norm(task)
        for table in (names, instructions):
            hits = [i for i, t in enumerate(table) if _norm(t) == want]
            if hits:
                return hits[0]
    shown = "; ".join(f"{i}: {t}" for i, t in enumerate(names[:12])) + (" ..." if n > 12 else "")
    raise DynamoError(f"policy: unknown task {task!r}; this policy was trained on {n} task(s) (an index 0-{n - 1}, a "
                      f"name or an instruction): {shown}")


def encode_instructions(path, instructions: list[str]) -> np.ndarray:
    """(n, d) float32 sentence embeddings of ``instructions`` by the sentence-transformers model folder ``path``."""
    p = Path(str(path)).expanduser()
    if not p.is_dir():
        raise DynamoError(f"baku setting task_encoder={str(path)!r} is not a folder; it takes the local folder of a "
                          "sentence-transformers model (no hub downloads)")
    try:
        from sentence_transformers import SentenceTransformer
    except ImportError:
        raise DynamoError("baku setting task_encoder needs the sentence-transformers package: "
                          "pip install 'dynamo[tasks]'") from None
    from dynamo.settings import one_line

    try:
        from transformers.utils import logging as hf_logging

        hf_logging.disable_progress_bar()          # no "Loading weights" bar in train-policy's output
    except Exception:
        pass
    try:
        model = SentenceTransformer(str(p), device="cpu", local_files_only=True)
        z = model.encode(list(instructions), convert_to_numpy=True, show_progress_bar=False)
    except Exception as e:
        raise DynamoError(f"baku setting task_encoder={str(path)!r}: cannot embed the instructions with it "
                          f"({one_line(e)})") from None
    z = np.asarray(z, dtype=np.float32).reshape(len(instructions), -1)
    if not np.isfinite(z).all():
        raise DynamoError(f"baku setting task_encoder={str(path)!r}: the instruction embeddings hold NaN or inf")
    return z
