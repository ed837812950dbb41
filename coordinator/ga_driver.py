"""Runs a GA sweep (paper 4.3) on the store: one generation at a time.

Generation ``g`` is a batch of jobs.  When every job of it has ended, its
fitnesses are written and generation ``g + 1`` is bred from them with
``generation_rng(ga.seed, g + 1)`` — in the same transaction, so a coordinator
killed at any moment resumes from the last complete generation and breeds the
same next one.  Genomes already evaluated in the sweep (elites, unchanged
children) reuse their point: every replicate ``k`` runs with ``job_seed(seed, k)``,
so the same genome has the same fitness, and it is not evaluated again.

A genome none of whose jobs produced a result (all failed) gets the worst
fitness of its generation for breeding, and ``null`` in the stored fitness list.
"""

from __future__ import annotations

import json
import logging
import statistics
from typing import Any

from coordinator.store import NewJob, Store
from wcore import ga
from wcore.sweep import SweepConfig

log = logging.getLogger("wsweep.coordinator")


def start(store: Store, config: SweepConfig, source: str, now: float) -> int:
    """Store a GA sweep with its generation 0; returns the sweep id."""
    population = ga.initial_population(config.ga, None, ga.generation_rng(config.ga.seed, 0))
    with store.transaction():
        sweep_id = store.insert_sweep(config.name, config.kind, config.to_dict(), source, config.n_jobs, now)
        _insert_generation(store, config, sweep_id, 0, population, now)
    return sweep_id


def advance(store: Store, sweep: Any, config: SweepConfig, now: float) -> int:
    """Complete the current generation if all its jobs ended, and breed the next.

    Returns the number of jobs queued.
    """
    current = store.generations(sweep["id"])[-1]
    points = json.loads(current["points"])
    if current["fitness"] is not None or store.open_points(sweep["id"], points):
        return 0
    # statistics.fmean sums exactly: the mean does not depend on the order results came in.
    by_point = {point: statistics.fmean(values) for point, values in store.point_fitness(sweep["id"]).items()}
    fitness = [by_point.get(point) for point in points]
    known = [f for f in fitness if f is not None]
    g = current["generation"]
    with store.transaction():
        store.complete_generation(
            sweep["id"], g, fitness,
            best=max(known) if known else None,
            mean=statistics.fmean(known) if known else None,
        )
        if g + 1 >= config.ga.generations:
            store.finish_sweep(sweep["id"], now)
            log.info("GA sweep %d finished after %d generations", sweep["id"], g + 1)
            return 0
        genomes = _breed_next(store, config, sweep["id"], g, current["population"], fitness, now)
    return genomes * config.replicates


def extend(store: Store, sweep: Any, config: SweepConfig, now: float) -> int:
    """Give a GA more generations (in one transaction): a GA that had finished breeds on from its
    last generation with ``generation_rng(seed, g + 1)``, as a GA of that many generations would
    have.  Returns the genomes queued."""
    current = store.generations(sweep["id"])[-1]
    with store.transaction():
        store.replace_config(sweep["id"], config.to_dict(), config.n_jobs, sweep["materialized"])
        if current["fitness"] is None:  # still evaluating: it breeds on by itself, now to more generations
            return 0
        return _breed_next(store, config, sweep["id"], current["generation"], current["population"],
                           json.loads(current["fitness"]), now)


def _breed_next(store: Store, config: SweepConfig, sweep_id: int, g: int, population_json: str,
                fitness: list[float | None], now: float) -> int:
    """Inside a transaction: generation ``g + 1`` bred from generation ``g`` and queued; returns its
    genomes not seen before (each queued ``replicates`` times)."""
    known = [f for f in fitness if f is not None]
    worst = min(known) if known else 0.0
    population = [tuple(genome) for genome in json.loads(population_json)]
    children = ga.breed(
        population, [worst if f is None else f for f in fitness], config.ga, None,
        ga.generation_rng(config.ga.seed, g + 1),
    )
    fresh = _insert_generation(store, config, sweep_id, g + 1, children, now)
    log.info("GA sweep %d: generation %d bred, %d new genomes", sweep_id, g + 1, fresh)
    return fresh


def _insert_generation(store: Store, config: SweepConfig, sweep_id: int, g: int,
                       population: list[ga.Genome], now: float) -> int:
    """Inside a transaction: the generation row, and jobs for its genomes not seen before."""
    known = store.points_by_params(sweep_id)
    next_point = len(known)
    points, new_jobs = [], []
    for genome in population:
        params = {f"rewards.{name}": value for name, value in ga.genome_rewards(config.ga.genes, genome).items()}
        key = json.dumps(params)
        if key not in known:
            known[key] = next_point
            next_point += 1
            new_jobs += [
                NewJob(known[key], k, config.params_text(params), config.spec_text(params, k), generation=g)
                for k in range(config.replicates)
            ]
        points.append(known[key])
    store.insert_generation(sweep_id, g, [list(genome) for genome in population], points)
    store.insert_jobs(sweep_id, new_jobs, config.retries + 1, now)
    return len({j.point for j in new_jobs})
