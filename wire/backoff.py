"""Backoff as a pure function: how long to wait after the ``attempt``-th failure in a row."""

from __future__ import annotations


def compute_backoff(attempt: int, base: float = 0.5, factor: float = 2.0, cap: float = 30.0) -> float:
    """Seconds to wait after attempt ``attempt`` (1-based) failed: ``base * factor**(attempt-1)``, at most ``cap``."""
    return min(cap, base * factor ** max(0, attempt - 1))
