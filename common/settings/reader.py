"""Strict YAML reading: every error names the file and the field (or the flag).

A ``ConfigError`` prints as one line, ``FILE: FIELD: what is wrong``; the
command-line programs turn it into exit code 2.  This module reads the YAML (a key given
twice is refused, YAML would keep the last one silently; so is a number too long for any
field) and finds the shipped files; ``common.settings.schema`` checks what was read (unknown
keys, types, bounds, nulls).

The shipped configs and scenarios (``config/``) are package data: ``common/settings/config``
is a link to the repository's ``config/`` (a wheel holds a copy), so that a console script
finds its defaults from any directory (``find``).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import yaml

EXIT_CONFIG = 2
MAX_MAGNITUDE = 2 ** 63  # no field needs a larger number; past it a float would overflow


class ConfigError(Exception):
    def __init__(self, path: str | Path, field: str, message: str) -> None:
        self.path = str(path)
        self.field = field
        self.message = message
        super().__init__(f"{self.path}: {field}: {message}" if field else f"{self.path}: {message}")


def output_dir(path: str | Path, flag: str = "--out") -> Path:
    """A command's output directory, created with its parents; ConfigError naming ``flag``
    when it cannot be (a file in its place, no permission, a read-only file system)."""
    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError("command line", flag, f"cannot create the directory {out}: {exc.strerror or exc}") from None
    return out


class _Loader(getattr(yaml, "CSafeLoader", yaml.SafeLoader)):  # type: ignore[misc]
    """YAML 1.1 reads ``1e-3`` as a string (it wants ``1.0e-3``); the 1.2 float form is
    what people type, so it is read as a number here.  libyaml's parser where PyYAML has it
    (a tenth of the pure-Python parser's time; the same constructor and resolvers)."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
                |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
                |\.[0-9_]+(?:[eE][-+][0-9]+)?
                |[-+]?\.(?:inf|Inf|INF)
                |\.(?:nan|NaN|NAN))$""", re.X),
    list("-+0123456789."))


PACKAGED = Path(__file__).resolve().parent / "config"
"""The shipped configs and scenarios (package data; in a source tree, the repository's config/)."""


def find(path: str | Path) -> Path:
    """A config or scenario file: ``path`` as given, against the working directory; where no
    such file is there, the shipped one it names (``config/master.yaml``,
    ``config/scenarios/paper.yaml``), so that the defaults and the documented paths work from
    any directory.  Anything else is handed back as given (to be reported as not found)."""
    p = Path(path)
    if p.is_absolute() or p.exists():
        return p
    parts = p.parts
    if parts and parts[0] == "config" and (PACKAGED.joinpath(*parts[1:])).is_file():
        return PACKAGED.joinpath(*parts[1:])
    return p


def load_yaml(path: str | Path) -> dict[str, Any]:
    p = find(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(p, "", "file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(p, "", f"cannot read: {exc}") from None
    loader = _Loader(text)
    try:
        node = loader.get_single_node()
        if node is not None:
            _no_duplicate_keys(p, node, "")
        data = loader.construct_document(node) if node is not None else None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise ConfigError(p, "", f"not valid YAML{where}") from None
    except ValueError as exc:  # a number Python will not read from text (more than 4300 digits)
        raise ConfigError(p, "", f"a value that cannot be read: {str(exc).splitlines()[0]}") from None
    finally:
        loader.dispose()
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(p, "", f"top level must be a mapping, got {type(data).__name__}")
    return data


_NUMBER_TAGS = ("tag:yaml.org,2002:int", "tag:yaml.org,2002:float")
MAX_NUMBER_CHARS = 40  # a 64-bit integer has 20 digits, a float64 17 significant ones


def _no_duplicate_keys(path: Path, node: yaml.Node, prefix: str) -> None:
    """A key given twice in one mapping is refused, naming it (YAML would keep the last);
    so is a number too long to be any field's (read, a 5000-digit one would raise)."""
    if isinstance(node, yaml.ScalarNode):
        if node.tag in _NUMBER_TAGS and len(node.value) > MAX_NUMBER_CHARS:
            raise ConfigError(path, prefix or "(top)", f"a number of {len(node.value)} characters: too large")
    elif isinstance(node, yaml.MappingNode):
        seen: dict[object, int] = {}
        for k, v in node.value:
            key = k.value if isinstance(k, yaml.ScalarNode) else None
            name = f"{prefix}.{key}" if prefix else str(key)
            if key is not None:
                if key in seen:
                    raise ConfigError(path, name, f"given twice (lines {seen[key] + 1} and {k.start_mark.line + 1})")
                seen[key] = k.start_mark.line
            _no_duplicate_keys(path, v, name)
    elif isinstance(node, yaml.SequenceNode):
        for i, v in enumerate(node.value):
            _no_duplicate_keys(path, v, f"{prefix}[{i}]")
