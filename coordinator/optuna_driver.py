"""Runs an Optuna sweep on the store: the study asks a batch, the batch is evaluated as jobs, the study is told.

Each batch of trials (:mod:`wcore.study`) is stored with the jobs of its new
genomes.  When every job of the batch has ended, the batch is told its
objective values in trial order and the next batch is asked — and both are
written in one transaction, so a coordinator killed at any moment resumes from
the last batch it stored.  Every replicate ``k`` of every genome runs with
``job_seed(seed, k)``, so a genome asked again reuses its point and is told
the same values without new jobs.

The study itself is not stored: its sampler's random generator lives only in
the process.  A coordinator keeps each running study in memory and, when it starts
(or a transaction failed), rebuilds it by :func:`wcore.study.replay` from the
stored trials, which also checks that it proposes the stored genomes: a
study that would go on differently fails instead.
"""

from __future__ import annotations

import json
import logging
import statistics
from itertools import groupby
from typing import Any

import optuna

from coordinator.store import NewJob, Store
from wcore import ga, study
from wcore.search import objective_values
from wcore.sweep import SweepConfig

log = logging.getLogger("wsweep.coordinator")

#: The live study of each running sweep, by (store file, sweep id).
_studies: dict[tuple[str, int], optuna.Study] = {}


def start(store: Store, config: SweepConfig, source: str, now: float) -> int:
    """Store an Optuna sweep with its first batch of trials; returns the sweep id."""
    live = study.new_study(config.search)
    genomes = study.ask(live, config.search, study.next_batch(config.search, 0, 0))
    with store.transaction():
        sweep_id = store.insert_sweep(config.name, config.kind, config.to_dict(), source, config.n_jobs, now)
        _insert_batch(store, config, sweep_id, 0, 0, genomes, now)
    _studies[(store.path, sweep_id)] = live
    return sweep_id


def advance(store: Store, sweep: Any, config: SweepConfig, now: float) -> int:
    """Tell the current batch once all its jobs ended, and ask the next (or finish the sweep).

    Returns the number of jobs queued.  Raises :class:`wcore.study.ReplayError` if the stored
    trials cannot be replayed (a store from another Optuna version), which fails the sweep.
    """
    key = (store.path, sweep["id"])
    current = store.last_batch(sweep["id"])
    batch = current[0]["batch"]
    points = sorted({t["point"] for t in current})
    if store.open_points(sweep["id"], points):
        return 0
    scores = store.point_scores(sweep["id"], points)
    values = {t["number"]: _values(config, scores.get(t["point"])) for t in current}
    try:
        trials, genomes = store.trial_count(sweep["id"])
        live = _live_study(store, sweep["id"], config, trials)
        study.tell(live, list(values), list(values.values()))
        n = study.next_batch(config.search, genomes, trials)
        asked = study.ask(live, config.search, n)
        with store.transaction():
            store.tell_trials(sweep["id"], values)
            if n == 0:
                store.finish_sweep(sweep["id"], now)
            else:
                fresh = _insert_batch(store, config, sweep["id"], batch + 1, trials, asked, now)
    except BaseException:
        _studies.pop(key, None)  # the live study is ahead of the store: rebuild it from the store next time
        raise
    if n == 0:
        del _studies[key]
        log.info("Optuna sweep %d finished: %d trials, %d genomes", sweep["id"], trials, genomes)
        return 0
    log.info("Optuna sweep %d: batch %d asked, %d new genomes", sweep["id"], batch + 1, fresh)
    return fresh * config.replicates


def _live_study(store: Store, sweep_id: int, config: SweepConfig, n_trials: int) -> optuna.Study:
    """The sweep's study with its ``n_trials`` stored trials asked and the told ones told: kept, or replayed."""
    key = (store.path, sweep_id)
    live = _studies.get(key)
    if live is None or len(live.trials) != n_trials:
        trials = store.trials(sweep_id)
        told = [t for t in trials if t["told"]]
        batches = [[(json.loads(t["genome"]), _stored_values(t)) for t in group]
                   for _, group in groupby(told, key=lambda t: t["batch"])]
        asked = [json.loads(t["genome"]) for t in trials if not t["told"]]
        live = _studies[key] = study.replay(config.search, batches, asked)
        log.info("sweep %d: study rebuilt from %d stored trials", sweep_id, len(trials))
    return live


def _values(config: SweepConfig, scores: list[tuple[float, float, float]] | None) -> list[float] | None:
    """A genome's objective values from its replicates' (F, P, fitness); None if none produced a result."""
    if not scores:
        return None
    # statistics.fmean sums exactly: the mean does not depend on the order results came in.
    means = dict(zip(("F", "P", "fitness"), (statistics.fmean(column) for column in zip(*scores)), strict=True))
    return objective_values(config.search.objectives, means)


def _stored_values(trial: Any) -> list[float] | None:
    return None if trial["objective_values"] is None else json.loads(trial["objective_values"])


def _insert_batch(store: Store, config: SweepConfig, sweep_id: int, batch: int, first: int,
                  genomes: list[ga.Genome], now: float) -> int:
    """Inside a transaction: a batch's trials, and jobs for its genomes not seen before; returns how many."""
    known = store.points_by_params(sweep_id)
    points, new_jobs = [], []
    for genome in genomes:
        params = {f"rewards.{name}": value for name, value in ga.genome_rewards(config.search.genes, genome).items()}
        key = json.dumps(params)
        if key not in known:
            known[key] = len(known)
            new_jobs += [NewJob(known[key], k, config.params_text(params), config.spec_text(params, k))
                         for k in range(config.replicates)]
        points.append(known[key])
    store.insert_trials(sweep_id, batch, first, [list(genome) for genome in genomes], points)
    store.insert_jobs(sweep_id, new_jobs, config.retries + 1, now)
    return len({j.point for j in new_jobs})
