"""A job's life, and what happens when an attempt fails.

``queued -> leased -> done``, with ``leased -> queued`` on a failed attempt
(the job raised, its lease lapsed, or its worker vanished) while attempts
remain, and ``leased -> failed`` when they are spent.  Every transition is made
by :mod:`coordinator.store`, in one transaction each; the attempt count lives
in the store, not in any worker's memory.
"""

from __future__ import annotations

from enum import StrEnum


class JobState(StrEnum):
    QUEUED = "queued"  # waiting for a worker (possibly not before its backoff time)
    LEASED = "leased"  # held by exactly one worker until its lease deadline
    DONE = "done"  # its one result is stored
    FAILED = "failed"  # every attempt failed; the last error is kept


class Outcome(StrEnum):
    """What became of one attempt (one lease), as recorded in the attempts table."""

    RUNNING = "running"  # the lease is current
    STORED = "stored"  # its result was stored
    ERROR = "error"  # the job raised on the worker
    LAPSED = "lapsed"  # no result before the deadline, or the worker vanished
    RELEASED = "released"  # handed back unstarted by the worker


class Ack(StrEnum):
    """The coordinator's answer to one outcome a worker sent."""

    STORED = "stored"  # result stored now (the one result of the job)
    RECORDED = "recorded"  # error recorded; the job is retried or marked failed
    DUPLICATE = "duplicate"  # the job already has its result; ignored
    LATE = "late"  # the lease had ended (lapsed or released); ignored
    REJECTED = "rejected"  # unknown lease, or a lease of another job or worker; ignored


def compute_backoff(attempt: int, base: float = 0.5, factor: float = 2.0, cap: float = 30.0) -> float:
    """Seconds to wait before attempt ``attempt + 1`` after attempt ``attempt`` (1-based) failed."""
    return min(cap, base * factor ** max(0, attempt - 1))
