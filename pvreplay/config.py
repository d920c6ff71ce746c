"""The one typed-configuration mechanism of every command: schema metadata, TOML, presets, overrides.

A command's configuration is a frozen *root* dataclass whose fields are either *sections*
(frozen dataclasses, ``field(default_factory=Section)``) or top-level values. Every value
field carries its rule in ``field(metadata=...)``, written with the helpers below
(``num``, ``vec``, ``choice``, ``text``, ``BOOL``), so a key is declared in one place: its
default, its type and its range side by side. The schemas themselves are declarations
only, in ``pvreplay.settings`` (``pipeline`` for run / identify, ``simulate`` for simulate).

``build`` checks a parsed TOML mapping against a schema before any work starts, so a typo or
an out-of-range value is one ``ConfigError`` naming the key and the file
(``bad.toml: servo.K: expected 2 positive numbers <= 10000.0, got [150, -1]``);
``read_toml`` names the file when it cannot be read; ``set_dotted`` applies command-line
overrides (``nmpc.solver``) on top of the file; ``to_toml`` prints a configuration that
``build`` reads back to the same value (``--print-config``) and ``to_dict`` is the JSON form
recorded in outputs.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from pvreplay.errors import ConfigError

#: Field metadata of values that are not read from a file (e.g. where a configuration came from).
INTERNAL: dict[str, Any] = {"kind": "internal"}
#: Field metadata of a true / false key.
BOOL: dict[str, Any] = {"kind": "bool"}

# --- declaring fields ----------------------------------------------------------------------


def num(
    lo: float | None,
    hi: float | None,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
    integer: bool = False,
    optional: bool = False,
) -> dict[str, Any]:
    """A number in ``[lo, hi]`` (``lo_open``/``hi_open`` exclude an end); ``integer`` rejects 2.5."""
    return {
        "kind": "num",
        "lo": lo,
        "hi": hi,
        "lo_open": lo_open,
        "hi_open": hi_open,
        "integer": integer,
        "optional": optional,
    }


def vec(n: int, sign: str = "any", *, bound: float | None = None, optional: bool = False) -> dict[str, Any]:
    """``n`` numbers; ``sign``: ``positive`` (> 0), ``nonneg`` (>= 0), ``finite`` or ``any`` (inf allowed).

    ``bound`` caps the magnitude of every finite element (``|v| <= bound``).
    """
    return {"kind": "vec", "n": n, "sign": sign, "bound": bound, "optional": optional}


def choice(*options: str | int) -> dict[str, Any]:
    """One of ``options`` (strings, or integers such as the camera rates 15 and 30)."""
    return {"kind": "choice", "options": options}


def text(optional: bool = False) -> dict[str, Any]:
    """A non-empty string (a path, a topic name); ``optional`` allows it to be unset."""
    return {"kind": "str", "optional": optional}


# --- checking one value ----------------------------------------------------------------------


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def check(key: str, value: Any, spec: Mapping[str, Any], where: str | None = None) -> Any:
    """Validate and normalise one value (ints to floats, lists to tuples); ``ConfigError`` naming ``key``."""
    kind = spec["kind"]
    if value is None and spec.get("optional"):
        return None
    if kind == "bool":
        if not isinstance(value, bool):
            raise ConfigError(f"{key}: expected true or false, got {value!r}", path=where)
        return value
    if kind == "str":
        if isinstance(value, Path):
            value = str(value)
        if not isinstance(value, str) or not value:
            raise ConfigError(f"{key}: expected a non-empty string, got {value!r}", path=where)
        return value
    if kind == "choice":
        # ``15.0 in (15, 30)`` is true: a float never matches an integer option (as for ``num``).
        if isinstance(value, bool | float) or value not in spec["options"]:
            options = ", ".join(str(o) for o in spec["options"])
            raise ConfigError(f"{key}: expected one of {options}, got {value!r}", path=where)
        return value
    if kind == "num":
        return _check_num(key, value, spec, where)
    if kind == "vec":
        return _check_vec(key, value, spec, where)
    raise AssertionError(f"{key}: field spec of kind {kind!r}")  # pragma: no cover - a schema typo


def _check_num(key: str, value: Any, spec: Mapping[str, Any], where: str | None) -> float | int:
    lo, hi = spec["lo"], spec["hi"]
    if spec["integer"]:
        what = "an integer"
        ok = isinstance(value, int) and not isinstance(value, bool)
    else:
        what = "a number"
        ok = _is_number(value) and _fits_float(value)
    lo_txt = "" if lo is None else (f"> {lo}" if spec["lo_open"] else f">= {lo}")
    hi_txt = "" if hi is None else (f"< {hi}" if spec["hi_open"] else f"<= {hi}")
    if lo_txt or hi_txt:
        what += " " + " and ".join(t for t in (lo_txt, hi_txt) if t)
    # Compared as given: Python orders int against int or float exactly, where float(value)
    # would round (2**63 - 1 up to 2**63, past its own bound) or overflow (10**400).
    if ok and lo is not None and (value < lo or (spec["lo_open"] and value == lo)):
        ok = False
    if ok and hi is not None and (value > hi or (spec["hi_open"] and value == hi)):
        ok = False
    if not ok:
        raise ConfigError(f"{key}: expected {what}, got {value!r}", path=where)
    return int(value) if spec["integer"] else float(value)


def _fits_float(value: int | float) -> bool:
    """True when ``value`` is a finite float or an int that converts to one (not 10**400)."""
    try:
        return math.isfinite(value)
    except OverflowError:
        return False


def _check_vec(key: str, value: Any, spec: Mapping[str, Any], where: str | None) -> tuple[float, ...]:
    n, sign, bound = spec["n"], spec["sign"], spec["bound"]
    words = {"positive": "positive numbers", "nonneg": "non-negative numbers", "finite": "finite numbers"}
    what = f"{n} {words.get(sign, 'numbers')}"
    if bound is not None:
        what += f" <= {bound}" if sign in ("positive", "nonneg") else f" within +-{bound}"
    values = list(value) if isinstance(value, list | tuple) else None
    if values and all(isinstance(row, list | tuple) for row in values):
        values = [v for row in values for v in row]  # a matrix written as rows, e.g. R_bc
    ok = values is not None and len(values) == n and all(_is_number(v) for v in values)
    if ok and values is not None:
        # Checked on the values as given (exact for ints), then each must convert to a float.
        bad = (
            any(isinstance(v, float) and math.isnan(v) for v in values)
            or (sign != "any" and not all(_fits_float(v) for v in values))
            or (sign == "positive" and min(values) <= 0)
            or (sign == "nonneg" and min(values) < 0)
            or (bound is not None and any(_fits_float(v) and abs(v) > bound for v in values))
            or any(isinstance(v, int) and not _fits_float(v) for v in values)
        )
        ok = not bad
    if not ok or values is None:
        raise ConfigError(f"{key}: expected {what}, got {value!r}", path=where)
    return tuple(float(v) for v in values)


# --- schemas ---------------------------------------------------------------------------------


def sections(root: type) -> dict[str, type]:
    """The section tables of a root schema, in declaration order (``{"servo": ServoConfig, ...}``)."""
    return {
        f.name: f.default_factory  # type: ignore[misc]
        for f in dataclasses.fields(root)
        if dataclasses.is_dataclass(f.default_factory)
    }


def _values(cls: type) -> dict[str, dataclasses.Field[Any]]:
    """The value fields of a section or root, those a file may set."""
    return {
        f.name: f
        for f in dataclasses.fields(cls)
        if "kind" in f.metadata and f.metadata["kind"] != "internal"
    }


def build_section(cls: type, name: str, values: Mapping[str, Any], where: str | None = None) -> Any:
    """One section from a TOML table: unknown keys and bad values are errors naming ``name.key``.

    A section may define ``cross_check()`` for rules between its keys (its ``ConfigError``
    gets the file named), and a table that is not a plain list of keys (the ``[pipeline]``
    of a simulation, dotted keys of another schema) its own ``from_table(values, where)``.
    """
    from_table = getattr(cls, "from_table", None)
    if from_table is not None:
        return from_table(values, where)
    if not isinstance(values, Mapping):
        raise ConfigError(f"{name}: expected a table ([{name}]), got {values!r}", path=where)
    known = _values(cls)
    checked: dict[str, Any] = {}
    for key, value in values.items():
        if key not in known:
            raise ConfigError(
                f"{name}.{key}: unknown key", path=where, hint=f"allowed: {', '.join(sorted(known))}"
            )
        checked[key] = check(f"{name}.{key}", value, known[key].metadata, where)
    section = cls(**checked)
    cross_check = getattr(section, "cross_check", None)
    if cross_check is not None:
        try:
            cross_check()
        except ConfigError as exc:
            raise ConfigError(exc.message, path=where, hint=exc.hint) from None
    return section


def build(root: type, data: Mapping[str, Any], where: str | None = None, **extra: Any) -> Any:
    """A root schema from parsed TOML ``data``; ``extra`` are its internal fields (e.g. ``source``).

    Sections missing from ``data`` get their defaults; top-level keys are checked like
    section keys.
    """
    tables = sections(root)
    top = _values(root)
    kwargs: dict[str, Any] = dict(extra)
    for key, value in data.items():
        if key in tables:
            continue
        if key not in top:
            allowed = ", ".join([*top, *tables])
            raise ConfigError(f"{key}: unknown section or key", path=where, hint=f"allowed: {allowed}")
        kwargs[key] = check(key, value, top[key].metadata, where)
    for name, cls in tables.items():
        kwargs[name] = build_section(cls, name, data.get(name, {}), where)
    return root(**kwargs)


def check_instance(obj: Any) -> None:
    """Check a root schema built in Python (not from a file) against its own field rules."""
    top = _values(type(obj))
    for key, f in top.items():
        check(key, getattr(obj, key), f.metadata)
    for name in sections(type(obj)):
        section = getattr(obj, name)
        for key, f in _values(type(section)).items():
            check(f"{name}.{key}", getattr(section, key), f.metadata)
        cross_check = getattr(section, "cross_check", None)
        if cross_check is not None:
            cross_check()


# --- files and overrides -----------------------------------------------------------------------


def read_toml(path: str | Path) -> dict[str, Any]:
    """Parse a TOML file; unreadable or invalid text is a ``ConfigError`` naming the file."""
    p = Path(path)
    if p.exists() and not p.is_file() and not p.is_dir():  # a FIFO would block the read for ever
        raise ConfigError("not a regular file (a FIFO, socket or device)", path=p)
    try:
        return tomllib.loads(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError(f"cannot read the configuration: {exc.strerror or exc}", path=p) from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"not valid TOML: {exc}", path=p) from None
    except UnicodeDecodeError:
        raise ConfigError("not a UTF-8 text file", path=p) from None
    except RecursionError:  # tomllib recurses per nesting level
        raise ConfigError("not a configuration: arrays or tables nested too deeply", path=p) from None


def merge(base: dict[str, Any], extra: Mapping[str, Any]) -> None:
    """Merge nested tables of ``extra`` into ``base`` (values of ``extra`` win)."""
    for key, value in extra.items():
        if isinstance(value, Mapping) and isinstance(base.get(key), dict):
            merge(base[key], value)
        elif isinstance(value, Mapping):
            base[key] = {}
            merge(base[key], value)
        else:
            base[key] = value


def set_dotted(data: dict[str, Any], dotted: str, value: Any, *, depth: int = 2) -> None:
    """Set ``section.key`` (or a top-level ``key``) in nested ``data``, the way a CLI flag maps on a file.

    ``depth`` is the most parts a key may have (3 for ``pipeline.servo.eta_zd``).
    """
    parts = dotted.split(".")
    if len(parts) > depth or not all(parts):
        raise ConfigError(f"{dotted}: unknown configuration key (expected 'key' or 'section.key')")
    target = data
    for part in parts[:-1]:
        target = target.setdefault(part, {})
        if not isinstance(target, dict):
            raise ConfigError(f"{part}: expected a table ([{part}]), got {target!r}")
    target[parts[-1]] = value


def flatten(values: Mapping[str, Any], prefix: str = "") -> list[tuple[str, Any]]:
    """Nested tables to dotted keys (``{"servo": {"eta_zd": 5}}`` -> ``servo.eta_zd``), lists as tuples."""
    out: list[tuple[str, Any]] = []
    for key, value in values.items():
        dotted = f"{prefix}.{key}" if prefix else str(key)
        if isinstance(value, Mapping):
            out += flatten(value, dotted)
        else:
            out.append((dotted, _freeze(value)))
    return out


def _freeze(value: Any) -> Any:
    if isinstance(value, list | tuple):
        return tuple(_freeze(v) for v in value)
    return value


# --- printing ------------------------------------------------------------------------------------


def to_dict(obj: Any) -> dict[str, Any]:
    """Plain JSON-able mapping of a root schema (tuples as lists, inf as ``"inf"``/``"-inf"``)."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value):
            out[f.name] = {g.name: _jsonable(getattr(value, g.name)) for g in dataclasses.fields(value)}
        else:
            out[f.name] = _jsonable(value)
    return out


