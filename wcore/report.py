"""Terminal text for a result, as the paper prints it (paper 4.2, 4.3.2).

Pure functions from a job and its result to strings:

- :func:`format_summary`: F, P, fitness, the method and the ownership split
  (``49-35-16``, with the compromise share for the methods that choose actions);
- :func:`format_owner_map`: the owners of one slice of the full state space, e.g.
  ``p=7``: one block per ``i``, rows ``f = 0..9``, columns ``n = 0..8``; an agent
  named ``food`` prints as ``o``, ``nest`` as ``NEST``, ``predator`` as ``pred``,
  any other by its name; a compromise (an action no agent suggested) as ``*``; a
  state never visited in training prints as ``....``;
- :func:`format_w_listing`: every agent's W values sorted descending
  (``food.W(0,0)  0.195``), entries whose agent state was never visited marked
  ``(never visited)``; for a method that learns no W, one line saying so.
"""

from __future__ import annotations

import numpy as np

from wcore.job import ACTION_METHODS, COMPROMISE, LEARNT_W, Job, Result
from wcore.kernel import agent_tables
from wcore.validate import JobError
from wcore.world import N_FULL_STATES, SENSES

#: How the paper's map prints the paper's agents.
SYMBOLS = {"food": "o", "nest": "NEST", "predator": "pred"}
UNVISITED = "...."
#: A state whose chosen action no agent suggested.
COMPROMISE_SYMBOL = "*"


def format_summary(job: Job, result: Result) -> str:
    """F, P, fitness and the ownership split with the agents' names; first the method, unless W-learning."""
    per = "per 100 test steps" if job.world.run_steps is None else "per run"
    names = "-".join(a.name for a in job.agents)
    split = "-".join(f"{share:.0f}" for share in result.ownership)
    if job.training.method in ACTION_METHODS:
        split += f" (+ {result.compromise:.0f} compromise, {COMPROMISE_SYMBOL})"
    method = "" if job.training.method == "w-learning" else f"method {job.training.method}\n"
    return method + (
        f"F = {result.F:.3f}  (food delivered {per}; {result.delivered} in the test)\n"
        f"P = {result.P:.3f}  (predator encounters {per}; {result.encounters} in the test)\n"
        f"fitness = {result.fitness:.3f}  ({job.fitness.c_f:g} F - {job.fitness.c_p:g} P)\n"
        f"ownership {names}: {split}\n"
        f"seed {job.seed}, {result.engine} engine, {result.seconds:.3f} s "
        f"({result.steps_per_second / 1e6:.2f} M steps/s)"
    )


def format_owner_map(job: Job, result: Result, slice: str = "p=7") -> str:
    """The owner map of one slice ``p=V`` (rows f) or ``f=V`` (rows p); one block per i, columns n=0..8."""
    fixed, value = _parse_slice(slice)
    row_sense = "f" if fixed == "p" else "p"
    symbols = {i: SYMBOLS.get(a.name, a.name) for i, a in enumerate(job.agents)}
    symbols[COMPROMISE] = COMPROMISE_SYMBOL
    width = max(5, *(len(s) + 1 for s in symbols.values()))
    lines = [f"{slice}:"]
    for i in (0, 1):
        lines.append(f"  i={i}:")
        for r in range(10):
            cells = []
            for n in range(9):
                x = {"i": i, "n": n, fixed: value, row_sense: r}
                index = x["i"] * 1000 + x["n"] * 100 + x["f"] * 10 + x["p"]
                owner = result.owners[index]
                cells.append(UNVISITED if result.visits[index] == 0 else symbols[owner])
            lines.append(f"    {row_sense}={r}  " + "".join(c.ljust(width) for c in cells).rstrip())
        lines.append("         " + "".join(f"n={n}".ljust(width) for n in range(9)).rstrip())
    return "\n".join(lines)


def _parse_slice(text: str) -> tuple[str, int]:
    sense, sep, value = text.partition("=")
    if sep != "=" or sense not in ("p", "f") or not value.isdigit() or not 0 <= int(value) <= 9:
        raise JobError("slice", f"must be p=V or f=V with V in 0..9, got {text!r}")
    return sense, int(value)


def format_w_listing(job: Job, result: Result) -> str:
    """All W values of all agents, sorted descending, as in paper 4.3.2."""
    if job.training.method not in LEARNT_W:
        return f"(no W listing: {job.training.method} learns no W_i(s_i); its own tables are the result's tables)"
    visited = _visited_agent_states(job, result)
    entries = []
    for i, agent in enumerate(job.agents):
        for s, w in enumerate(result.W[i]):
            label = f"{agent.name}.W({','.join(str(v) for v in _decode(agent.senses, s))})"
            entries.append((w, label, bool(visited[i][s])))
    entries.sort(key=lambda e: -e[0])
    width = max(len(label) for _, label, _ in entries) + 2
    return "\n".join(
        f"{label.ljust(width)}{w:6.3f}" + ("" if seen else "  (never visited)") for w, label, seen in entries
    )


def _decode(senses: tuple[str, ...], s: int) -> list[int]:
    """The sense values of agent state ``s`` (mixed radix in listed order)."""
    values = []
    for sense in reversed(senses):
        s, v = divmod(s, SENSES[sense])
        values.append(v)
    return values[::-1]


def _visited_agent_states(job: Job, result: Result) -> list[np.ndarray]:
    """For each agent, whether each of its states was sensed in training."""
    state_map = agent_tables(job).state_map
    visits = np.asarray(result.visits)
    seen = []
    for i, agent in enumerate(job.agents):
        counts = np.zeros(agent.n_states, dtype=np.int64)
        np.add.at(counts, state_map[i], visits[:N_FULL_STATES])
        seen.append(counts > 0)
    return seen
