"""The paper's rankings of a sweep's points (paper 4.3.2): best foragers and best avoiders.

A row is one point's aggregate (mean F, P and fitness over its seeds).  The
paper ranks twice, by F and by P; a GA ranks by its fitness.  A study over
several objectives (F high and P low, say) has no single ranking: its answer
is the Pareto front, the points no other point beats in every objective.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from wcore.search import Objective

#: How a ranking orders rows: a sort key (smaller first) per criterion.
RANKINGS = {
    "F": lambda row: (-row["F"], row["P"]),  # best foragers: highest F
    "P": lambda row: (row["P"], -row["F"]),  # best avoiders: lowest P, then highest F
    "fitness": lambda row: (-row["fitness"], row["P"]),
}


def ranked(rows: list[dict[str, Any]], by: str) -> list[dict[str, Any]]:
    """Rows best first by ``by`` (F, P or fitness); ties keep the point order."""
    return sorted(rows, key=RANKINGS[by])


def pareto_front(rows: list[dict[str, Any]], objectives: Sequence[Objective]) -> list[dict[str, Any]]:
    """The rows no other row dominates (as good in every objective and better in one), best first by the
    first objective; with one objective, the best row (rows, if tied)."""
    if not rows:
        return []
    signs = np.array([1.0 if o.maximize else -1.0 for o in objectives])
    keys = np.array([[row[o.measure] for o in objectives] for row in rows], dtype=float) * signs
    front = [row for row, key in zip(rows, keys, strict=True)
             if not np.any(np.all(keys >= key, axis=1) & np.any(keys > key, axis=1))]
    first = objectives[0]
    return sorted(front, key=lambda row: -row[first.measure] if first.maximize else row[first.measure])
