"""A set-up saved from the GUI keeps the comments of the file it came from.

tomli_w writes values only. rewrite() puts the new values into the old text instead: a key's
line gets its new value and keeps its comment (and the comment lines after it); a key now
left out is commented out where it was; a commented-out key now set takes its place; new keys
go at the end of their section, new sections at the end of the file; [[arrays of tables]]
are written again at the end. If the result does not read back as the data (a layout this
does not know), the plain tomli_w text is returned: the values are never wrong.
"""

from __future__ import annotations

import re
import tomllib
from typing import Any

import tomli_w

HEADER = re.compile(r"^\s*\[(\[)?\s*([\w.\-]+)\s*\]\]?\s*(#.*)?$")
KEY = re.compile(r"^(\s*)(#\s*)?([A-Za-z_][\w\-]*)\s*=\s*(.*)$")


def rewrite(text: str, data: dict[str, Any]) -> str:
    """`data` as TOML, laid out as `text` (its comments kept); see the module's docstring."""
    try:
        kept = _rewrite(text, data)
        if tomllib.loads(kept) == tomllib.loads(tomli_w.dumps(data)):
            return kept
    except (tomllib.TOMLDecodeError, ValueError, TypeError):
        pass
    return tomli_w.dumps(data)


def _value(value: Any) -> str:
    """A value on one line, as a hand-written file has it: [3.05, 2.2, 1.0]."""
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_value(v) for v in value) + "]"
    return tomli_w.dumps({"v": value}).split("=", 1)[1].strip()


def _same(text: str, value: Any) -> bool:
    """Whether a value as written in the file is `value` (then its text is kept: 0.030)."""
    try:
        return bool(tomllib.loads(f"v = {text}")["v"] == value)
    except tomllib.TOMLDecodeError:
        return False


def _lookup(data: dict[str, Any], path: list[str]) -> tuple[bool, Any]:
    node: Any = data
    for part in path:
        if not isinstance(node, dict) or part not in node:
            return False, None
        node = node[part]
    return True, node


def _split_comment(rest: str) -> tuple[str, str]:
    """'[1, 2]   # note' -> ('[1, 2]', '   # note'): the first # outside a string."""
    quote = None
    for k, ch in enumerate(rest):
        if quote:
            quote = None if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch == "#":
            value = rest[:k].rstrip()
            return value, rest[len(value):]
    return rest.rstrip(), ""


def _rewrite(text: str, data: dict[str, Any]) -> str:
    lines = text.splitlines()
    out: list[str] = []
    written: set[tuple[str, ...]] = set()
    section: list[str] = []
    arrays = {k for k, v in data.items() if isinstance(v, list) and v
              and all(isinstance(t, dict) for t in v)}
    in_array = False
    ends: dict[tuple[str, ...], int] = {}  # a section's last line in `out`
    k = 0
    while k < len(lines):
        line = lines[k]
        k += 1
        header = HEADER.match(line)
        if header:
            section, in_array = header.group(2).split("."), bool(header.group(1))
            if not in_array:
                out.append(line)
                ends[tuple(section)] = len(out)
            continue
        if in_array:  # written again at the end, from the data
            continue
        match = KEY.match(line)
        if not match or not section:
            out.append(line)
            if section and re.match(r"^\s+#", line):  # the comment of the key above
                ends[tuple(section)] = len(out)
            continue
        indent, commented, key, rest = match.groups()
        value_text, comment = _split_comment(rest)
        start = k
        if not commented:
            while value_text.count("[") > value_text.count("]") and k < len(lines):
                more, extra = _split_comment(lines[k])  # an array over several lines
                value_text, comment, k = value_text + more.strip(), extra or comment, k + 1
        path = (*section, key)
        present, value = _lookup(data, list(path))
        if present and not isinstance(value, dict) and path not in written:
            kept = not commented and _same(value_text, value) and k == start
            out.append(line if kept else f"{indent}{key} = {_value(value)}{comment}")
            written.add(path)
        elif commented or isinstance(value, dict):
            out.append(line)
        else:  # left out now: kept as a note where it was
            out.append(f"{indent}# {key} = {value_text}{comment}")
        ends[tuple(section)] = len(out)
    missing: dict[tuple[str, ...], list[str]] = {}
    _missing(data, [], written, arrays, missing)
    for sect in sorted(missing, key=lambda s: ends.get(s, len(out) + 1), reverse=True):
        if sect in ends:
            out[ends[sect]:ends[sect]] = missing[sect]
        else:
            out += ["", f"[{'.'.join(sect)}]", *missing[sect]]
    for name in sorted(arrays):
        for table in data[name]:
            if any(isinstance(v, dict) for v in table.values()):
                raise ValueError("a table in an array of tables: left to tomli_w")
            out += ["", f"[[{name}]]", *(f"{k} = {_value(v)}" for k, v in table.items())]
    return "\n".join(out).rstrip() + "\n"


def _missing(node: dict[str, Any], prefix: list[str], written: set[tuple[str, ...]],
             arrays: set[str], into: dict[tuple[str, ...], list[str]]) -> None:
    """Every value of the data not written yet, as 'key = value' lines by section."""
    for key, value in node.items():
        if not prefix and key in arrays:
            continue
        if isinstance(value, dict):
            _missing(value, [*prefix, key], written, arrays, into)
        elif (*prefix, key) not in written:
            if not prefix:
                raise ValueError("a top-level value: left to tomli_w")
            into.setdefault(tuple(prefix), []).append(f"{key} = {_value(value)}")
