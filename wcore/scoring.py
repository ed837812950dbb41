"""How a job's test is scored (SPEC 3): F and P, the fitness, and the ownership split.

Pure functions of the job and the counts, shared by the run that computes a
result (:mod:`wcore.train`) and the checks of a result received
(:func:`wcore.codec.check_wire`), so a result is consistent exactly when it
was scored this way.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from wcore.job import COMPROMISE, Job


def rates(job: Job, delivered: int, encounters: int) -> tuple[float, float]:
    """(F, P): per 100 test steps, or per run when the world runs in runs."""
    if job.world.run_steps is None:
        return 100 * delivered / job.test_steps, 100 * encounters / job.test_steps
    return delivered / job.training.test_runs, encounters / job.training.test_runs


def fitness(job: Job, F: float, P: float) -> float:
    """The GA's fitness, ``c_f * F - c_p * P``."""
    return job.fitness.c_f * F - job.fitness.c_p * P


def shares(owners: Sequence[int] | np.ndarray, n_agents: int) -> tuple[tuple[float, ...], float]:
    """(each agent's share of the owned states, the compromise share), in percent.

    ``owners`` holds an agent index, :data:`~wcore.job.COMPROMISE` or -1 (not owned) per state.
    """
    return shares_of(owner_counts(np.asarray(owners, dtype=np.int8)), n_agents)


def owner_counts(owners: np.ndarray) -> np.ndarray:
    """How many states each int8 value owns, indexed by the value's byte: agent ``i`` at ``i``,
    -1 (not owned) at 255, :data:`~wcore.job.COMPROMISE` at ``256 + COMPROMISE``."""
    return np.bincount(owners.view(np.uint8), minlength=256)


def shares_of(counts: np.ndarray, n_agents: int) -> tuple[tuple[float, ...], float]:
    """:func:`shares` from :func:`owner_counts`."""
    compromise, agents = int(counts[256 + COMPROMISE]), counts[:n_agents].tolist()
    total = compromise + sum(agents)
    return tuple(100.0 * c / total for c in agents), 100.0 * compromise / total