def to_mapping(obj: Any) -> dict[str, Any]:
    """The mapping ``build`` reads back to the same value: what ``to_toml`` writes, as values.

    Unset (None) keys are left out, as ``to_toml`` comments them out; tuples and ``inf``
    stay Python values (``build`` checks them as it checks parsed TOML). For a root whose
    sections are plain key tables (a section with its own ``toml_lines`` is refused).
    """
    out: dict[str, Any] = {}
    for key in _values(type(obj)):
        if (value := getattr(obj, key)) is not None:
            out[key] = value
    for name in sections(type(obj)):
        section = getattr(obj, name)
        if hasattr(section, "toml_lines"):
            raise TypeError(f"{name}: a section with its own TOML lines has no plain mapping")
        out[name] = {k: v for k in _values(type(section)) if (v := getattr(section, k)) is not None}
    return out


def to_toml(obj: Any) -> str:
    """TOML text of a root schema that ``build`` reads back to the same value (``--print-config``)."""
    lines: list[str] = []
    top = _values(type(obj))
    for key in top:
        lines += _toml_line(key, getattr(obj, key))
    for name in sections(type(obj)):
        section = getattr(obj, name)
        lines += ["", f"[{name}]"]
        for key in _values(type(section)):
            lines += _toml_line(key, getattr(section, key))
        lines += getattr(section, "toml_lines", list)()
    return "\n".join(lines).lstrip("\n") + "\n"


def _toml_line(key: str, value: Any) -> list[str]:
    return [f"# {key} = (unset)" if value is None else f"{key} = {toml_value(value)}"]


def _jsonable(value: Any) -> Any:
    if isinstance(value, tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, float) and math.isinf(value):
        return "inf" if value > 0 else "-inf"
    return value


def toml_value(value: Any) -> str:
    """One TOML value (strings quoted, tuples as arrays, ``inf``)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, tuple | list):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, float):
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    return str(value)
