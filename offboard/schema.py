"""A small typed-schema engine: frozen dataclasses, loaded from plain dicts, validated at load.

Each field of a config dataclass may carry metadata built with :func:`param`:
unit, bounds (``gt``/``ge``/``lt``/``le``), allowed ``choices`` and a ``doc`` string.
:func:`build` turns a nested dict (from YAML) into the dataclass tree and refuses

* unknown keys (naming the full dotted key and the keys that are allowed),
* wrong types (an int is accepted where a float is expected, nothing else is coerced),
* out-of-range values (naming the bound),
* values outside ``choices``,

and then calls each dataclass's optional ``_check()`` for cross-field rules. Every refusal
is a :class:`ConfigError` whose message starts with the dotted key.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import types
import typing
from typing import Any, Union, get_args, get_origin

from .program import UsageError


class ConfigError(UsageError, ValueError):
    """A configuration value was refused. ``key`` is the dotted path of the offending key."""

    def __init__(self, key: str, message: str):
        self.key = key
        super().__init__(f"{key}: {message}" if key else message)


def param(default: Any = dataclasses.MISSING, *, unit: str = "", doc: str = "",
          gt: float | None = None, ge: float | None = None,
          lt: float | None = None, le: float | None = None,
          choices: tuple | None = None, default_factory: Any = dataclasses.MISSING):
    """A dataclass field with unit, bounds and documentation attached as metadata."""
    meta = {"unit": unit, "doc": doc, "gt": gt, "ge": ge, "lt": lt, "le": le, "choices": choices}
    if default_factory is not dataclasses.MISSING:
        return dataclasses.field(default_factory=default_factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


# the scalar types a key may have: (one, several) in messages
_SCALARS = {float: ("a number", "numbers"), int: ("an integer", "integers"),
            bool: ("true/false", "true/false values"), str: ("a string", "strings")}


def _type_name(tp: Any) -> str:
    return _SCALARS[tp][0] if tp in _SCALARS else getattr(tp, "__name__", str(tp))


_COUNT = {1: "one", 2: "two", 3: "three", 4: "four", 5: "five", 6: "six"}


def _plural(tp: Any) -> str:
    """'numbers', 'integers', 'lists of three numbers', ... (the elements of a list)."""
    if get_origin(tp) is tuple:
        return "lists" + _list_words(tp)[len("a list"):]
    return _SCALARS[tp][1] if tp in _SCALARS else _type_name(tp)


def _example(tp: Any, k: int = 1) -> Any:
    if get_origin(tp) is tuple:
        args = get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return [_example(args[0], k), _example(args[0], k + 1)]
        return [_example(a, k + i) for i, a in enumerate(args)]
    return {float: float(k), int: k, bool: True, str: "name"}.get(tp, k)


def _list_words(tp: Any) -> str:
    """'a list of three numbers', 'a list of integers', 'a list of lists of ...'."""
    args = get_args(tp)
    if len(args) == 2 and args[1] is Ellipsis:
        return f"a list of {_plural(args[0])}"
    if len(set(args)) == 1:
        return f"a list of {_COUNT.get(len(args), len(args))} {_plural(args[0])}"
    return f"a list [{', '.join(_type_name(a) for a in args)}]"


def _shape(tp: Any, default: Any = None) -> str:
    """The shape a list-valued (tuple) key expects, read from its type, with an example
    (the field's default when it has one): e.g. 'a list of three numbers, e.g. [0.5, 0.5,
    1.0], or one number for all three'."""
    import json
    args = get_args(tp)
    text = _list_words(tp)
    short = isinstance(default, tuple) and 0 < len(default) <= 4
    text += f", e.g. {json.dumps(to_dict(default) if short else _example(tp))}"
    if args and args[-1] is not Ellipsis and all(a is float for a in args):
        text += " or one number for both" if len(args) == 2 else \
            f", or one number for all {_COUNT.get(len(args), len(args))}"
    return text


def _check_bounds(key: str, value: float, meta: dict) -> None:
    # Infinity is allowed only when no upper bound says otherwise; NaN never.
    if isinstance(value, float) and math.isnan(value):
        raise ConfigError(key, "must be a finite number (got nan)")
    for name, op, text in (("gt", lambda v, b: v > b, ">"), ("ge", lambda v, b: v >= b, ">="),
                           ("lt", lambda v, b: v < b, "<"), ("le", lambda v, b: v <= b, "<=")):
        bound = meta.get(name)
        if bound is not None and not op(value, bound):
            unit = f" {meta['unit']}" if meta.get("unit") else ""
            raise ConfigError(key, f"must be {text} {bound}{unit} (got {value!r})")


def _convert(key: str, tp: Any, raw: Any, meta: dict) -> Any:
    origin = get_origin(tp)
    # Optional[X] / X | None: the one kind of union a field may have
    if origin in (Union, types.UnionType):
        args = [a for a in get_args(tp) if a is not type(None)]
        if len(args) != 1:
            raise TypeError(f"schema: unsupported field type {tp!r} at {key}")
        return None if raw is None else _convert(key, args[0], raw, meta)
    if origin is tuple:
        args = get_args(tp)
        broadcast = len(args) >= 1 and args[-1] is not Ellipsis and all(a is float for a in args)
        if not isinstance(raw, (list, tuple)):
            # A scalar is broadcast to a fixed-length tuple of numbers (per-axis gains).
            if broadcast and isinstance(raw, (int, float)) and not isinstance(raw, bool):
                raw = [raw] * len(args)
            else:
                raise ConfigError(key, f"must be {_shape(tp, meta.get('default'))} (got {raw!r})")
        elem_meta = {k: v for k, v in meta.items() if k != "default"}
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(f"{key}[{i}]", args[0], v, elem_meta) for i, v in enumerate(raw))
        if len(raw) != len(args):
            raise ConfigError(key, f"must have exactly {len(args)} elements (got {len(raw)}): "
                                   f"{_shape(tp, meta.get('default'))}")
        return tuple(_convert(f"{key}[{i}]", a, v, elem_meta)
                     for i, (a, v) in enumerate(zip(args, raw)))
    if dataclasses.is_dataclass(tp):
        if raw is None:
            raw = {}
        if not isinstance(raw, dict):
            raise ConfigError(key, f"must be a mapping (got {raw!r})")
        return build(tp, raw, key)
    if tp in _SCALARS:
        # nothing is coerced but an int where a float is expected (a bool is no number)
        if not isinstance(raw, (int, float) if tp is float else tp) or \
                (isinstance(raw, bool) and tp is not bool):
            raise ConfigError(key, f"must be {_type_name(tp)} (got {raw!r})")
        choices = meta.get("choices")
        if tp is str and choices and raw not in choices:
            raise ConfigError(key, f"must be one of {', '.join(choices)} (got {raw!r})")
        value = float(raw) if tp is float else raw
        if tp in (int, float):
            _check_bounds(key, value, meta)
        return value
    raise TypeError(f"schema: unsupported field type {tp!r} at {key}")


