"""Datasets on the Hugging Face Hub: ``dynamo import lerobot ORG/NAME`` reads the repo's snapshot folder.

A ``src`` that looks like a dataset repo id (``ORG/NAME``) and is not meant as a local path (:func:`is_local_path`:
it exists, starts with ``.``, ``/`` or ``~``, or ``ORG`` is a local folder) is fetched with
``huggingface_hub.snapshot_download(repo_id, repo_type="dataset", revision=...)``, which keeps it in the Hub's
cache (``HF_HUB_CACHE``, default ``~/.cache/huggingface/hub``), reuses what is cached there and honours
``HF_HUB_OFFLINE=1``. The store records the repo id and the commit it was read at (attrs ``hub_repo_id``,
``hub_revision``). Offline with nothing cached is one line that says how to pass a local folder instead; a missing
local path is one line too (``no such folder``), never a Hub request.
"""

from __future__ import annotations

import re
from pathlib import Path

from dynamo.errors import DynamoError

HUB_FORMATS = ("lerobot",)          # formats whose datasets live on the Hub as repos of files
REPO_ID = re.compile(r"^[A-Za-z0-9][\w.-]*/[A-Za-z0-9][\w.-]*$")


def is_local_path(src) -> bool:
    """Whether ``src`` is meant as a local path: it exists, starts with ``.``, ``/`` or ``~``, or its first component
    is a local folder (``data/pusht`` where ``data/`` exists: a mistyped path, not a Hub repo)."""
    s = str(src)
    return Path(s).exists() or s.startswith((".", "/", "~")) or Path(s.split("/", 1)[0]).is_dir()


def is_repo_id(src) -> bool:
    """Whether ``src`` names a Hub repo (``ORG/NAME``) rather than a local path (:func:`is_local_path` wins)."""
    s = str(src)
    return bool(REPO_ID.match(s)) and ".." not in s and not is_local_path(s)


def resolve_source(fmt: str, src, revision: str | None = None, progress: bool = True) -> tuple[str, dict]:
    """(the local folder or file to read, attrs to record): ``src`` itself, or a Hub repo's snapshot folder."""
    if fmt in HUB_FORMATS and is_repo_id(src):
        return hub_snapshot(str(src), revision, progress)
    if fmt in HUB_FORMATS and not Path(str(src)).exists():
        first = str(src).split("/", 1)[0]
        why = (f" ({first}/ is a local folder, so {src} is read as a path here, not as a Hub repo id)"
               if REPO_ID.match(str(src)) and Path(first).is_dir() else "")
        raise DynamoError(f"{src}: no such folder{why}")
    if revision is not None:
        what = f"{src} is a local path" if Path(str(src)).exists() else f"{src} is not a Hub repo id (ORG/NAME)"
        raise DynamoError(f"--revision {revision}: {what}; --revision picks a version of a {'/'.join(HUB_FORMATS)} "
                          "dataset on the Hub")
    return str(src), {}


def hub_snapshot(repo_id: str, revision: str | None = None, progress: bool = True) -> tuple[str, dict]:
    """The local snapshot folder of dataset repo ``repo_id`` at ``revision`` (default: main), downloaded into the
    Hub's cache where missing, and the attrs that record it."""
    try:
        from huggingface_hub import constants, errors, snapshot_download
        from huggingface_hub.utils import disable_progress_bars
    except ModuleNotFoundError:
        raise DynamoError(f"{repo_id}: reading a dataset from the Hugging Face Hub needs huggingface_hub: "
                          "pip install 'dynamo[formats]' (or pass a local folder)") from None
    if not progress:
        disable_progress_bars()
    at = f" at revision {revision!r}" if revision else ""
    local = (f"pass a local folder instead: download it where you are online (hf download {repo_id} --repo-type "
             f"dataset{' --revision ' + revision if revision else ''} --local-dir DIR) and run dynamo import lerobot DIR")
    try:
        path = snapshot_download(repo_id, repo_type="dataset", revision=revision)
    except errors.LocalEntryNotFoundError:      # offline (HF_HUB_OFFLINE=1 or no network) and not in the cache
        cache = constants.HF_HUB_CACHE
        raise DynamoError(f"{repo_id}{at}: no such local path, not in the Hugging Face cache ({cache}), and the Hub "
                          f"cannot be reached (HF_HUB_OFFLINE or no network); {local}") from None
    except errors.RevisionNotFoundError:
        raise DynamoError(f"{repo_id}: no revision {revision!r} on the Hub (a branch, tag or commit)") from None
    except (errors.RepositoryNotFoundError, errors.GatedRepoError) as e:
        why = "gated: accept its terms and log in (hf auth login)" if isinstance(e, errors.GatedRepoError) else \
            "neither a local path nor a dataset repo on the Hub (a private one needs hf auth login)"
        raise DynamoError(f"{repo_id}: {why}; or {local}") from None
    except (errors.HfHubHTTPError, OSError, ValueError) as e:
        raise DynamoError(f"{repo_id}{at}: the Hub download failed ({type(e).__name__}: "
                          f"{str(e).splitlines()[0][:160] if str(e) else ''}); {local}") from None
    return str(path), {"hub_repo_id": repo_id, "hub_revision": Path(path).name}
