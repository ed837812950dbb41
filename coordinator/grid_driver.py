"""Runs a grid sweep (paper 4.2) on the store: its first chunk of jobs is queued at submission,
and the jobs of its later points are stored as they are leased.

A grid of any size is submitted at once: the sweep row records how many of
its points have their jobs in the store (``materialized``).  Its first
:data:`CHUNK` points' jobs are queued with it; past those, each lease takes the
next points' jobs straight into the store as leased (:meth:`Store.lease`, given
:func:`points`), in the lease's transaction, so a coordinator killed at any
moment carries on from the last point stored.  Neither the coordinator's
memory nor the queue grows with the size of the grid.
"""

from __future__ import annotations

import itertools
import json
import logging
from typing import Any

from coordinator.store import GridPoints, NewJob, Store
from wcore.sweep import SweepConfig

log = logging.getLogger("wsweep.coordinator")

#: Points queued at submission (a grid of at most this many is all queued then: a user's small
#: sweep is all in the store, every job to be seen, paused or cancelled, at once).
CHUNK = 1000
#: The least and the most queue length the coordinator counts up to (:func:`queue_depth`).
LOW_WATER = 4000
MAX_DEPTH = 65536


def queue_depth(asked: int) -> int:
    """How far the coordinator counts the queued jobs (a deep queue takes milliseconds to count):
    LOW_WATER, or what the live workers last asked for together (``asked``: each about a batch of
    work, at most :data:`~wire.protocol.MAX_BATCH` jobs) if that is more, up to MAX_DEPTH — all
    that a lease's fair share of the queue looks at."""
    return min(MAX_DEPTH, max(LOW_WATER, asked))


def start(store: Store, config: SweepConfig, source: str, now: float) -> int:
    """Store a grid sweep with its first chunk of jobs; returns the sweep id."""
    with store.transaction():
        sweep_id = store.insert_sweep(config.name, config.kind, config.to_dict(), source, config.n_jobs, now,
                                      materialized=0)
        last = min(config.n_points, CHUNK)
        store.insert_jobs(sweep_id, itertools.starmap(NewJob, config.grid_jobs(0, last)), config.retries + 1, now)
        store.set_materialized(sweep_id, last)
    return sweep_id


def points(config: SweepConfig) -> GridPoints:
    """The grid's points as :meth:`Store.lease` stores them when it leases them."""
    return GridPoints(config.n_points, config.replicates,
                      lambda first, last: itertools.starmap(NewJob, config.grid_jobs(first, last)),
                      config.retries + 1)


def unstored(sweep: Any, config: SweepConfig) -> int:
    """The jobs of a running grid's points not stored yet (none for a store's grid of before
    ``materialized``: each of its jobs was stored at submission)."""
    done = sweep["materialized"]
    return 0 if done is None else max(0, config.n_points - done) * config.replicates


def advance(store: Store, sweep: Any, config: SweepConfig, now: float) -> int:
    """Finish the sweep when every point's jobs are stored and every job ended.  Returns the number
    of jobs queued: none (a grid's later points are stored as they are leased)."""
    if sweep["materialized"] is not None and sweep["materialized"] < config.n_points:
        return 0
    if not store.has_open_jobs(sweep["id"]):
        with store.transaction():
            store.finish_sweep(sweep["id"], now)
        log.info("sweep %d (%s) finished", sweep["id"], sweep["name"])
    return 0


def extend(store: Store, sweep: Any, config: SweepConfig, now: float) -> tuple[int, int]:
    """Grow a grid to ``config`` (more replicates, more values on its axes) in one transaction.

    A job is its point and seed: every job already stored is kept as it is (done, queued or
    leased) and renumbered to its point's place in the larger grid's order; the jobs the
    larger grid adds are queued.  So the sweep ends with the results a fresh sweep of the
    larger config gives.  Returns (jobs added, jobs kept).
    """
    with store.transaction():
        kept = store.job_keys(sweep["id"])
        index = {json.dumps(params, sort_keys=True): k for k, params in enumerate(config.grid_points())}
        points = {job: index[json.dumps(json.loads(params), sort_keys=True)] for job, _, _, params in kept}
        store.renumber_points(sweep["id"], points)
        have = {(points[job], replicate) for job, _, replicate, _ in kept}
        store.insert_jobs(
            sweep["id"],
            (NewJob(*job) for job in config.grid_jobs(0, config.n_points) if job[:2] not in have),
            config.retries + 1,
            now,
        )
        store.replace_config(sweep["id"], config.to_dict(), config.n_jobs, config.n_points)
    log.info("sweep %d extended to %d jobs (%d kept)", sweep["id"], config.n_jobs, len(kept))
    return config.n_jobs - len(kept), len(kept)
