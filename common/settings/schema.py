"""The settings' schemas on msgspec: frozen Structs that refuse unknown keys, converted strictly
(a bool is not a number, a string not a number, a fraction not an integer), their errors
turned into the one line ``FILE: FIELD: message``.

A schema's field default is the setting's only default: the loaders, ``docs/config.md``
(checked against the schemas by ``tests/test_settings_schema.py``) and the console scripts'
``--help`` (``help_default``) all read it from the Struct.  msgspec rather than pydantic:
its import and first conversion cost some 10 ms of a command that runs a 45 s scenario in
under a second, pydantic's some 100 (docs/config.md, "why msgspec").
"""

from __future__ import annotations

import functools
import math
import re
import types
import typing
from typing import Any, Mapping, Sequence, TypeVar

import msgspec

from .reader import MAX_MAGNITUDE, ConfigError

S = TypeVar("S")
St = TypeVar("St", bound=msgspec.Struct)
OVERLAY_SOURCE = "command line"


class Schema(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """A settings section: frozen, unknown keys refused (subclasses inherit both)."""


def _field_name(prefix: str, parts: Sequence[str | int]) -> str:
    out = prefix
    for p in parts:
        out = f"{out}[{p}]" if isinstance(p, int) else (f"{out}.{p}" if out else str(p))
    return out


class Origin:
    """Where a section's keys came from: its file (``source``, under ``prefix``), or the command
    line's flags laid over it (``overlaid``, named by ``names``); errors found after conversion
    (a HOST:PORT that does not parse, a CPU not available) name the right one."""

    def __init__(self, source: str, prefix: str = "", overlaid: Sequence[str] = (),
                 names: Mapping[str, str] | None = None) -> None:
        self.source = str(source)
        self.prefix = prefix
        self.overlaid = frozenset(overlaid)
        self.names = dict(names or {})

    def where(self, parts: Sequence[str | int]) -> tuple[str, str]:
        if parts and parts[0] in self.overlaid:
            head = str(parts[0])
            return OVERLAY_SOURCE, _field_name(self.names.get(head, head), parts[1:])
        return self.source, _field_name(self.prefix, parts)

    def error(self, key: str, message: str) -> ConfigError:
        """``key``: a field of this section, with an index if any (``outages[1]``)."""
        m = re.fullmatch(r"([^\[]+)((?:\[\d+\])*)", key)
        parts: list[str | int] = [key]
        if m:
            parts = [m[1], *(int(i) for i in re.findall(r"\[(\d+)\]", m[2]))]
        return ConfigError(*self.where(parts), message)


def convert(data: Any, schema: type[S], source: str, prefix: str = "",
            names: Mapping[str, str] | None = None) -> S:
    """``data`` (a YAML mapping, or a dict built by a program) as ``schema``; a ConfigError
    naming ``source`` and the field on any error.  ``names``: the data are the command line's
    flags, keys to flags (the error names the flag and ``command line``)."""
    origin = Origin(source, prefix, tuple(data) if names is not None and isinstance(data, dict) else (), names)
    _check_numbers(data, [], origin)
    try:
        return msgspec.convert(data, schema, strict=True)
    except msgspec.ValidationError as exc:
        raise _config_error(str(exc), data, schema, origin) from None


def overlay(base: St, flags: Mapping[str, Any], names: Mapping[str, str]) -> tuple[St, Origin | None]:
    """``base`` with the command line's values laid over it (None: not given), checked by
    ``base``'s own schema, and which keys they were."""
    given = {k: v for k, v in flags.items() if v is not None}
    if not given:
        return base, None
    checked = convert(given, type(base), OVERLAY_SOURCE, names=names)
    return msgspec.structs.replace(base, **{k: getattr(checked, k) for k in given}), \
        Origin(OVERLAY_SOURCE, "", tuple(given), names)


def _check_numbers(value: Any, parts: list[str | int], origin: Origin) -> None:
    """No field takes a non-finite number or an integer past 63 bits: refused wherever they are."""
    if isinstance(value, bool):
        return
    if isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(*origin.where(parts), f"must be finite, got {value!r}")
    if isinstance(value, int) and not -MAX_MAGNITUDE < value < MAX_MAGNITUDE:
        raise ConfigError(*origin.where(parts), f"too large ({value.bit_length()} bits; at most 63)")
    if isinstance(value, dict):
        for k, v in value.items():
            _check_numbers(v, [*parts, str(k)], origin)
    elif isinstance(value, (list, tuple)):
        for i, v in enumerate(value):
            _check_numbers(v, [*parts, i], origin)


_AT = re.compile(r"(?P<msg>.*?)(?: - at `\$(?P<path>[^`]*)`)?", re.S)
_TOKEN = re.compile(r"\.([^.\[]+)|\[(\d+)\]")


def _config_error(text: str, data: Any, schema: Any, origin: Origin) -> ConfigError:
    m = _AT.fullmatch(text)
    msg, path = (m["msg"], m["path"] or "") if m else (text, "")
    parts: list[str | int] = [t[0] if t[0] else int(t[1]) for t in _TOKEN.findall(path)]
    if u := re.fullmatch(r"Object contains unknown field `(.*)`", msg):
        return ConfigError(*origin.where([*parts, u[1]]), "unknown field")
    if u := re.fullmatch(r"Object missing required field `(.*)`", msg):
        return ConfigError(*origin.where([*parts, u[1]]), "missing")
    kind = _type_at(schema, parts)
    if (u := re.fullmatch(r"(\w+)((?:\[\d+\])*): (.*)", msg, re.S)) and isinstance(kind, type) \
            and issubclass(kind, msgspec.Struct) and u[1] in _fields(kind):
        # a __post_init__'s ValueError("KEY: ..."): the struct's field KEY
        return ConfigError(*origin.where([*parts, u[1], *(int(i) for i in re.findall(r"\d+", u[2]))]), u[3])
    return ConfigError(*origin.where(parts), _say(msg, _value_at(data, parts), kind))


def _value_at(data: Any, parts: Sequence[str | int]) -> Any:
    for p in parts:
        try:
            data = data[p]
        except (KeyError, IndexError, TypeError):
            return None
    return data


def _say(msg: str, value: Any, kind: Any) -> str:
    """msgspec's message in the words of the file's reader."""
    if msg.endswith("got `null`"):
        return "must not be null (remove the line to get the default)"
    if m := re.fullmatch(r"Expected `(\w+)`(?: \| `\w+`)*, got `\w+`", msg):
        want = m[1]
        if want == "int" and isinstance(value, float):
            return f"must be an integer, got {value!r}"
        return {"int": f"must be an integer, got {value!r}", "float": f"must be a number, got {value!r}",
                "bool": f"must be true or false, got {value!r}", "str": f"must be a string, got {value!r}",
                "object": f"must be a mapping, got {type(value).__name__}",
                "array": f"must be a list, got {value!r}"}.get(want, f"{msg}: got {value!r}")
    if m := re.fullmatch(r"Expected `array` of length (\d+), got \d+", msg):
        return f"must be a list of {m[1]} values, got {value!r}"
    if m := re.fullmatch(r"Expected `array` of length >= (\d+), got \d+", msg):
        return f"needs at least {m[1]} entr{'y' if m[1] == '1' else 'ies'}"
    if m := re.fullmatch(r"Expected `(?:int|float)` (>=|>|<=|<) (\S+)", msg):
        op, bound = m[1], float(m[2])
        if bound == 0 and op == ">":
            return f"must be positive, got {value!r}"
        if bound == 0 and op == ">=":
            return f"must not be negative, got {value!r}"
        return f"must be {op} {bound:g}, got {value!r}"
    if msg.startswith(("Invalid enum value", "Invalid value")):
        choices = [str(c) for c in typing.get_args(kind)] if typing.get_origin(kind) is typing.Literal else []
        return f"must be one of {', '.join(choices)}; got {value!r}" if choices else f"not a choice: {value!r}"
    return msg


def _strip(kind: Any) -> Any:
    """The type under Annotated, and the one of an optional (``X | None``, ``X | UnsetType``)."""
    while True:
        origin = typing.get_origin(kind)
        if origin is typing.Annotated:
            kind = typing.get_args(kind)[0]
        elif origin in (typing.Union, types.UnionType):
            rest = [a for a in typing.get_args(kind) if a not in (type(None), msgspec.UnsetType)]
            if len(rest) != 1:
                return kind
            kind = rest[0]
        else:
            return kind


def _type_at(schema: Any, parts: Sequence[str | int]) -> Any:
    """The declared type of the field at ``parts`` (for the choices of a Literal), or None."""
    kind = schema
    for p in parts:
        kind = _strip(kind)
        if isinstance(kind, type) and issubclass(kind, msgspec.Struct):
            hints = {k: f.type for k, f in _fields(kind).items()}
            if p not in hints:
                return None
            kind = hints[p]
        elif typing.get_origin(kind) in (tuple, list):
            args = typing.get_args(kind)
            kind = args[0] if len(args) == 2 and args[1] is Ellipsis or typing.get_origin(kind) is list else \
                (args[p] if isinstance(p, int) and p < len(args) else None)
        elif typing.get_origin(kind) is dict:
            kind = typing.get_args(kind)[1]
        else:
            return None
    return _strip(kind)


@functools.lru_cache(maxsize=None)
def _fields(schema: type) -> dict[str, msgspec.structs.FieldInfo]:
    """A schema's fields by key (msgspec resolves the annotations anew at each call: some ms)."""
    return {f.encode_name: f for f in msgspec.structs.fields(schema)}


def field_info(schema: type, name: str) -> msgspec.structs.FieldInfo:
    try:
        return _fields(schema)[name]
    except KeyError:
        raise KeyError(f"{schema.__name__} has no field {name!r}") from None


def default_of(schema: type, name: str) -> Any:
    """A field's default, as the schema declares it (the one place it is written).  Read from
    the Struct's own tables, which cost nothing, rather than ``msgspec.structs.fields``, which
    resolves every annotation (the result classes' defaults are read at import)."""
    names: tuple[str, ...] = getattr(schema, "__struct_fields__")
    defaults: tuple[Any, ...] = getattr(schema, "__struct_defaults__")
    if name not in names:
        raise KeyError(f"{schema.__name__} has no field {name!r}")
    i = names.index(name) - (len(names) - len(defaults))
    if i < 0 or defaults[i] is msgspec.NODEFAULT:
        raise KeyError(f"{schema.__name__}.{name} has no default (required)")
    d = defaults[i]
    return d.factory() if type(d).__name__ == "Factory" else d


def description(schema: type, name: str) -> str:
    """A field's ``Meta(description=...)``, or ''."""
    kind = field_info(schema, name).type
    if typing.get_origin(kind) is typing.Annotated:
        for meta in typing.get_args(kind)[1:]:
            if isinstance(meta, msgspec.Meta) and meta.description:
                return meta.description
    return ""


def shown(value: Any) -> str:
    """A default as the YAML would write it (for --help and docs/config.md)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if value is None:
        return "null"
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, tuple):
        return "[" + ", ".join(shown(v) for v in value) + "]"
    return str(value)


def help_default(schema: type, name: str, text: str | None = None) -> str:
    """A flag's help from the schema: the field's description (or ``text``) and its default."""
    return f"{text if text is not None else description(schema, name)} (default {shown(default_of(schema, name))})"


REQUIRED = "(required)"


def keys(schema: type, prefix: str = "") -> dict[str, Any]:
    """Every key of ``schema`` (dotted, nested sections walked) and its default (``REQUIRED``
    where it has none, ``msgspec.UNSET`` where another setting gives it): what docs/config.md
    documents."""
    out: dict[str, Any] = {}
    for f in _fields(schema).values():
        name = f"{prefix}.{f.encode_name}" if prefix else f.encode_name
        kind = _strip(f.type)
        if isinstance(kind, type) and issubclass(kind, msgspec.Struct):
            out.update(keys(kind, name))
        elif f.default is msgspec.NODEFAULT and f.default_factory is msgspec.NODEFAULT:
            out[name] = REQUIRED
        else:
            out[name] = default_of(schema, f.encode_name)
    return out
