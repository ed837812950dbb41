"""Validators shared by every typed value of wcore: each failure names the field and the value.

A bad value raises :class:`JobError`, whose ``path`` is the dotted place of the
field (``world.radius``, ``result.W[1][3]``) and whose message shows the value,
cut short where it could be large.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any


class JobError(ValueError):
    """A job, config or result value is malformed; the message names the field."""

    def __init__(self, path: str, message: str):
        self.path = path
        super().__init__(f"{path}: {message}" if path else message)


def check_int(path: str, value: Any, lo: int | None = None, hi: int | None = None) -> None:
    """An integer (not a bool) within ``[lo, hi]``."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise JobError(path, f"must be an integer, got {value!r:.80}")
    if lo is not None and value < lo:
        raise JobError(path, f"must be >= {lo}, got {value!r:.80}")
    if hi is not None and value > hi:
        raise JobError(path, f"must be <= {hi}, got {value!r:.80}")


def check_number(path: str, value: Any) -> None:
    """A finite int or float (not a bool)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise JobError(path, f"must be a number, got {value!r:.80}")
    if not math.isfinite(value):
        raise JobError(path, f"must be finite, got {value!r:.80}")


def check_name(path: str, value: Any, max_len: int = 128) -> str:
    """A non-empty string of at most ``max_len`` characters."""
    if not isinstance(value, str) or not value or len(value) > max_len:
        raise JobError(path, f"must be a non-empty string of at most {max_len} characters, got {value!r:.80}")
    return value


def as_mapping(data: Any, path: str, allowed: set[str] | None, required: set[str] = frozenset()) -> dict:
    """``data`` itself, checked to be a mapping with only ``allowed`` keys and every ``required`` one."""
    if not isinstance(data, dict):
        raise JobError(path, f"must be a mapping, got {data!r:.80}")
    for key in data:
        if not isinstance(key, str):
            raise JobError(path, f"keys must be strings, got {key!r:.80}")
        if allowed is not None and key not in allowed:
            raise JobError(f"{path}.{key}" if path else key, f"unknown key (known: {', '.join(sorted(allowed))})")
    for key in required:
        if key not in data:
            raise JobError(f"{path}.{key}" if path else key, "is required")
    return data


def as_list(path: str, value: Any) -> list:
    if not isinstance(value, (list, tuple)):
        raise JobError(path, f"must be a list, got {value!r:.80}")
    return value


def as_float(path: str, value: Any) -> float:
    check_number(path, value)
    return float(value)


def as_int(path: str, value: Any, lo: int = 0) -> int:
    check_int(path, value, lo)
    return value


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def as_floats(path: str, values: Any) -> tuple[float, ...]:
    """A list of finite numbers as floats; the first bad one is named by its index."""
    values = as_list(path, values)
    if not all(map(_is_number, values)):
        k = next(k for k, v in enumerate(values) if not _is_number(v))
        check_number(f"{path}[{k}]", values[k])
    return tuple(float(v) for v in values)


def as_ints(path: str, values: Any, lo: int = 0) -> tuple[int, ...]:
    """A list of integers >= ``lo``; the first bad one is named by its index."""
    values = as_list(path, values)

    def ok(v: Any) -> bool:
        return isinstance(v, int) and not isinstance(v, bool) and v >= lo

    if not all(map(ok, values)):
        k = next(k for k, v in enumerate(values) if not ok(v))
        check_int(f"{path}[{k}]", values[k], lo)
    return tuple(int(v) for v in values)


def from_fields(cls: type, data: Any, path: str) -> Any:
    """A flat frozen dataclass built from a mapping, refusing unknown keys.

    One built from the same keys and values, each of the same ``repr`` (1, 1.0 and true are three
    values here, 0.0 and -0.0 two), is the same value: the last 256 are kept, so a worker builds
    its sweep's world, training and fitness once, not once a job.
    """
    if isinstance(data, dict) and all(type(v) in _SCALARS for v in data.values()):
        return _built(cls, tuple((k, repr(v), v) for k, v in data.items()), path)
    return cls(**as_mapping(data, path, _field_names(cls)))


_SCALARS = frozenset({str, int, float, bool, type(None)})


@functools.lru_cache(maxsize=256)
def _built(cls: type, items: tuple[tuple[Any, str, Any], ...], path: str) -> Any:
    return cls(**as_mapping({k: v for k, _, v in items}, path, _field_names(cls)))


@functools.cache
def _field_names(cls: type) -> frozenset[str]:
    return frozenset(f.name for f in dataclasses.fields(cls))
