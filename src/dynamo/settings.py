"""One validator for every setting: pretraining (``PretrainConfig``), policies (``PolicyConfig`` and its
subclasses), the method options of the baselines (``method_kwargs``), the budgets of ``dynamo reproduce``
(``--set``), and every verb's numeric flags and ``--device`` (:func:`check_flags`, run by the CLI before a verb).

A setting is checked against

- its **type**, read from the dataclass field's annotation (``int``, ``float``, ``bool``, ``str``, ``tuple``,
  ``dict``, ``X | None``), or from a table of names and types (``dynamo.experiments.tables.BUDGET_KINDS``; a flag's type
  is argparse's);
- its **rule**, from the class's ``RULES`` dict (merged along the class hierarchy): a range (``"> 0"``,
  ``">= 1"``, ``"[0, 1)"``), a set of allowed values (a tuple, or a function returning one), or a ``Rule``
  holding either and, for tuples, a length;
- the **known names**: a key that is no field is an error (with the closest known name).

Each failure raises one ``DynamoError`` whose one line names the field, the bad value and what is allowed, e.g.
``pretrain setting lr="abc" is not a number; lr takes a number > 0``. Values come back lightly normalised: an
integral float for an int field becomes an int (``1e3`` -> 1000), a list for a tuple field a tuple; nothing else
changes (an int stays an int in a float field, so the settings' hashes stay those of earlier runs).
"""

from __future__ import annotations

import dataclasses
import difflib
import json
import math
import types
import typing
from dataclasses import dataclass
from typing import Any, Callable

from dynamo.errors import DynamoError


@dataclass(frozen=True)
class Rule:
    """What a setting allows beyond its type: a range, a set of choices, and (tuples) a length."""

    range: str | None = None                 # "> 0", ">= 1", "<= 1", "[0, 1)", "(0, 1]", ...
    choices: tuple | Callable | None = None  # allowed values, or a function returning them (looked up lazily)
    length: int | None = None                # tuples: the number of elements (the range applies to each)


def as_rule(spec) -> Rule:
    """A ``RULES`` entry as a Rule: a string is a range, a tuple the allowed values, a callable returns them."""
    if spec is None or isinstance(spec, Rule):
        return spec or Rule()
    if isinstance(spec, str):
        return Rule(range=spec)
    if isinstance(spec, (tuple, list, frozenset, set)):
        return Rule(choices=tuple(spec))
    if callable(spec):
        return Rule(choices=spec)
    raise TypeError(f"not a rule: {spec!r}")


# ---- ranges ---------------------------------------------------------------------------------------------------
def in_range(v, spec: str) -> bool:
    """Whether the number ``v`` lies in ``spec``: ``"> a"``, ``">= a"``, ``"< a"``, ``"<= a"``, or an interval
    ``"[a, b]"`` with ``(`` / ``)`` for open ends. NaN lies in no range."""
    s = spec.replace(" ", "")
    for op in (">=", "<=", ">", "<"):
        if s.startswith(op):
            b = float(s[len(op):])
            return {">=": v >= b, "<=": v <= b, ">": v > b, "<": v < b}[op]
    lo, hi = (float(x) for x in s[1:-1].split(","))
    return (v >= lo if s[0] == "[" else v > lo) and (v <= hi if s[-1] == "]" else v < hi)


# ---- types ----------------------------------------------------------------------------------------------------
def _optional(kind):
    """(inner kind, whether None is allowed) of an annotation such as ``int | None``."""
    if typing.get_origin(kind) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(kind) if a is not type(None)]
        return (args[0] if len(args) == 1 else Any), type(None) in typing.get_args(kind)
    return kind, kind is None or kind is Any


_NAMES = {int: "an integer", float: "a number", bool: "true or false", str: "a string", tuple: "a list",
          list: "a list", dict: "a JSON object {...}"}


