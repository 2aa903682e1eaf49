"""Bad-input cases for tests/test_bad_input.py (issue 13), one module per area; each defines ``CASES``.

A case is ``Case(id, argv, setup=None, code=2, says=None)``:
- ``setup(w)`` builds what the case needs in its working folder ``w`` (a ``pathlib.Path``; the fixtures
  ``w/toy`` (a tiny toy store), ``w/run`` (a tiny pretrained encoder) and ``w/pol`` (a tiny kNN policy) are
  already there). Everything in ``w`` before the command is the user's and must be unchanged after it.
- ``argv``: the ``dynamo`` arguments; the string ``{w}`` in any argument is replaced by the working folder.
- ``code``: the exit status expected (2: an expected failure, a DynamoError or an argparse error).
- ``says``: a substring (case-insensitive) that the one error line must contain: the field, file or problem.
- ``after(w)``: optional extra check, run after the command (e.g. that nothing was written).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable


@dataclass
class Case:
    id: str
    argv: list
    setup: Callable | None = None
    code: int = 2
    says: str | None = None
    after: Callable | None = None
