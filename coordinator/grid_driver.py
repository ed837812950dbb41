"""Runs a grid sweep (paper 4.2) on the store: its jobs are queued a chunk at a time.

A grid of any size is submitted at once: the sweep row records how many of
its points have their jobs in the store (``materialized``), and the
coordinator queues the next chunk whenever fewer jobs wait in the queue than
its depth (:func:`queue_depth`) — in the same transaction as the count, so a
coordinator killed at any moment carries on from the last chunk it queued.
Neither the coordinator's memory nor the queue grows with the size of the grid.
"""

from __future__ import annotations

import itertools
import json
import logging
from typing import Any

from coordinator.store import NewJob, Store
from wcore.sweep import SweepConfig

log = logging.getLogger("wsweep.coordinator")

#: Points queued at a time, and the least and the most queue length below which the next chunk is
#: queued (the most: what 256 workers asking for whole leases want; no one coordinator feeds as many
#: of the short jobs that ask so much).
CHUNK = 1000
LOW_WATER = 4000
MAX_DEPTH = 65536


def queue_depth(asked: int) -> int:
    """The queue length below which the next chunk is queued: LOW_WATER, or what the live workers
    last asked for together (``asked``: each about a batch of work, at most
    :data:`~wire.protocol.MAX_BATCH` jobs) if that is more, up to MAX_DEPTH.  A lease is at most
    a fair share of the queue, so a shallower queue would cut every worker's leases short, and a
    large cluster of short jobs would wait on the coordinator's messages."""
    return min(MAX_DEPTH, max(LOW_WATER, asked))


def start(store: Store, config: SweepConfig, source: str, now: float) -> int:
    """Store a grid sweep with its first chunk of jobs; returns the sweep id."""
    with store.transaction():
        sweep_id = store.insert_sweep(config.name, config.kind, config.to_dict(), source, config.n_jobs, now,
                                      materialized=0)
        _queue_chunk(store, config, sweep_id, 0, now)
    return sweep_id


def advance(store: Store, sweep: Any, config: SweepConfig, now: float, queued: int, depth: int) -> int:
    """Queue the next chunk if the queue runs low (fewer than ``depth`` jobs, :func:`queue_depth`);
    finish the sweep when every job ended.  Returns the number of jobs queued.

    ``queued`` is the coordinator's count of the jobs waiting, all sweeps together (counted at
    its ticks, less those leased since and plus those queued: probing the store for it after
    every result message cost ~0.2 ms, 7 us a job).
    """
    done_points = sweep["materialized"]
    if done_points is not None and done_points < config.n_points:
        if queued >= depth:
            return 0
        with store.transaction(durable=False):  # lost to a power cut, the chunk is queued again
            return _queue_chunk(store, config, sweep["id"], done_points, now)
    if not store.has_open_jobs(sweep["id"]):
        with store.transaction():
            store.finish_sweep(sweep["id"], now)
        log.info("sweep %d (%s) finished", sweep["id"], sweep["name"])
    return 0


def _queue_chunk(store: Store, config: SweepConfig, sweep_id: int, first: int, now: float) -> int:
    """Inside a transaction: jobs for points first .. first+CHUNK-1, and the new count; returns the
    number of jobs queued."""
    last = min(config.n_points, first + CHUNK)
    store.insert_jobs(sweep_id, itertools.starmap(NewJob, config.grid_jobs(first, last)), config.retries + 1, now)
    store.set_materialized(sweep_id, last)
    return (last - first) * config.replicates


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
