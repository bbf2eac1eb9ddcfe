"""The one config loader: the schema's defaults <- YAML file <- environment <- --set overrides.

The settings, their types, units, ranges and defaults are the schema in common/settings/; here
the sources are layered, each value remembered with where it came from, and the whole result
validated at once. Environment: SKYSERVO_CONFIG (YAML path), SKYSERVO_VEHICLE, SKYSERVO_ROUTER
(Zenoh endpoint), SKYSERVO_TIMING (lockstep | realtime), ZENOH_CONFIG (a Zenoh JSON5 file used
instead of the built-in client settings), and any leaf as SKYSERVO__<section>__<key>=<yaml value>.
YAML is read as YAML 1.2 (common/settings/yaml12.py). Every error is a ConfigError with one line
per bad setting, each starting with the file, variable or --set at fault.
"""
from __future__ import annotations

import argparse
import json
import os
import typing
from typing import Any

import msgspec
import yaml

from common.settings import DEFAULT_ROUTER, Settings
from common.settings.explain import mismatch, problems, schema_at, section_type
from common.settings.worlds import WORLDS, world_sets
from common.settings.yaml12 import Yaml12Loader, yaml_load, yaml_problem

__all__ = ["DEFAULTS", "DEFAULT_ROUTER", "ConfigError", "Resolved", "Yaml12Loader", "add_arguments", "from_args",
           "leaves", "load", "resolve", "resolve_args", "section", "validate", "yaml_load", "yaml_problem"]

def _as_dicts(settings: Any) -> dict:
    """Settings as the nested dicts of JSON types every process reads (and the launcher writes as YAML)."""
    return msgspec.json.decode(msgspec.json.encode(settings))


DEFAULTS: dict = _as_dicts(Settings())  # every default

ENV_SHORTCUTS = {
    "SKYSERVO_VEHICLE": ("vehicle",),
    "SKYSERVO_ROUTER": ("zenoh", "router"),
    "SKYSERVO_TIMING": ("timing", "mode"),
    "ZENOH_CONFIG": ("zenoh", "config_file"),
}


class ConfigError(ValueError):
    """Settings the processes cannot run with: one line per problem, each naming its source and key."""

    def __init__(self, *lines: str):
        self.lines = lines
        super().__init__("\n".join(lines))


class Resolved(typing.NamedTuple):
    cfg: dict  # the validated settings as nested dicts (JSON types)
    sources: dict[str, str]  # dotted key -> where its value came from (leaves not listed are defaults)


def _put(raw: dict, sources: dict, path: tuple[str, ...], value: Any, source: str) -> None:
    """Set one value (a leaf or a whole mapping) in the raw layers, remembering its source per leaf."""
    node = raw
    for part in path[:-1]:
        if not isinstance(node.get(part), dict):
            node[part] = {}
        node = node[part]
    if isinstance(value, dict) and isinstance(node.get(path[-1]), dict):
        for k, v in value.items():
            _put(raw, sources, (*path, str(k)), v, source)
        return
    node[path[-1]] = value
    key = ".".join(path)
    for k in [k for k in sources if k.startswith(key + ".")]:
        del sources[k]
    for leaf, _ in leaves(value, key):
        sources[leaf] = source


def leaves(value: Any, key: str = "") -> list[tuple[str, Any]]:
    """(dotted key, value) of every setting in nested dicts; an empty mapping is a leaf of its own."""
    if isinstance(value, dict) and value:
        return [leaf for k, v in value.items() for leaf in leaves(v, f"{key}.{k}" if key else str(k))]
    return [(key, value)]


