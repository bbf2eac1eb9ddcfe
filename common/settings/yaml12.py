"""YAML 1.2 for every file and text value skyservo reads: config files, --set values, scene files."""
from __future__ import annotations

import math
import re
from typing import IO

import yaml

_CORE = ("tag:yaml.org,2002:bool", "tag:yaml.org,2002:int", "tag:yaml.org,2002:float",
         "tag:yaml.org,2002:timestamp", "tag:yaml.org,2002:value")


class Yaml12Loader(yaml.SafeLoader):
    """yaml.SafeLoader with the YAML 1.2 core schema's plain scalars instead of YAML 1.1's.

    PyYAML resolves YAML 1.1, where `1e1` and `1E-3` are strings and `yes`, `on`, `010` (octal),
    `1:20` (sexagesimal) and `2001-12-14` (a date) are not what most people mean. Here, as in
    YAML 1.2 (and JSON): a number is `[-+]?(.digits|digits[.digits])([eE][-+]?digits)?`, `.inf`,
    `.nan`, `0o17` or `0x1F`; a boolean is true or false; everything else is a string. Config
    files, --set values and scene files all read through this one class.
    """

    yaml_implicit_resolvers = {ch: [(tag, rx) for tag, rx in rs if tag not in _CORE]
                               for ch, rs in yaml.SafeLoader.yaml_implicit_resolvers.items()}

    def _int12(self, node):
        v = self.construct_scalar(node)
        try:
            if v[:2] in ("0o", "0x"):
                return int(v[2:], 8 if v[1] == "o" else 16)
            return int(v, 10)
        except ValueError:
            raise yaml.constructor.ConstructorError(None, None, f"not an integer: {v!r}", node.start_mark) from None

    def _float12(self, node):
        v = self.construct_scalar(node)
        low = v.lower()
        if low.lstrip("+-") == ".inf":
            return -math.inf if low.startswith("-") else math.inf
        if low == ".nan":
            return math.nan
        try:
            return float(v)
        except ValueError:
            raise yaml.constructor.ConstructorError(None, None, f"not a number: {v!r}", node.start_mark) from None


Yaml12Loader.add_implicit_resolver("tag:yaml.org,2002:bool", re.compile(r"^(?:true|True|TRUE|false|False|FALSE)$"),
                                   list("tTfF"))
Yaml12Loader.add_implicit_resolver("tag:yaml.org,2002:int", re.compile(r"^(?:[-+]?[0-9]+|0o[0-7]+|0x[0-9a-fA-F]+)$"),
                                   list("-+0123456789"))  # before float: `10` is an int
Yaml12Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^(?:[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?"
               r"|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$"),
    list("-+0123456789."))
Yaml12Loader.add_constructor("tag:yaml.org,2002:int", Yaml12Loader._int12)
Yaml12Loader.add_constructor("tag:yaml.org,2002:float", Yaml12Loader._float12)


def yaml_load(text: str | IO[str]):
    """Parse YAML text with the YAML 1.2 core schema (Yaml12Loader); raises yaml.YAMLError."""
    return yaml.load(text, Loader=Yaml12Loader)  # noqa: S506  (a SafeLoader subclass)


def yaml_problem(e: yaml.YAMLError) -> str:
    """A YAML error on one line: 'line L, column C: problem'."""
    mark = getattr(e, "problem_mark", None)
    problem = getattr(e, "problem", None) or str(e)
    where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
    return " ".join(f"{where}{problem}".split())