def allowed(kind, rule: Rule) -> str:
    """What a setting takes, in words: 'an integer >= 1', 'one of simsiam, ema', 'a list of 2 numbers in [0, 1)'."""
    inner, none_ok = _optional(kind)
    base = typing.get_origin(inner) or inner
    choices = rule.choices() if callable(rule.choices) else rule.choices
    if choices:
        text = "one of " + ", ".join(map(str, choices))
    elif base in (tuple, list):
        n = f"{rule.length} " if rule.length else ""
        text = f"a list of {n}numbers" + (f" {_range_words(rule.range)}" if rule.range else "")
    else:
        text = _NAMES.get(base, "any value") + (f" {_range_words(rule.range)}" if rule.range else "")
    return text + (" or null" if none_ok and inner is not Any else "")


def _range_words(spec: str) -> str:
    return spec if spec[0] in "<>" else f"in {spec}"


def _show(v) -> str:
    """A value as the user typed it (JSON: true, null, "text"), else its repr."""
    try:
        return json.dumps(v)
    except (TypeError, ValueError):
        return repr(v)


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def check_value(name: str, value, kind, rule=None, where: str = "setting"):
    """``value`` of setting ``name`` checked against its type ``kind`` and ``rule`` (see module doc); returns the
    value (an integral float for an int becomes an int, a list for a tuple a tuple) or raises one DynamoError."""
    rule = as_rule(rule)
    inner, none_ok = _optional(kind)
    base = typing.get_origin(inner) or inner

    def bad(problem):
        lead = f"{where} " if where else ""
        return DynamoError(f"{lead}{name}={_show(value)} is {problem}; {name} takes {allowed(kind, rule)}")

    if value is None:
        if none_ok:
            return None
        raise bad("not set")
    if base is int:
        if isinstance(value, float) and math.isfinite(value) and value == int(value):
            value = int(value)
        if not _is_int(value):
            raise bad("not an integer")
    elif base is float:
        if not _is_number(value):
            raise bad("not a number")
        if not math.isfinite(value):
            raise bad("not finite")
    elif base is bool:
        if not isinstance(value, bool):
            raise bad("not true or false")
    elif base is str:
        if not isinstance(value, str):
            raise bad("not a string")
    elif base in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise bad("not a list")
        if rule.length is not None and len(value) != rule.length:
            raise bad(f"a list of {len(value)}")
        if rule.range and not all(_is_number(x) and math.isfinite(x) and in_range(x, rule.range) for x in value):
            raise bad("out of range")
        return tuple(value) if base is tuple else list(value)
    elif base is dict:
        if not isinstance(value, dict):
            raise bad("not a JSON object")
    choices = rule.choices() if callable(rule.choices) else rule.choices
    if choices and value not in choices:
        raise bad("not a known value")
    if rule.range and base not in (tuple, list) and not (_is_number(value) and in_range(value, rule.range)):
        raise bad("out of range")
    return value


# ---- settings as a whole ---------------------------------------------------------------------------------------
def check_settings(d: dict, kinds: dict, rules: dict | None = None, where: str = "setting", prefix: str = "") -> dict:
    """Every key of ``d`` must be one of ``kinds`` (name -> type); each value is checked with ``check_value``
    against its type and ``rules[name]``. Returns a new dict of the (normalised) values. ``prefix`` goes before
    each name in the messages (a nested group's path, e.g. ``pretrain_overrides.``)."""
    rules = rules or {}
    if not isinstance(d, dict):
        raise DynamoError(f"{where} {prefix.rstrip('.') or 'settings'}={_show(d)} is not a JSON object of settings")
    out = {}
    for name, value in d.items():
        if name not in kinds:
            near = difflib.get_close_matches(str(name), [str(k) for k in kinds], n=1)
            hint = f" (did you mean {prefix}{near[0]}?)" if near else ""
            raise DynamoError(f"unknown {where} {prefix}{name}{hint}; known: {', '.join(sorted(map(str, kinds)))}")
        out[name] = check_value(f"{prefix}{name}", value, kinds[name], rules.get(name), where)
    return out