def _value(raw: str, path: tuple[str, ...], source: str):
    """A value given as text (--set, environment): YAML 1.2, except that a text setting given a
    number keeps the text as it is (`--set vehicle=007` is the id '007', not the number 7)."""
    try:
        value = yaml_load(raw)
    except yaml.YAMLError as e:
        raise ConfigError(f"{source}: not a YAML value ({yaml_problem(e)})") from None
    node = schema_at(".".join(path)) or {}
    kinds = {n.get("type") for n in node.get("anyOf", [node])}
    if "string" in kinds and not kinds & {"number", "integer", "boolean"} and isinstance(value, (int, float)):
        return raw
    return value


def _read_file(path: str, source: str) -> dict:
    try:
        with open(path, encoding="utf-8") as f:
            data = yaml_load(f) or {}
    except OSError as e:
        raise ConfigError(f"{source}: cannot read it ({e.strerror or e})") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{source}: not a UTF-8 text file") from None
    except yaml.YAMLError as e:
        raise ConfigError(f"{source}: not valid YAML ({yaml_problem(e)})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: top level must be a mapping of sections, got {type(data).__name__}")
    return data


def resolve(path: str | None = None, overrides: list[str] | None = None, env=None,
            world: str | None = None) -> Resolved:
    """Defaults <- file <- environment <- the --world preset <- overrides, validated; ConfigError lists
    every bad setting."""
    env = os.environ if env is None else env
    raw: dict = {}
    sources: dict[str, str] = {}
    if not path and env.get("SKYSERVO_CONFIG"):
        path, source = env["SKYSERVO_CONFIG"], f"config file {env['SKYSERVO_CONFIG']} (SKYSERVO_CONFIG)"
    else:
        source = f"config file {path}"
    if path:
        for k, v in _read_file(path, source).items():
            _put(raw, sources, (str(k),), v, source)
    for name, dest in ENV_SHORTCUTS.items():
        if env.get(name):
            _put(raw, sources, dest, env[name], f"environment {name}")
    for name, value in env.items():
        if name.startswith("SKYSERVO__"):
            dest = tuple(p.lower() for p in name[len("SKYSERVO__"):].split("__"))
            _put(raw, sources, dest, _value(value, dest, f"environment {name}={value}"), f"environment {name}")
    for item in world_sets(world) if world else []:
        k, v = item.split("=", 1)
        dest = tuple(k.split("."))
        _put(raw, sources, dest, _value(v, dest, f"--world {world}"), f"--world {world}")
    for item in overrides or []:
        if "=" not in item:
            raise ConfigError(f"--set {item}: expected SECTION.KEY=VALUE, e.g. --set vehicle_io.watchdog_s=0.5")
        k, v = item.split("=", 1)
        dest = tuple(k.split("."))
        if not all(dest):
            raise ConfigError(f"--set {item}: {k!r} is not a setting name (SECTION.KEY)")
        _put(raw, sources, dest, _value(v, dest, f"--set {item}"), f"--set {item}")
    cfg = validate(raw, sources)
    if not cfg["zenoh"].get("router"):
        from_file = _file_endpoint(cfg["zenoh"].get("config_file"))
        cfg["zenoh"]["router"] = from_file or DEFAULT_ROUTER
        if from_file:
            sources["zenoh.router"] = f"zenoh.config_file {cfg['zenoh']['config_file']}"
    return Resolved(cfg, sources)


def validate(raw: dict, sources: dict[str, str] | None = None) -> dict:
    """Raw settings (nested dicts) checked against the schema: the complete settings, or ConfigError."""
    return _as_dicts(_settings(raw, sources or {}))


def _settings(raw: dict, sources: dict[str, str], cls: type = Settings, where: tuple[str, ...] = ()) -> Any:
    if bad := problems(raw, sources, cls, where):
        raise ConfigError(*bad)
    try:
        return msgspec.convert(raw, cls, strict=True)
    except msgspec.ValidationError as e:  # each value is right: a rule between them is broken
        raise ConfigError(mismatch(e, sources, where)) from None


