"""Config machinery shared by every command: typed frozen dataclasses whose fields carry their
own documentation, allowed range and source; loading from TOML; ``key=value`` overrides;
validation with one-line errors; and writing the resolved config back as TOML.

A config class declares its fields with :func:`setting`. Nested configs (e.g. the channel inside
the scenario) are fields whose default is another config dataclass; their keys are dotted
(``channel.threshold_db``) on the command line and TOML tables in files.
"""

from __future__ import annotations

import dataclasses
import math
import stat
import tomllib
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any, TypeVar, get_type_hints

import tomli_w

T = TypeVar("T")


class UserInputError(ValueError):
    """Bad input from the user (config, option, file). Commands print it on one line, exit 2."""


def setting(
    default: Any,
    doc: str,
    *,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
    choices: Iterable[str] | None = None,
    source: str = "ours",
    acts_with: tuple[Callable[[Any], bool], str] | None = None,
) -> Any:
    """A config field with its documentation, allowed range or choices, and source.
    ``acts_with``: (whether the field acts in this config, the setting that makes it act):
    the one rule for inert options, that a value other than the default where the field does
    nothing is refused, naming that setting (:func:`validate`)."""
    meta = {
        "doc": doc,
        "lo": lo,
        "hi": hi,
        "lo_open": lo_open,
        # a mapping (a registry) stays live: an entry registered later is a choice too
        "choices": (choices if isinstance(choices, Mapping) or choices is None
                    else tuple(choices)),
        "source": source,
        "acts_with": acts_with,
    }
    if dataclasses.is_dataclass(default):
        return dataclasses.field(default_factory=lambda: default, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def allowed_text(f: dataclasses.Field) -> str:
    """Human description of the values a field accepts, e.g. ``[0, 1000]`` or ``one of a, b``."""
    m = f.metadata
    if m.get("choices"):
        return "one of " + ", ".join(m["choices"])
    if isinstance(f.default, str):
        return "any text"
    if isinstance(f.default, bool):
        return "true or false"
    lo, hi = m.get("lo"), m.get("hi")
    left = "(" if m.get("lo_open") else "["
    lo_s = "-inf" if lo is None else _number(lo)
    hi_s = "inf" if hi is None else _number(hi)
    return f"{left}{lo_s}, {hi_s}]"


def _number(v: float) -> str:
    """A bound as the user types it: an integer in full (2**63 - 1, not 9.22337e+18)."""
    return str(v) if isinstance(v, int) else f"{v:g}"


def _check_value(name: str, f: dataclasses.Field, value: Any) -> None:
    m = f.metadata
    if m.get("choices") is not None and value not in m["choices"]:
        raise UserInputError(f"{name} = {value!r} is not allowed: expected {allowed_text(f)}")
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        lo, hi = m.get("lo"), m.get("hi")
        bad = not math.isfinite(value)
        bad |= lo is not None and (value <= lo if m.get("lo_open") else value < lo)
        bad |= hi is not None and value > hi
        if bad:
            raise UserInputError(f"{name} = {value!r} is out of range: allowed {allowed_text(f)}")


def _coerce(name: str, typ: Any, value: Any) -> Any:
    """Convert a TOML or command-line value to the field's type, or fail with a clear message."""
    try:
        if typ is bool:
            if isinstance(value, bool):
                return value
            if isinstance(value, str) and value.lower() in {"true", "1", "yes", "false", "0", "no"}:
                return value.lower() in {"true", "1", "yes"}
            raise ValueError
        if typ is int:
            if isinstance(value, bool) or (isinstance(value, float) and not value.is_integer()):
                raise ValueError
            return int(value) if not isinstance(value, str) else int(value, 10)
        if typ is float:
            if isinstance(value, bool):
                raise ValueError
            # + 0.0 makes a negative zero zero: -0.0 passes a range [0, ...] check and then
            # fails where its sign matters (numpy's uniform(0, -0.0) refuses high < low)
            return float(value) + 0.0
        if typ is str:
            if not isinstance(value, str):
                raise ValueError
            return value
    except (TypeError, ValueError):
        tname = getattr(typ, "__name__", str(typ))
        raise UserInputError(f"{name} = {value!r} is not a valid {tname}") from None
    return value


def _fields(cls: type) -> dict[str, tuple[dataclasses.Field, Any]]:
    hints = get_type_hints(cls)
    return {f.name: (f, hints[f.name]) for f in dataclasses.fields(cls)}


def from_mapping(cls: type[T], data: Mapping[str, Any], prefix: str = "") -> T:
    """Build ``cls`` from a (possibly nested) mapping; unknown keys and bad values are errors."""
    fields = _fields(cls)
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        name = prefix + key
        if key not in fields:
            known = ", ".join(sorted(fields))
            raise UserInputError(f"unknown config key {name!r}: known keys are {known}")
        f, typ = fields[key]
        if dataclasses.is_dataclass(typ):
            if not isinstance(value, Mapping):
                raise UserInputError(f"{name} must be a table of settings, got {value!r}")
            kwargs[key] = from_mapping(typ, value, prefix=name + ".")
        else:
            kwargs[key] = _coerce(name, typ, value)
    try:
        return cls(**kwargs)  # validated by the class's __post_init__ (see Validated)
    except UserInputError as exc:  # a check() that names its table already keeps its name
        msg = str(exc)
        raise UserInputError(msg if msg.startswith(prefix) else prefix + msg) from None


def validate(obj: Any, prefix: str = "") -> None:
    """Check every field against its range; then the class's own cross-field ``check()``."""
    for name, (f, typ) in _fields(type(obj)).items():
        value = getattr(obj, name)
        if dataclasses.is_dataclass(typ):
            validate(value, prefix + name + ".")
        else:
            _check_value(prefix + name, f, value)
    check = getattr(obj, "check", None)
    if callable(check):
        check()
    check_inert(obj, prefix)


def check_inert(obj: Any, prefix: str = "") -> None:
    """Refuse a field set (other than its default) where it does nothing: one line naming the
    setting that would make it act (``setting(acts_with=...)``)."""
    for f in dataclasses.fields(obj):
        acts = f.metadata.get("acts_with")
        value = getattr(obj, f.name)
        if acts is None or f.default is dataclasses.MISSING or value == f.default:
            continue
        active, needs = acts
        if not active(obj):
            raise UserInputError(f"{prefix}{f.name} = {value!r} does nothing here: it acts"
                                 f" only with {needs}")


class Validated:
    """Mixin for frozen config dataclasses: every instance is range-checked when it is made,
    so a bad value fails at construction whether it came from TOML, the command line or code."""

    def __post_init__(self) -> None:
        validate(self)


def to_mapping(obj: Any) -> dict[str, Any]:
    return dataclasses.asdict(obj)


def parse_overrides(pairs: Iterable[str]) -> dict[str, Any]:
    """Turn ``["a=1", "channel.b=2"]`` into a nested mapping of strings."""
    flat: dict[str, str] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        key = key.strip()
        if not sep or not key:
            raise UserInputError(f"--set expects key=value, got {pair!r}")
        flat[key] = value.strip()
    return nest(flat, "--set ")


def merge(base: Mapping[str, Any], top: Mapping[str, Any]) -> dict[str, Any]:
    """Deep merge of two nested mappings, ``top`` winning."""
    out = dict(base)
    for k, v in top.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), Mapping):
            out[k] = merge(out[k], v)
        else:
            out[k] = v
    return out


