"""A sweep's and a job's life, and what happens when an attempt fails.

``queued -> leased -> done``, with ``leased -> queued`` on a failed attempt
(the job raised, its lease lapsed, or its worker vanished) while attempts
remain, and ``leased -> failed`` when they are spent.  A result that arrives
after its lease ended is still stored while no other worker holds the job
(``queued -> done``, ``failed -> done``): a job that did finish is not lost to
a network blip.  ``queued -> cancelled`` when its sweep fails; ``queued, leased ->
cancelled`` when its sweep is cancelled; ``queued <-> paused`` when its sweep is paused
and resumed (a paused sweep's job that comes back from a lease waits paused);
``failed -> queued`` with fresh attempts when its sweep is retried.  Every transition is made
by :mod:`coordinator.store`, in one transaction each; the attempt count lives
in the store, not in any worker's memory; a failed attempt waits
``wire.backoff.compute_backoff(attempts)`` before its job is leased again.
"""

from __future__ import annotations

from enum import StrEnum


class SweepState(StrEnum):
    RUNNING = "running"  # its jobs are queued, leased or still to be made (a grid's next chunk, a GA's next generation)
    DONE = "done"  # every job ended (done or failed); nothing more will be queued
    FAILED = "failed"  # its driver could not go on (the error is kept); its queued jobs were cancelled
    PAUSED = "paused"  # no new leases: its queued jobs are held (paused) until it is resumed
    CANCELLED = "cancelled"  # stopped by its user: what was done stays, the rest is cancelled


class JobState(StrEnum):
    QUEUED = "queued"  # waiting for a worker (possibly not before its backoff time)
    LEASED = "leased"  # held by exactly one worker until its lease deadline
    DONE = "done"  # its one result is stored
    FAILED = "failed"  # every attempt failed; the last error is kept
    PAUSED = "paused"  # waiting, held back: its sweep is paused
    CANCELLED = "cancelled"  # never to run: its sweep failed or was cancelled


class AttemptState(StrEnum):
    """What became of one attempt (one lease), as recorded in the attempts table."""

    RUNNING = "running"  # the lease is current
    STORED = "stored"  # its result was stored
    ERROR = "error"  # the job raised on the worker
    LAPSED = "lapsed"  # no result before the deadline, or the worker vanished
    RELEASED = "released"  # handed back unstarted by the worker
    CANCELLED = "cancelled"  # its sweep was cancelled while it ran; a result sent after is ignored