def section(path: str, values: dict, source: str) -> Any:
    """One section's values checked by themselves, as in a whole config (the section's defaults for
    the rest, no rule with other sections): its Struct, e.g. a PolicySettings for "control.policy";
    ConfigError names `source` and each bad key."""
    parts = tuple(path.split("."))
    cls = section_type(parts)
    if not isinstance(values, dict):
        raise ConfigError(f"{source}: {path} is a section, a mapping of settings, got {values!r}")
    return _settings(values, {".".join((*parts, str(k))): source for k in values}, cls, parts)


def load(path: str | None = None, overrides: list[str] | None = None, env=None) -> dict:
    """The validated settings as nested dicts (resolve() also says where each value came from)."""
    return resolve(path, overrides, env).cfg


def _file_endpoint(path: str | None) -> str | None:
    """The first connect endpoint of a Zenoh client config file (JSON5), so its TLS endpoint is the
    one used unless --router says otherwise."""
    if not path:
        return None
    import zenoh  # here, not at the top: the config tools that never open a session stay light

    try:
        listed = json.loads(zenoh.Config.from_file(path).get_json("connect/endpoints"))
    except Exception as e:  # zenoh raises its own error type for unreadable and invalid files alike
        raise ConfigError(f"zenoh.config_file {path}: not a Zenoh config it can open "
                          f"({' '.join(str(e).split(' at ')[0].split())})") from None
    listed = listed.get("client") if isinstance(listed, dict) else listed
    return listed[0] if listed else None


def add_arguments(parser: argparse.ArgumentParser, router: bool | str = True) -> None:
    """The options every process shares. router: False leaves --router out (a command that starts its
    own router on a free port), a string is its help text."""
    parser.add_argument("--config", metavar="FILE",
                        help="YAML config file (default: $SKYSERVO_CONFIG, else the built-in defaults)")
    parser.add_argument("--vehicle-id", dest="vehicle_id", metavar="ID",
                        help=f"vehicle id in key expressions (default: $SKYSERVO_VEHICLE, else {DEFAULTS['vehicle']})")
    if router:
        parser.add_argument("--router", metavar="ENDPOINT", help=router if isinstance(router, str) else
                            f"Zenoh router endpoint (default: $SKYSERVO_ROUTER, else the --zenoh-config file's, else "
                            f"{DEFAULT_ROUTER})")
    parser.add_argument("--zenoh-config", dest="zenoh_config", metavar="FILE",
                        help="this process's Zenoh client config, e.g. DIR/control.json5 from `skyservo secrets "
                        "init` (TLS certificate, password; its endpoint unless --router) (default: $ZENOH_CONFIG)")
    parser.add_argument("--timing", choices=["lockstep", "realtime"],
                        help=f"time base (default: $SKYSERVO_TIMING, else {DEFAULTS['timing']['mode']})")
    parser.add_argument("--world", choices=list(WORLDS), help="the simulated world's preset: wind, gusts, the "
                        "state estimate's errors, on the rigid airframe (docs/world.md); a --set still wins")
    parser.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                        help="override one config value (repeatable), e.g. --set vehicle_io.watchdog_s=0.5 or "
                        "--set control.policy.cruise_speed=1.5")


def from_args(args: argparse.Namespace) -> dict:
    """The validated settings for add_arguments' options."""
    return resolve_args(args).cfg


def resolve_args(args: argparse.Namespace) -> Resolved:
    """The settings for add_arguments' options, with where each value came from."""
    sets = list(args.set)
    if args.vehicle_id:
        sets.append(f"vehicle={args.vehicle_id}")
    if getattr(args, "router", None):
        sets.append(f"zenoh.router={args.router}")
    if getattr(args, "secure", None):
        sets.append(f"zenoh.secrets={args.secure}")
    if getattr(args, "zenoh_config", None):
        sets.append(f"zenoh.config_file={args.zenoh_config}")
    if args.timing:
        sets.append(f"timing.mode={args.timing}")
    return resolve(args.config, sets, world=getattr(args, "world", None))
