"""TOML reading with one-line errors, and a small writer for elasticgl's own files.

Reading uses :mod:`tomllib` (``tomli`` on Python 3.10). The writer covers what scene,
preset and timeline files hold: tables, arrays of tables, strings, numbers, booleans and
(nested) arrays of numbers; it writes keys in the order given.
"""

from __future__ import annotations

import math
import os
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from elasticgl.errors import UserError
from elasticgl.io.files import check_nesting, read_text
from elasticgl.io.images import atomic_output

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib


def load_toml(path: str | os.PathLike[str], *, what: str = "file") -> dict[str, Any]:
    """Parse a TOML file; a missing, special or oversized file or a syntax error is a one-line
    :class:`UserError` (see :mod:`elasticgl.io.files`)."""
    path = Path(path)
    text = read_text(path, what=what)
    check_nesting(path, text, what=what)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise UserError(f"{path}: TOML syntax error: {exc}") from None
    except RecursionError:  # pragma: no cover - check_nesting stops these first
        raise UserError(f"{path}: nested too deep; not a {what}") from None


def check_keys(table: Mapping[str, Any], allowed: Sequence[str], *, where: str) -> None:
    """Raise a :class:`UserError` naming the first key of ``table`` not in ``allowed``."""
    for key in table:
        if key not in allowed:
            raise UserError(f"{where}: unknown key '{key}' (allowed: {', '.join(allowed)})")


def get_number(
    table: Mapping[str, Any],
    key: str,
    *,
    where: str,
    default: float | None = None,
    minimum: float | None = None,
    exclusive_minimum: float | None = None,
    maximum: float | None = None,
) -> float:
    """Read a finite number from ``table[key]`` with bounds; errors name ``where`` and key."""
    if key not in table:
        if default is None:
            raise UserError(f"{where}: missing key '{key}'")
        return default
    value = table[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise UserError(f"{where}: '{key}' must be a number, got {value!r}")
    number = float(value)
    if not math.isfinite(number):
        raise UserError(f"{where}: '{key}' must be finite, got {value!r}")
    if minimum is not None and number < minimum:
        raise UserError(f"{where}: '{key}' must be >= {minimum:g}, got {value!r}")
    if exclusive_minimum is not None and number <= exclusive_minimum:
        raise UserError(f"{where}: '{key}' must be > {exclusive_minimum:g}, got {value!r}")
    if maximum is not None and number > maximum:
        raise UserError(f"{where}: '{key}' must be <= {maximum:g}, got {value!r}")
    return number


def get_point(table: Mapping[str, Any], key: str, *, where: str) -> tuple[float, float]:
    """Read ``[x, y]`` (two finite numbers) from ``table[key]``."""
    value = table[key]
    if (
        not isinstance(value, list)
        or len(value) != 2
        or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
    ):
        raise UserError(f"{where}: '{key}' must be a point [x, y], got {value!r}")
    x, y = float(value[0]), float(value[1])
    if not (math.isfinite(x) and math.isfinite(y)):
        raise UserError(f"{where}: '{key}' must be finite, got {value!r}")
    return (x, y)


def _scalar(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"cannot write non-finite number {value!r} to TOML")
        text = repr(value)  # the shortest text that reads back as the same float
        return text if any(ch in text for ch in ".en") else f"{text}.0"
    if isinstance(value, str):
        escaped = value.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")
        return f'"{escaped}"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_scalar(v) for v in value) + "]"
    raise TypeError(f"cannot write {type(value).__name__} to TOML")


def _is_table_array(value: Any) -> bool:
    return (
        isinstance(value, (list, tuple))
        and bool(value)
        and all(isinstance(v, Mapping) for v in value)
    )


def dumps(data: Mapping[str, Any], *, comments: Mapping[str, str] | None = None) -> str:
    """Serialise ``data`` as TOML (scalars first, then tables, then arrays of tables)."""
    lines: list[str] = []

    def emit(table: Mapping[str, Any], prefix: str) -> None:
        for key, value in table.items():
            if value is None or isinstance(value, Mapping) or _is_table_array(value):
                continue
            lines.append(f"{key} = {_scalar(value)}")
        for key, value in table.items():
            name = f"{prefix}{key}"
            if isinstance(value, Mapping):
                lines.append("")
                lines.append(f"[{name}]")
                emit(value, f"{name}.")
            elif _is_table_array(value):
                for item in value:
                    lines.append("")
                    lines.append(f"[[{name}]]")
                    emit(item, f"{name}.")

    for key, text in (comments or {}).items():
        lines.append(f"# {key}: {text}" if key else f"# {text}")
    emit(data, "")
    return "\n".join(lines).lstrip("\n") + "\n"


def write_toml(path: str | os.PathLike[str], data: Mapping[str, Any], **kwargs: Any) -> None:
    """Write ``data`` as TOML to ``path`` atomically."""
    text = dumps(data, **kwargs)
    with atomic_output(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
