"""The set-up schema: the configuration dataclasses themselves, read through their type hints.

Every section of a set-up is a frozen dataclass whose fields carry their types (float, int,
bool, str, Literal choices, fixed or variable tuples, optional values, nested sections) and
whose ``__post_init__`` checks ranges. `build` turns parsed TOML or JSON into one, checking
what the dataclasses alone do not: unknown keys (with the nearest valid name), missing
required keys and the type of every value, each as one ConfigError sentence with `field`,
`value` and `allowed`. The GUI asks the same schema for each field's choices.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import types
import typing
from collections.abc import Mapping
from typing import Any, Literal, Union, get_args, get_origin

from labapp.errors import ConfigError

_NUMBERS = {1: "one", 2: "two", 3: "three", 4: "four", 5: "five", 6: "six"}


@functools.cache
def hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _optional(hint: Any) -> tuple[Any, ...]:
    """The alternatives of a union (X | None gives (X, NoneType)), else (hint,)."""
    if get_origin(hint) in (Union, types.UnionType):
        return get_args(hint)
    return (hint,)


def describe(hint: Any) -> str:
    """What a value of this type is, in the words of an error message."""
    alternatives = [h for h in _optional(hint) if h is not type(None)]
    if len(alternatives) > 1:
        return " or ".join(describe(h) for h in alternatives)
    hint = alternatives[0]
    origin, args = get_origin(hint), get_args(hint)
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in args)
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return f"a list of {_plural(args[0])}"
        if len(set(args)) == 1:
            return f"a list of {_NUMBERS.get(len(args), len(args))} {_plural(args[0])}"
        return "a list [" + ", ".join(describe(a) for a in args) + "]"
    if origin is dict:
        return f"a table of {describe(args[1])} values"
    if dataclasses.is_dataclass(hint):
        return "a table"
    return {float: "a number", int: "a whole number", bool: "true or false",
            str: "text in quotes"}.get(hint, str(hint))


def _plural(hint: Any) -> str:
    return {float: "numbers", int: "whole numbers", str: "texts"}.get(hint, describe(hint))


def default(root: type, path: str) -> Any:
    """The default of the field at a dotted path below `root` (None when it has none)."""
    *parents, name = path.split(".")
    cls: Any = root
    for part in parents:
        cls = hints(cls)[part]
    f = {f.name: f for f in dataclasses.fields(cls)}[name]
    return None if f.default is dataclasses.MISSING else f.default


def choices(root: type, path: str) -> list[str] | None:
    """The allowed values of the Literal field at a dotted path below `root` (for a
    drop-down), else None: `choices(SetupFile, "device.kind")` is ['mock', 'nidaq']."""
    hint: Any = root
    for part in path.split("."):
        hint = hints(hint)[part]
    for alternative in _optional(hint):
        if get_origin(alternative) is Literal:
            return [str(a) for a in get_args(alternative)]
    return None


def _edits(a: str, b: str) -> int:
    """Insertions, deletions, substitutions and swaps of neighbours that turn a into b (the
    optimal string alignment distance: a swap, the commonest typo, costs one)."""
    d = [[i + j if i * j == 0 else 0 for j in range(len(b) + 1)] for i in range(len(a) + 1)]
    for i in range(1, len(a) + 1):
        for j in range(1, len(b) + 1):
            d[i][j] = min(d[i - 1][j] + 1, d[i][j - 1] + 1,
                          d[i - 1][j - 1] + (a[i - 1] != b[j - 1]))
            if i > 1 and j > 1 and a[i - 1] == b[j - 2] and a[i - 2] == b[j - 1]:
                d[i][j] = min(d[i][j], d[i - 2][j - 2] + 1)
    return d[len(a)][len(b)]


def nearest(word: str, options: list[str]) -> str | None:
    """The option a typo most likely meant, if any is close (a third of its letters)."""
    scored = sorted((_edits(word.lower(), o.lower()), o) for o in options)
    if scored and scored[0][0] <= max(2, len(word) // 3):
        return scored[0][1]
    return None


def _wrong(field: str, value: Any, hint: Any) -> ConfigError:
    allowed = describe(hint)
    text = f"{field} = {value!r} is not allowed: it must be {allowed}"
    options = [a for h in _optional(hint) if get_origin(h) is Literal for a in get_args(h)]
    near = nearest(value, [str(o) for o in options]) if isinstance(value, str) else None
    if near is not None:
        text += f" (did you mean {near!r}?)"
    return ConfigError(text + ".", field=field, value=value, allowed=allowed)


def convert(field: str, hint: Any, value: Any) -> Any:
    """`value` (parsed TOML/JSON) as the type `hint`, or a ConfigError naming `field`."""
    alternatives = _optional(hint)
    if len(alternatives) > 1:
        if value is None and type(None) in alternatives:
            return None
        for alternative in alternatives:
            if alternative is type(None):
                continue
            try:
                return convert(field, alternative, value)
            except ConfigError:
                continue
        raise _wrong(field, value, hint)
    origin, args = get_origin(hint), get_args(hint)
    if dataclasses.is_dataclass(hint):
        if not isinstance(value, Mapping):
            raise _wrong(field, value, hint)
        return build(hint, field, value)  # type: ignore[arg-type]
    if origin is Literal:
        if value in args and type(value) is type(args[args.index(value)]):
            return value
        raise _wrong(field, value, hint)
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise _wrong(field, value, hint)
        items = args[:1] * len(value) if len(args) == 2 and args[1] is Ellipsis else args
        if len(items) != len(value):
            raise _wrong(field, value, hint)
        return tuple(convert(f"{field}[{k}]", h, v) for k, (h, v) in
                     enumerate(zip(items, value, strict=True)))
    if origin is dict:
        if not isinstance(value, Mapping):
            raise _wrong(field, value, hint)
        return {convert(field, args[0], k): convert(f"{field}.{k}", args[1], v)
                for k, v in value.items()}
    if hint is float:
        if isinstance(value, int | float) and not isinstance(value, bool):
            return float(value)
        raise _wrong(field, value, hint)
    if hint is int:
        if isinstance(value, float) and math.isfinite(value) and value.is_integer():
            return int(value)  # JSON and GUI fields may write 3.0 for 3
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        raise _wrong(field, value, hint)
    if hint in (bool, str):
        if isinstance(value, hint):
            return value
        raise _wrong(field, value, hint)
    raise TypeError(f"the schema has no rule for {hint!r} ({field})")


def unknown_key(section: str, key: str, known: list[str]) -> ConfigError:
    near = nearest(key, known)
    hint = f"did you mean {near}? " if near else ""
    where, kind = (f"{section}.{key}", "setting") if section else (f"[{key}]", "section")
    return ConfigError(f"{where} is not a known {kind}: {hint}allowed are "
                       f"{', '.join(known)}.", field=f"{section}.{key}" if section else key,
                       value=key, allowed=known)


def build(cls: type, section: str, values: Mapping[str, Any]) -> Any:
    """An instance of the dataclass `cls` from a TOML/JSON table named `section`."""
    if not isinstance(values, Mapping):
        raise ConfigError(f"[{section}] = {values!r} is not allowed: it must be a table.",
                          field=section, value=values, allowed="a table")
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    for key in values:
        if key not in fields:
            raise unknown_key(section, str(key), list(fields))
    kwargs = {}
    for name, f in fields.items():
        path = f"{section}.{name}" if section else name
        if name in values:
            kwargs[name] = convert(path, hints(cls)[name], values[name])
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            allowed = describe(hints(cls)[name])
            raise ConfigError(f"{path} is missing: it is required ({allowed}).", field=path,
                              value=None, allowed=allowed)
    return cls(**kwargs)