@functools.cache
def _fields_of(cls: type) -> dict:
    """name -> (type, metadata with the default, required) of dataclass ``cls``'s fields, found
    once per class (get_type_hints was most of a Monte Carlo member's configuration time)."""
    hints = typing.get_type_hints(cls)
    out = {}
    for f in dataclasses.fields(cls):
        meta = dict(f.metadata)
        if f.default is not dataclasses.MISSING:
            meta["default"] = f.default          # (an example in messages)
        required = f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
        out[f.name] = (hints[f.name], meta, required)
    return out


def build(cls: type, raw: dict, prefix: str = "") -> Any:
    """Build dataclass ``cls`` from the mapping ``raw``; ``prefix`` is the dotted path of ``raw``."""
    fields = _fields_of(cls)
    unknown = sorted(set(raw) - set(fields))
    if unknown:
        where = prefix or "top level"
        bad = f"{prefix}.{unknown[0]}" if prefix else unknown[0]
        raise ConfigError(bad, f"unknown key (allowed in {where}: {', '.join(sorted(fields))})")
    values = {}
    for name, (tp, meta, required) in fields.items():
        key = f"{prefix}.{name}" if prefix else name
        if name in raw:
            values[name] = _convert(key, tp, raw[name], meta)
        elif required:
            raise ConfigError(key, "is required")
    obj = cls(**values)
    check = getattr(obj, "_check", None)
    if check is not None:
        try:
            check()
        except ConfigError as exc:
            # Cross-field rules name keys relative to their own section.
            if prefix:
                raise ConfigError(f"{prefix}.{exc.key}", exc.args[0].split(": ", 1)[-1]) from None
            raise
    return obj


def to_dict(obj: Any) -> Any:
    """The plain-data form of a config tree (what :func:`build` accepts back)."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple):
        return [to_dict(v) for v in obj]
    return obj


def set_dotted(raw: dict, dotted: str, value: Any) -> None:
    """Set ``raw[a][b][c] = value`` for ``dotted = 'a.b.c'``, creating mappings on the way."""
    parts = dotted.split(".")
    if not all(parts):
        raise ConfigError(dotted, "malformed key (expected dotted.key=value)")
    node = raw
    for i, part in enumerate(parts[:-1]):
        nxt = node.get(part)
        if nxt is None:
            nxt = node[part] = {}
        if not isinstance(nxt, dict):
            raise ConfigError(".".join(parts[:i + 1]), "is not a section; cannot set a key inside it")
        node = nxt
    node[parts[-1]] = value
