"""Strict YAML reading: every error names the file and the field (or the flag).

A ``ConfigError`` prints as one line, ``FILE: FIELD: what is wrong``; the
command-line programs turn it into exit code 2.  Unknown keys are errors, so a
typo never silently falls back to a default; so are a key given twice (YAML would keep
the last one silently), a null where a value or a section is expected (null is a value
only where the documented default is null), a fraction where an integer is expected
and a number too large for any field.
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any, Sequence

import yaml

EXIT_CONFIG = 2
_REQUIRED = object()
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


def load_yaml(path: str | Path) -> dict[str, Any]:
    p = Path(path)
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


class Section:
    """A mapping being read; tracks which keys were used to reject unknown ones."""

    def __init__(self, data: dict[str, Any], path: str | Path, prefix: str = "",
                 overlay: dict[str, Any] | None = None, overlay_names: dict[str, str] | None = None,
                 overlay_path: str = "command line") -> None:
        """``overlay``: values laid over ``data`` (the command line's flags over a YAML
        section), checked by the same rules; an error about one names ``overlay_path``
        and the flag from ``overlay_names`` instead of the file and the key."""
        if not isinstance(data, dict):
            raise ConfigError(path, prefix or "(top)", f"must be a mapping, got {type(data).__name__}")
        self.data = data
        self.path = path
        self.prefix = prefix
        self._used: set[str] = set()
        self._overlay = {k: v for k, v in (overlay or {}).items() if v is not None}
        self._overlay_names = overlay_names or {}
        self._overlay_path = overlay_path
        self._from_overlay: set[str] = set()

    def field(self, key: str) -> str:
        return f"{self.prefix}.{key}" if self.prefix else key

    def error(self, key: str, message: str) -> ConfigError:
        base = key.split("[", 1)[0]
        if base in self._from_overlay:
            return ConfigError(self._overlay_path, self._overlay_names.get(base, base) + key[len(base):], message)
        return ConfigError(self.path, self.field(key), message)

    def has(self, key: str) -> bool:
        return key in self.data or key in self._overlay

    def _get(self, key: str, default: Any) -> Any:
        self._used.add(key)
        if key in self._overlay:
            self._from_overlay.add(key)
            return self._overlay[key]
        if key not in self.data:
            if default is _REQUIRED:
                raise self.error(key, "missing")
            return default
        v = self.data[key]
        if v is None and default is not None:
            # null is a value only where the default is null: elsewhere it would silently
            # mean the default, which the file's reader cannot tell from a typo
            raise self.error(key, "must not be null (remove the line to get the default)")
        return v

    def number(self, key: str, default: Any = _REQUIRED, *, positive: bool = False,
               nonneg: bool = False, minimum: float | None = None, maximum: float | None = None,
               integer: bool = False) -> Any:
        v = self._get(key, default)
        if v is None and default is None:
            return None  # an optional number, absent or null
        return self._check_number(key, v, positive, nonneg, minimum, maximum, integer)

    def _check_number(self, key: str, v: Any, positive: bool, nonneg: bool,
                      minimum: float | None, maximum: float | None, integer: bool) -> Any:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.error(key, f"must be a number, got {v!r}")
        if isinstance(v, int) and not -MAX_MAGNITUDE < v < MAX_MAGNITUDE:
            raise self.error(key, f"too large ({v.bit_length()} bits; at most 63)")
        if not math.isfinite(v):
            raise self.error(key, f"must be finite, got {v!r}")
        if integer and int(v) != v:
            raise self.error(key, f"must be an integer, got {v!r}")
        if positive and v <= 0:
            raise self.error(key, f"must be positive, got {v!r}")
        if nonneg and v < 0:
            raise self.error(key, f"must not be negative, got {v!r}")
        if minimum is not None and v < minimum:
            raise self.error(key, f"must be >= {minimum}, got {v!r}")
        if maximum is not None and v > maximum:
            raise self.error(key, f"must be <= {maximum}, got {v!r}")
        return int(v) if integer else float(v)

    def vector(self, key: str, n: int = 3, default: Any = _REQUIRED, *, positive: bool = False,
               nonneg: bool = False, maximum: float | None = None) -> tuple[float, ...]:
        v = self._get(key, default)
        if not isinstance(v, (list, tuple)) or len(v) != n:
            raise self.error(key, f"must be a list of {n} numbers, got {v!r}")
        out = []
        for i, x in enumerate(v):
            out.append(self._check_number(f"{key}[{i}]", x, positive, nonneg, None, maximum, False))
        return tuple(out)

    def string(self, key: str, default: Any = _REQUIRED, choices: Sequence[str] | None = None) -> str:
        v = self._get(key, default)
        if v is None:
            return v  # an explicit null default
        if not isinstance(v, str):
            raise self.error(key, f"must be a string, got {v!r}")
        if choices is not None and v not in choices:
            raise self.error(key, f"must be one of {', '.join(choices)}; got {v!r}")
        return v

    def boolean(self, key: str, default: Any = _REQUIRED) -> bool:
        v = self._get(key, default)
        if not isinstance(v, bool):
            raise self.error(key, f"must be true or false, got {v!r}")
        return v

    def hostport(self, key: str, default: str) -> tuple[str, int]:
        """``HOST:PORT`` (an IPv6 host in brackets or not): the host and the port, 1..65535."""
        text = self.string(key, default)
        if ":" not in text:
            raise self.error(key, f"must be HOST:PORT, got {text!r}")
        host, _, port = text.rpartition(":")
        host = host.strip("[]")
        try:
            p = int(port)
        except ValueError:
            raise self.error(key, f"port must be an integer, got {port!r}") from None
        if not 0 < p < 65536:
            raise self.error(key, f"port must be 1..65535, got {p}")
        if not host:
            raise self.error(key, "host is empty")
        return host, p

    def section(self, key: str, default_empty: bool = True) -> "Section":
        v = self._get(key, {} if default_empty else _REQUIRED)
        if not isinstance(v, dict):
            raise self.error(key, f"must be a mapping, got {type(v).__name__}")
        return Section(v, self.path, self.field(key))

    def items(self, key: str, default_empty: bool = True) -> list["Section"]:
        v = self._get(key, [] if default_empty else _REQUIRED)
        if not isinstance(v, list):
            raise self.error(key, f"must be a list, got {type(v).__name__}")
        out = []
        for i, item in enumerate(v):
            if not isinstance(item, dict):
                raise self.error(f"{key}[{i}]", f"must be a mapping, got {type(item).__name__}")
            out.append(Section(item, self.path, self.field(f"{key}[{i}]")))
        return out

    def raw_list(self, key: str, default: Any = _REQUIRED) -> list:
        v = self._get(key, default)
        if not isinstance(v, list):
            raise self.error(key, f"must be a list, got {type(v).__name__}")
        return v

    def done(self) -> None:
        unknown = sorted(set(self.data) - self._used)
        if unknown:
            raise self.error(unknown[0], "unknown field")