def field_kinds(cls) -> dict:
    """name -> resolved type annotation of each field of the dataclass ``cls``."""
    hints = typing.get_type_hints(cls)
    return {f.name: hints.get(f.name, Any) for f in dataclasses.fields(cls)}


def class_rules(cls) -> dict:
    """The ``RULES`` dicts along ``cls``'s hierarchy, a subclass's entries over its bases'."""
    out = {}
    for c in reversed(cls.__mro__):
        out.update(c.__dict__.get("RULES", {}))
    return out


def check_dataclass(cls, d: dict, where: str = "setting", prefix: str = "") -> dict:
    """``d`` checked as settings of the dataclass ``cls`` (field annotations + ``cls.RULES``); see module doc."""
    return check_settings(d, field_kinds(cls), class_rules(cls), where, prefix)


def make_checked(cls, d: dict, where: str = "setting"):
    """``cls(**d)`` after :func:`check_dataclass`, then ``validate()`` (cross-field rules) when ``cls`` has one."""
    obj = cls(**check_dataclass(cls, d, where))
    if hasattr(obj, "validate"):
        obj.validate()
    return obj



def one_line(e: BaseException, limit: int = 200) -> str:
    """An exception as ``Type: first line of its message`` (at most ``limit`` characters of it)."""
    first = (str(e).strip().splitlines() or [""])[0][:limit]
    return f"{type(e).__name__}: {first}" if first else type(e).__name__


# ---- command-line flags -----------------------------------------------------------------------------------------
# numeric flags of any verb: argparse gives the type, these the range, before the verb runs (so that no data is
# collected or encoded first). Flags that set a config field (--steps, --lr, ...) are checked again with their
# config's RULES. A flag whose value is not a number (eval-offline's --episodes 5,6) is not checked here.
FLAG_RULES = {
    "steps": ">= 1", "epochs": "> 0", "batch_size": ">= 1", "lr": "> 0", "episodes": ">= 1", "workers": ">= 1",
    "seed": "[0, 4294967295]", "seeds": ">= 1", "image_size": ">= 1",
    "max_steps": ">= 1", "n_videos": ">= 0", "k": ">= 1", "val_fraction": "[0, 1)", "holdout": ">= 1",
    "every": ">= 1", "fps": "> 0", "eval_episodes": ">= 1", "proprio": ">= 0", "time_limit": ">= 0",
    "estimate": ">= 1",
}


def check_flags(args) -> None:
    """The numeric flags of a parsed command line against :data:`FLAG_RULES`, and ``--device``."""
    for dest, spec in FLAG_RULES.items():
        v = getattr(args, dest, None)
        if _is_number(v):
            check_value(f"--{dest.replace('_', '-')}", v, float if isinstance(v, float) else int, spec, "")
    if getattr(args, "device", None) is not None:
        check_device(args.device)


def check_device(device: str) -> str:
    """``device`` is cpu, cuda, cuda:N (a GPU this machine has) or mps (where available); else one DynamoError."""
    import torch

    try:
        d = torch.device(str(device))
    except (RuntimeError, ValueError):
        raise DynamoError(f"--device {device} is not a device; --device takes cpu, cuda or cuda:N") from None
    if d.type == "cuda":
        n = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if n == 0:
            raise DynamoError(f"--device {device}: CUDA is not available on this machine; use --device cpu")
        if d.index is not None and d.index >= n:
            raise DynamoError(f"--device {device}: this machine has {n} GPU(s), cuda:0 to cuda:{n - 1}")
    elif d.type == "mps":
        if not (getattr(torch.backends, "mps", None) and torch.backends.mps.is_available()):
            raise DynamoError(f"--device {device}: MPS is not available on this machine; use --device cpu")
    elif d.type != "cpu":
        raise DynamoError(f"--device {device} is not supported; --device takes cpu, cuda or cuda:N")
    return str(device)
