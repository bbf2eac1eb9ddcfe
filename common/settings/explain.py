"""Settings in words: what a setting accepts (read off the JSON Schema, the one declaration), and a
pydantic ValidationError as one line per bad setting naming where the value came from."""
from __future__ import annotations

import difflib
import functools
from typing import Any

from pydantic import BaseModel, ValidationError

from common.settings import Settings


@functools.cache
def json_schema() -> dict:
    return Settings.model_json_schema()


def _resolve(node: dict) -> dict:
    while "$ref" in node:
        node = {**json_schema()["$defs"][node["$ref"].rsplit("/", 1)[1]], **{k: v for k, v in node.items()
                                                                             if k != "$ref"}}
    return node


def schema_at(path: str) -> dict | None:
    """The JSON Schema of a dotted setting path, or None if there is no such setting."""
    node = json_schema()
    for part in path.split("."):
        props = _resolve(node).get("properties", {})
        if part not in props:
            return None
        node = props[part]
    return _resolve(node)


_BOUNDS = (("exclusiveMinimum", ">"), ("minimum", ">="), ("exclusiveMaximum", "<"), ("maximum", "<="))


def accepts(node: dict) -> str:
    """What a schema node accepts, in words: 'a number > 0', 'one of 'onnx', 'torch'', ..."""
    if "anyOf" in node:
        return " or ".join(accepts(_resolve(n)) for n in node["anyOf"])
    if "const" in node:
        return repr(node["const"])
    if "enum" in node:
        return "one of " + ", ".join(repr(v) for v in node["enum"])
    kind = node.get("type")
    if kind == "array":
        items = node.get("prefixItems") or [node.get("items", {})]
        return f"a list of {len(items)} {accepts(_resolve(items[0])).replace('a number', 'numbers')}"
    words = {"boolean": "true or false", "string": "text", "integer": "an integer", "number": "a number",
             "null": "null", "object": "a mapping of settings"}.get(kind, "a value")
    bounds = [f"{sign} {node[key]:g}" for key, sign in _BOUNDS if key in node]
    if "pattern" in node:
        bounds.append(f"matching {node['pattern']}")
    return " ".join([words, " and ".join(bounds)]).strip()


def known_keys(model: type[BaseModel], loc: tuple) -> tuple[str, list[str]]:
    """The section a location is in, and that section's keys."""
    where = []
    for part in loc:
        field = model.model_fields.get(str(part))
        sub = field.annotation if field else None
        if not (isinstance(sub, type) and issubclass(sub, BaseModel)):
            break
        model, where = sub, [*where, str(part)]
    return ".".join(where), sorted(model.model_fields)


def _field_path(loc: tuple) -> tuple[str, ...]:
    """The setting a pydantic location is about: union members and list indexes left out."""
    model: Any = Settings
    path: list[str] = []
    for part in loc:
        if not (isinstance(model, type) and issubclass(model, BaseModel)) or str(part) not in model.model_fields:
            break
        path.append(str(part))
        model = model.model_fields[str(part)].annotation
    return tuple(path)


def problems(error: ValidationError, sources: dict[str, str]) -> list[str]:
    """One line per bad setting: 'SOURCE: KEY expects WHAT, got VALUE', unknown keys with the
    section's keys and the nearest name, broken rules between settings with their message."""
    lines: dict[str, str] = {}
    for e in error.errors():
        loc = tuple(str(p) for p in e["loc"])
        if e["type"] == "extra_forbidden":
            key = ".".join(loc)
            section, keys = known_keys(Settings, loc[:-1])
            near = difflib.get_close_matches(loc[-1], keys, n=1)
            hint = f"; did you mean {'.'.join([section, near[0]]).lstrip('.')}?" if near else ""
            listed = (f"known {'in ' + section if section else 'sections'}: {', '.join(keys)}" if len(keys) <= 12
                      else f"`skyservo config show` lists the {len(keys)} keys of {section}")
            lines[key] = f"{_source(sources, key)}: unknown setting {key!r}{hint} ({listed})"
        elif e["type"] == "mismatch":
            key = ".".join([*loc, e["ctx"]["key"]])
            lines.setdefault(key, f"{_source(sources, key)}: {'.'.join(loc) + ': ' if loc else ''}"
                             f"{e['ctx']['message']}")
        else:
            key = ".".join(_field_path(loc))
            node = schema_at(key) or {}
            lines.setdefault(key, f"{_source(sources, key)}: {key} expects {accepts(node)}, "
                             f"got {_shown(e['input'], key, sources)}")
    return list(lines.values())


def _shown(value: Any, key: str, sources: dict[str, str]) -> str:
    if isinstance(value, dict) and key not in sources:
        return "a mapping"
    return repr(value)


def _source(sources: dict[str, str], key: str) -> str:
    """Where a setting's value came from; for a section, where its first set key did."""
    if key in sources:
        return sources[key]
    below = [s for k, s in sources.items() if k.startswith(key + ".")]
    return below[0] if below else "config"
