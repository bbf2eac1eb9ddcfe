"""Settings in words: what a setting accepts (read off the JSON Schema, the one declaration), and
raw settings checked key by key, one line per bad setting naming where its value came from.

msgspec stops at the first error of a conversion; converting each value by itself against its
field's type names every bad setting at once, and the whole conversion then checks only the
rules between settings (a Mismatch raised in a __post_init__).
"""
from __future__ import annotations

import difflib
import functools
import math
import re
import typing
from typing import Annotated, Any

import msgspec

from common.settings import Settings


@functools.cache
def json_schema() -> dict:
    return msgspec.json.schema(Settings)


def _resolve(node: dict) -> dict:
    while "$ref" in node:
        node = {**json_schema()["$defs"][node["$ref"].rsplit("/", 1)[1]], **{k: v for k, v in node.items()
                                                                             if k != "$ref"}}
    return node


def schema_at(path: str) -> dict | None:
    """The JSON Schema of a dotted setting path ("" the whole), or None if there is no such setting."""
    node = _resolve(json_schema())
    for part in path.split(".") if path else ():
        props = _resolve(node).get("properties", {})
        if part not in props:
            return None
        node = props[part]
    return _resolve(node)


_BOUNDS = (("exclusiveMinimum", ">"), ("minimum", ">="), ("exclusiveMaximum", "<"), ("maximum", "<="))


def accepts(node: dict) -> str:
    """What a schema node accepts, in words: 'a number > 0', "one of 'onnx', 'torch'", ..."""
    if "anyOf" in node:
        return " or ".join(accepts(_resolve(n)) for n in node["anyOf"])
    if "enum" in node:
        return ("one of " if len(node["enum"]) > 1 else "") + ", ".join(repr(v) for v in node["enum"])
    kind = str(node.get("type"))
    if kind == "array":
        items = node.get("prefixItems") or [node.get("items", {})]
        return f"a list of {len(items)} {accepts(_resolve(items[0])).replace('a number', 'numbers')}"
    words = {"boolean": "true or false", "string": "text", "integer": "an integer", "number": "a number",
             "null": "null", "object": "a mapping of settings"}.get(kind, "a value")
    bounds = [f"{sign} {node[key]:g}" for key, sign in _BOUNDS if key in node]
    if "pattern" in node:
        bounds.append(f"matching {node['pattern']}")
    return " ".join([words, " and ".join(bounds)]).strip()


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls, include_extras=True)


def _struct(hint: Any) -> type | None:
    """The settings section a field holds, if it holds one."""
    hint = _base(hint)
    return hint if isinstance(hint, type) and issubclass(hint, msgspec.Struct) else None


def section_type(parts: tuple[str, ...]) -> type:
    """The Struct of a section path, e.g. ("control", "policy") -> PolicySettings."""
    cls: Any = Settings
    for part in parts:
        sub = _struct(_hints(cls).get(part))
        if sub is None:
            raise KeyError(f"no settings section {'.'.join(parts)!r}")
        cls = sub
    return cls


def _finite(value: Any) -> bool:
    if isinstance(value, float):
        return math.isfinite(value)
    if isinstance(value, (list, tuple)):
        return all(map(_finite, value))
    return True


def problems(raw: dict, sources: dict[str, str], cls: type = Settings, where: tuple[str, ...] = ()) -> list[str]:
    """One line per bad setting in raw (nested dicts): 'SOURCE: KEY expects WHAT, got VALUE', and
    unknown keys with the section's keys and the nearest name. A whole number given as a float for an
    integer setting (`width: 160.0`) becomes the integer, in raw."""
    out: list[str] = []
    hints = _hints(cls)
    for k, v in raw.items():
        path = (*where, str(k))
        key = ".".join(path)
        src = source_of(sources, key)
        if k not in hints:
            section = ".".join(where)
            near = difflib.get_close_matches(str(k), hints, n=1)
            hint = f"; did you mean {'.'.join([*where, near[0]])}?" if near else ""
            listed = (f"known {'in ' + section if section else 'sections'}: {', '.join(hints)}" if len(hints) <= 12
                      else f"`skyservo config show` lists the {len(hints)} keys of {section}")
            out.append(f"{src}: unknown setting {key!r}{hint} ({listed})")
        elif (sub := _struct(hints[k])) is not None:
            if isinstance(v, dict):
                out.extend(problems(v, sources, sub, path))
            else:
                out.append(f"{src}: {key} is a section, a mapping of settings, got {v!r}")
        elif isinstance(v, dict):
            out.append(f"{src}: {key} is a single setting, not a section: it expects {_accepts(key)}")
        elif not _finite(v):
            out.append(f"{src}: {key} expects a finite number, got {v!r}")
        else:
            if isinstance(v, float) and v.is_integer() and _base(hints[k]) is int:
                raw[k] = v = int(v)
            try:
                msgspec.convert(v, hints[k], strict=True)
            except msgspec.ValidationError:
                out.append(f"{src}: {key} expects {_accepts(key)}, got {v!r}")
    return out


def _accepts(key: str) -> str:
    return accepts(schema_at(key) or {})


def _base(hint: Any) -> Any:
    return typing.get_args(hint)[0] if typing.get_origin(hint) is Annotated else hint


_AT = re.compile(r"^(?P<key>[^|]*)\|(?P<message>.*?)(?: - at `\$\.?(?P<where>[^`]*)`)?$")


def mismatch(error: msgspec.ValidationError, sources: dict[str, str], within: tuple[str, ...] = ()) -> str:
    """A broken rule between settings as one line, named by its first key's source; `within` is the
    section that was converted."""
    m = _AT.match(str(error))
    if not m:
        return f"config: {error}"
    where = ".".join(p for p in (*within, m["where"] or "") if p)
    key = ".".join(p for p in (where, m["key"]) if p)
    return f"{source_of(sources, key)}: {where + ': ' if where else ''}{m['message']}"


def source_of(sources: dict[str, str], key: str) -> str:
    """Where a setting's value came from; for a section, where its first set key did."""
    if key in sources:
        return sources[key]
    below = [s for k, s in sources.items() if k.startswith(key + ".")]
    return below[0] if below else "config"