def nest(flat: Mapping[str, Any], where: str = "") -> dict[str, Any]:
    """Dotted keys as nested tables, :func:`flatten`'s inverse: {"a.b": 1} -> {"a": {"b": 1}};
    ``where`` prefixes the error of a key that is both a value and a table."""
    out: dict[str, Any] = {}
    for key, value in flat.items():
        *parents, leaf = key.split(".")
        node = out
        for p in parents:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise UserInputError(f"{where}{key}: {p!r} is a value, not a table")
        node[leaf] = value
    return out


def flatten(table: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested tables as one level of dotted keys: {"a": {"b": 1}} -> {"a.b": 1}."""
    out: dict[str, Any] = {}
    for k, v in table.items():
        if isinstance(v, Mapping):
            out |= flatten(v, f"{prefix}{k}.")
        else:
            out[prefix + k] = v
    return out


def first_difference(ours: Any, theirs: Any) -> tuple[str, Any, Any] | None:
    """(dotted key, our value, theirs) of the first setting, in our order and other than the
    seed, where two settings dataclasses differ (a key they lack counts as None); None if
    they agree. What a run refuses to mix: a policy, a guide or a solution made for another
    scenario."""
    mine, other = flatten(to_mapping(ours)), flatten(to_mapping(theirs))
    for key, value in mine.items():
        if key != "seed" and other.get(key) != value:
            return key, value, other.get(key)
    return None


def check_regular_file(path: str | Path, what: str) -> Path:
    """``path`` as a regular file to read, or one line saying what it is instead: missing, a
    folder, or a FIFO, device or socket (which would block or never end)."""
    p = Path(path)
    try:
        mode = p.stat().st_mode
    except FileNotFoundError:
        raise UserInputError(f"{what} {str(p)!r} does not exist") from None
    except OSError as exc:
        raise UserInputError(f"{what} {str(p)!r} cannot be read: {exc.strerror}") from None
    if stat.S_ISDIR(mode):
        raise UserInputError(f"{what} {str(p)!r} is a folder, not a file")
    if not stat.S_ISREG(mode):
        raise UserInputError(f"{what} {str(p)!r} is not a regular file (a FIFO, device or"
                             " socket): give a file")
    return p


def read_toml(path: str | Path) -> dict[str, Any]:
    p = check_regular_file(path, "config file")
    try:
        # utf-8-sig: a byte-order mark (Windows editors write one) is not TOML's first line
        return tomllib.loads(p.read_text(encoding="utf-8-sig"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise UserInputError(f"config file {str(p)!r} is not valid TOML: {exc}") from None


def load(
    cls: type[T], path: str | Path | None = None, overrides: Iterable[str] = (),
    section: str | None = None,
) -> T:
    """Defaults, then the TOML file (optionally one ``[section]`` of it), then ``key=value``."""
    data: dict[str, Any] = {}
    if path is not None:
        data = read_toml(path)
        if section is not None:
            data = data.get(section, {})
    return from_mapping(cls, merge(data, parse_overrides(overrides)))


def load_with_sections(
    cls: type[T], sections: Mapping[str, type], path: str | Path | None = None,
    overrides: Iterable[str] = (), defaults: Mapping[str, Mapping[str, Any]] | None = None,
    settings: Mapping[str, Any] | None = None,
) -> tuple[T, dict[str, Any]]:
    """Like :func:`load`, for a file whose top level is ``cls`` (e.g. the scenario) and whose
    named tables are other configs (e.g. ``[heuristics]``); ``--set heuristics.x=1`` reaches
    a table. ``defaults`` gives, per table, values beneath the file's and ``--set``'s (e.g. a
    named preset); ``settings``, typed values by dotted key (an experiment cell's, as its TOML
    file gives them), go over the file's and under ``--set``'s. Returns the top-level config
    and a dict of the section configs."""
    data = merge(merge(read_toml(path) if path is not None else {}, nest(settings or {})),
                 parse_overrides(overrides))
    parts = {}
    for name, section_cls in sections.items():
        table = data.pop(name, {})
        if not isinstance(table, Mapping):
            raise UserInputError(f"{name} must be a table of settings, got {table!r}")
        table = merge((defaults or {}).get(name, {}), table)
        parts[name] = from_mapping(section_cls, table, prefix=name + ".")
    check_top_level_keys(cls, sections, data)
    return from_mapping(cls, data), parts


def check_top_level_keys(cls: type, sections: Mapping[str, type], data: Mapping[str, Any]
                         ) -> None:
    """An unknown top-level key: the message lists the top-level keys, the tables (whose keys
    need their prefix, ``heuristics.KEY``), and the prefixed key where a table has it."""
    fields = _fields(cls)
    unknown = sorted(k for k in data if k not in fields)
    if not unknown or not sections:
        return
    key = unknown[0]
    owners = [name for name, section_cls in sections.items() if key in _fields(section_cls)]
    hint = (f" (did you mean {' or '.join(f'{o}.{key}' for o in owners)}?)" if owners else "")
    tables = ", ".join(f"{name}.KEY" for name in sections)
    raise UserInputError(f"unknown config key {key!r}{hint}: known keys are"
                         f" {', '.join(sorted(fields))}; a table's keys take its prefix:"
                         f" {tables}")


def dumps_toml(data: Mapping[str, Any]) -> str:
    """Write a nested mapping of scalars as TOML with a real TOML writer (``tomli-w``): every
    string escaped (newlines and other control characters included) and every key quoted as
    needed, so that what is written reads back, by :func:`read_toml`, as it was."""
    return tomli_w.dumps(_tomlable(data))


def _tomlable(v: Any) -> Any:
    """Tuples as lists and mappings as dicts (what ``tomli-w`` takes)."""
    if isinstance(v, Mapping):
        return {str(k): _tomlable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_tomlable(x) for x in v]
    return v


def describe(cls: type, prefix: str = "") -> list[tuple[str, Any, str]]:
    """(key, default, help) for every field, nested ones dotted: the ``--help`` text."""
    rows = []
    inst = cls()
    for name, (f, typ) in _fields(cls).items():
        if dataclasses.is_dataclass(typ):
            rows += describe(typ, prefix + name + ".")
        else:
            m = f.metadata
            text = f"{m['doc']} Allowed: {allowed_text(f)}. Source: {m['source']}."
            rows.append((prefix + name, getattr(inst, name), text))
    return rows
