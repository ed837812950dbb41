"""The paper's rankings of a sweep's points (paper 4.3.2): best foragers and best avoiders.

A row is one point's aggregate (mean F, P and fitness over its seeds).  The
paper ranks twice, by F and by P; a GA ranks by its fitness.
"""

from __future__ import annotations

from typing import Any

#: How a ranking orders rows: a sort key (smaller first) per criterion.
RANKINGS = {
    "F": lambda row: (-row["F"], row["P"]),  # best foragers: highest F
    "P": lambda row: (row["P"], -row["F"]),  # best avoiders: lowest P, then highest F
    "fitness": lambda row: (-row["fitness"], row["P"]),
}


def ranked(rows: list[dict[str, Any]], by: str) -> list[dict[str, Any]]:
    """Rows best first by ``by`` (F, P or fitness); ties keep the point order."""
    return sorted(rows, key=RANKINGS[by])
