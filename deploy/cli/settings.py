"""`skyservo config show | schema`: the resolved settings with where each value came from, and the
schema's JSON Schema for editors (common/settings/)."""
from __future__ import annotations

import json
import sys
from pathlib import Path

from common import config
from common.config import add_arguments as config_arguments
from deploy.args import UsageError


def show_lines(resolved: config.Resolved, long: bool = False, prefix: str = "") -> list[str]:
    """One line per setting under `prefix`: `key = value  (source)`, and its meaning and range if long."""
    from common.settings.explain import accepts, schema_at
    rows = [(k, json.dumps(v), resolved.sources.get(k, "default")) for k, v in config.leaves(resolved.cfg)
            if not prefix or k == prefix or k.startswith(prefix.rstrip(".") + ".")]
    if not rows:
        raise UsageError(f"no setting or section {prefix.rstrip('.')!r} (sections: {', '.join(resolved.cfg)})")
    width = max(len(k) + len(v) for k, v, _ in rows) + 3
    lines = []
    for k, v, source in rows:
        lines.append(f"{f'{k} = {v}':<{width}}  # {source}")
        if long:
            node = schema_at(k) or {}
            lines.append(f"    {node.get('description', '')}; accepts {accepts(node)}")
    return lines


def _show(args, _cfg) -> int:
    resolved = config.resolve_args(args)
    print("\n".join(show_lines(resolved, args.long, args.key or "")))
    return 0


def schema_document() -> dict:
    """The JSON Schema of a config file: the top level's object itself (editors read its properties)."""
    from common.settings.explain import json_schema, schema_at
    return {"$schema": "https://json-schema.org/draft/2020-12/schema",
            "$comment": "skyservo's settings: `skyservo config schema` writes this from common/settings/",
            **schema_at(""), "$defs": json_schema()["$defs"]}


def _schema(args, _cfg) -> int:
    text = json.dumps(schema_document(), indent=1, sort_keys=True) + "\n"
    if args.output in (None, "-"):
        sys.stdout.write(text)
    else:
        Path(args.output).write_text(text, encoding="utf-8")
        print(f"wrote {args.output}")
    return 0


def add_parsers(sub) -> dict:
    """Register `config show` and `config schema`; returns the command's function."""
    c = sub.add_parser("config", help="the resolved settings and where each came from; the settings' JSON Schema",
                       description="Every setting lives in one typed schema (common/settings/): a type, a unit, "
                       "a range. `show` prints the settings as resolved from the defaults, --config FILE, the "
                       "environment and --set, each with its source; `schema` writes the JSON Schema of the YAML "
                       "config file for editors.")
    actions = c.add_subparsers(dest="action", required=True, metavar="ACTION")
    s = actions.add_parser("show", help="the resolved settings with their sources")
    s.add_argument("key", nargs="?", metavar="KEY", help="one setting or section, e.g. vehicle_io or control.policy.mu")
    s.add_argument("--long", action="store_true", help="each setting's meaning, unit and accepted values too")
    config_arguments(s)
    j = actions.add_parser("schema", help="write the settings' JSON Schema (stdout, or -o FILE)")
    j.add_argument("-o", "--output", metavar="FILE", help="file to write (default: stdout)")
    return {"config": lambda args, cfg: (_show if args.action == "show" else _schema)(args, cfg)}
