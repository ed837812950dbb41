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

    ``owners`` holds an agent index, :data:`~wcore.job.COMPROMISE` (-2) or -1 (not owned) per state.
    """
    tally = np.bincount(np.asarray(owners, dtype=np.int64) - COMPROMISE, minlength=n_agents - COMPROMISE)
    compromised, counts = int(tally[0]), tally[-COMPROMISE:].tolist()  # tally[1]: the states not owned
    total = compromised + sum(counts)
    return tuple(100.0 * c / total for c in counts), 100.0 * compromised / total


def owner_tallies(rows: np.ndarray, n_agents: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Of each row of owner tables given as bytes (agent ``i`` is ``i``, a compromise ``256 +
    COMPROMISE``, not owned 255; a table's N_FULL_STATES states, so the counts fit 16 bits): the
    states each agent owns (rows x ``n_agents``), those a compromise owns, and those not owned.
    One comparison pass over the bytes a value: three times faster than ``np.bincount`` here."""

    def owning(value: int) -> np.ndarray:
        return np.add.reduce(rows == value, axis=1, dtype=np.uint16)

    return np.stack([owning(i) for i in range(n_agents)], axis=1), owning(256 + COMPROMISE), owning(255)
