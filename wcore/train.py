"""Evaluation of one job: train, test, and report what the paper reports (SPEC 3).

:func:`run_job` runs a job on an engine of its method (:mod:`wcore.selection`)
and turns the raw outcome into a :class:`wcore.job.Result`:

- ``F`` = food delivered per 100 test steps (runs mode: per run), ``P`` =
  predator encounters likewise, ``fitness = c_f F - c_p P``;
- ``owners``: for each full state ``x`` with ``n != 9`` its owner by the method's
  rule (:meth:`wcore.selection.Rule.owners`; W-learning: the agent with the largest
  ``W_i(s_i(x))``, ties to the lowest index), -1 where ``n == 9``; ``ownership``:
  each agent's share of those states in percent, ``compromise`` the share owned by
  no agent (-2, for the methods that choose an action);
- ``visits``, ``W``, ``Q``, the method's ``tables`` as the engine left them; timing
  and versions.

:func:`trace_test` re-runs a job on the reference engine and records the first
steps of its test phase, the same run that :func:`run_job` scores.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

import wcore
from wcore.job import METHOD_TABLES, Job, Result
from wcore.scoring import fitness, rates, shares
from wcore.selection import RULES, Final, engine_for, reference
from wcore.validate import JobError
from wcore.wlearning import Outcome
from wcore.world import N_FULL_STATES, N_STRIDE, NONE, SENSES, AntWorld


def run_job(job: Job, engine: str = "kernel") -> Result:
    """Train and test ``job`` on ``engine`` ("kernel" or "reference"); a pure function of the job."""
    run = engine_for(job.training.method, engine)
    start = time.perf_counter()
    outcome = run(job)
    F, P = rates(job, outcome.delivered, outcome.encounters)
    owners = owner_map(job, outcome)
    ownership, compromise = shares(owners, len(job.agents))
    tables = tuple((name, outcome.tables[name]) for name in METHOD_TABLES.get(job.training.method, ()))
    seconds = time.perf_counter() - start
    steps = job.training.q_steps + job.training.w_steps + job.test_steps
    return Result(
        F=F,
        P=P,
        fitness=fitness(job, F, P),
        delivered=outcome.delivered,
        encounters=outcome.encounters,
        ownership=ownership,
        owners=owners,
        visits=outcome.visits,
        W=tuple(outcome.W),
        Q=tuple(outcome.Q),
        seconds=seconds,
        steps_per_second=steps / max(seconds, 1e-9),  # finite: a clock too coarse to see the job
        code_version=wcore.__version__,
        engine=engine,
        compromise=compromise,
        tables=tables,
    )


#: The full states with n == 9 (no nest in sight), owned by nobody.
_NO_NEST = np.arange(N_FULL_STATES) // N_STRIDE % SENSES["n"] == NONE


def owner_map(job: Job, outcome: Outcome) -> np.ndarray:
    """Owner of each full state by the job's method's rule, -1 where n == 9."""
    owners = RULES[job.training.method].owners(Final.of(job, outcome)).astype(np.int64)
    owners[_NO_NEST] = -1
    return owners


@dataclass(frozen=True)
class Frame:
    """The world after one test step, and who moved the robot."""

    robot: tuple[int, int]
    carrying: bool
    food: tuple[tuple[int, int] | None, ...]
    """Each food slot's cell, None when empty."""
    predators: tuple[tuple[int, int], ...]
    leader: int
    """Index of the agent whose action was executed, or COMPROMISE (an action no agent suggested)."""
    delivered: int
    """Food delivered in the test so far."""
    encounters: int
    """Predator encounters in the test so far."""


@dataclass(frozen=True)
class Trace:
    """The first steps of a job's test phase, for a replay."""

    nest: tuple[int, int]
    size: int
    frames: tuple[Frame, ...]


def trace_test(job: Job, steps: int) -> Trace:
    """Re-run ``job`` (reference engine) and record the first ``steps`` steps of its test."""
    if isinstance(steps, bool) or not isinstance(steps, int) or not 0 <= steps <= job.test_steps:
        raise JobError("steps", f"must be an integer in [0, {job.test_steps}], got {steps!r}")
    frames: list[Frame] = []

    def record(world: AntWorld, leader: int, delivered: int, encounters: int) -> None:
        if len(frames) < steps:
            food, predators = tuple(world.food), tuple(world.predators)
            frames.append(Frame(world.robot, world.carrying, food, predators, leader, delivered, encounters))

    reference(job, observer=record)
    return Trace(job.world.nest, job.world.size, tuple(frames))
