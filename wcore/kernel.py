"""The fast kernel: the whole job (Q phase, W phase, test) in one numba loop.

It computes exactly what :mod:`wcore.wlearning` with :mod:`wcore.world` computes,
bit for bit: the same draws from the same SFC64 stream in the same order, the
same floating-point operations in the same order (no fastmath).  Only the
representation differs:

- the collection is flat arrays: agent ``i``'s W table is
  ``W[w_offset[i] : w_offset[i] + n_states_i]`` and its Q table the matching
  ``9 *`` range of ``Q``; ``state_map[i, x]`` is its state for the full state
  ``x`` (2000 entries); ``reward_table[i, events]`` its reward for each of the
  32 event masks (computed by :func:`wcore.wlearning.agent_reward`);
- the world is scalars and small arrays; ``food_at[cell]`` is the slot of the
  food on a cell or -1; an empty food slot has x = -1;
- directions and Chebyshev distances are looked up in tables indexed by the raw
  difference of coordinates ``(tx - rx + size - 1, ty - ry + size - 1)``, and the
  nest direction in a table by robot cell;
- ``max_b Q(s, b)`` and its argmax are cached per state and refreshed when an
  update changes them;
- ``y`` of one step is ``x`` of the next unless the world was laid anew.

Compiled with ``cache=True``: the first call in a fresh environment compiles
(seconds), later processes load the machine code from numba's cache (next to this
file in ``__pycache__``, or numba's per-user cache directory when that is not
writable, or ``NUMBA_CACHE_DIR``).
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import numba
import numpy as np

from wcore.job import Job
from wcore.rng import below, initial_state, uniform
from wcore.wlearning import Outcome, agent_reward
from wcore.world import (
    ARRIVED_AT_NEST,
    DELIVERED_FOOD,
    ENCOUNTERED_PREDATOR,
    EVENTS,
    MOVES,
    N_ACTIONS,
    N_FULL_STATES,
    NONE,
    PICKED_UP_FOOD,
    SENSES,
    SHOOK_OFF_PREDATOR,
    World,
    chebyshev,
    direction,
)

_MOVE_X = np.array([m[0] for m in MOVES], dtype=np.int64)
_MOVE_Y = np.array([m[1] for m in MOVES], dtype=np.int64)


class KernelWorld(NamedTuple):
    """The world's parameters and lookup tables as the kernel takes them."""

    size: int
    radius: int
    n_food: int
    n_predators: int
    regrows: bool
    run_steps: int  # 0 = one continuous run
    sight: np.ndarray  # int64[2 (2S-1)^2]: sight key of a raw coordinate difference (see _nearest)
    nest_sense: np.ndarray  # int64[S*S]: n sensed from each robot cell


class KernelAgents(NamedTuple):
    """The collection as flat arrays (see the module docstring)."""

    n_agents: int
    w_offset: np.ndarray  # int64[n_agents]
    state_map: np.ndarray  # int64[n_agents, 2000]
    reward_table: np.ndarray  # float64[n_agents, 32]


def world_tables(job: Job) -> KernelWorld:
    """The direction, visibility and nest-sense tables of the job's world (computed once per world)."""
    return _world_tables(job.world)


@functools.lru_cache(maxsize=64)
def _world_tables(w: World) -> KernelWorld:
    # Cached and shared between jobs: the kernel only reads these arrays.
    size, span = w.size, 2 * w.size - 1
    unseen = _sight_key(w.radius + 1, NONE)
    sight = np.full(2 * span * span, unseen, dtype=np.int64)
    for ix in range(span):
        for iy in range(span):
            dx, dy = _wrap(ix - (size - 1), size), _wrap(iy - (size - 1), size)
            if chebyshev(dx, dy) <= w.radius:
                sight[ix * span + iy] = _sight_key(chebyshev(dx, dy), direction(dx, dy))
    nest_sense = np.empty(size * size, dtype=np.int64)
    for cell in range(size * size):
        dx, dy = _wrap(w.nest[0] - cell % size, size), _wrap(w.nest[1] - cell // size, size)
        far = w.nest_radius is not None and chebyshev(dx, dy) > w.nest_radius
        nest_sense[cell] = NONE if far else direction(dx, dy)
    return KernelWorld(
        size, w.radius, w.food, w.predators, w.food_regrows, w.run_steps or 0, sight, nest_sense
    )


def _sight_key(distance: int, code: int) -> int:
    return (distance << 32) | code


def _wrap(d: int, size: int) -> int:
    d %= size
    return d - size if d > size // 2 else d


def agent_tables(job: Job) -> KernelAgents:
    """Flatten the job's agents: W offsets, full-state maps (once per set of senses) and reward tables."""
    w_offset, state_map = sense_tables(job)
    masks = range(1 << len(EVENTS))
    reward_table = np.array([[agent_reward(a, m) for m in masks] for a in job.agents], dtype=np.float64)
    return KernelAgents(len(job.agents), w_offset, state_map, reward_table)


def sense_tables(job: Job) -> tuple[np.ndarray, np.ndarray]:
    """Agent i's W row for full state x is ``w_offset[i] + state_map[i, x]``."""
    return _sense_tables(tuple(a.senses for a in job.agents))


@functools.lru_cache(maxsize=64)
def _sense_tables(senses: tuple[tuple[str, ...], ...]) -> tuple[np.ndarray, np.ndarray]:
    # Cached and shared between jobs (a sweep varies rewards, not senses): the kernel only reads them.
    sizes = [math.prod(SENSES[s] for s in agent) for agent in senses]
    w_offset = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
    x = np.arange(N_FULL_STATES)
    digits = {"i": x // 1000, "n": x // 100 % 10, "f": x // 10 % 10, "p": x % 10}
    state_map = np.zeros((len(senses), N_FULL_STATES), dtype=np.int64)
    for i, agent in enumerate(senses):
        for sense in agent:  # mixed radix in listed order, as wlearning.agent_state
            state_map[i] = state_map[i] * SENSES[sense] + digits[sense]
    return w_offset, state_map


def run(job: Job) -> Outcome:
    """Train and test the job's collection with the compiled loop."""
    world, agents = world_tables(job), agent_tables(job)
    n_w = sum(a.n_states for a in job.agents)
    W = np.empty(n_w)
    Q = np.zeros(n_w * N_ACTIONS)
    visits = np.zeros(N_FULL_STATES, dtype=np.int64)
    t = job.training
    delivered, encounters = _run_job(
        initial_state(job.seed), world, agents, t.gamma, t.q_steps, t.w_steps, job.test_steps, W, Q, visits
    )
    bounds = [*map(int, agents.w_offset), n_w]
    spans = list(zip(bounds[:-1], bounds[1:], strict=True))
    W_tables = [W[lo:hi].tolist() for lo, hi in spans]
    Q_tables = [Q[N_ACTIONS * lo : N_ACTIONS * hi].reshape(-1, N_ACTIONS).tolist() for lo, hi in spans]
    return Outcome(int(delivered), int(encounters), visits.tolist(), W_tables, Q_tables)


# --- the compiled loop -----------------------------------------------------------------


@numba.njit(cache=True, inline="always")
def _step_coord(v, d, size):
    """``(v + d) mod size`` for ``0 <= v < size`` and ``d`` in -1..1, without a division."""
    v += d
    if v < 0:
        return v + size
    if v >= size:
        return v - size
    return v


@numba.njit(cache=True, inline="always")
def _place_food(rng, slot, robot_cell, world, food_pos, food_at):
    """Put slot's piece on a random cell that is not the nest, the robot's, or other food's."""
    size = world.size
    nest_cell = (size // 2) * size + size // 2
    while True:
        cell = below(rng, size * size)
        if cell != nest_cell and cell != robot_cell and food_at[cell] < 0:
            food_at[cell] = slot
            food_pos[slot] = (cell % size) * (2 * size - 1) + cell // size
            return


@numba.njit(cache=True, inline="always")
def _nearest(base, pos, count, world):
    """Direction of the nearest visible thing (ties: lowest slot), or 9.

    ``pos[j] = x_j * span + y_j`` (``span = 2 size - 1``; an empty slot holds
    ``span**2``, which lands in the table's all-unseen upper half) and
    ``base = (size-1-rx) * span + (size-1-ry)``, so ``world.sight[base + pos[j]]``
    is the key ``distance << 32 | direction`` of thing j (``radius+1 << 32 | 9``
    when out of sight).  Or-ing in ``j << 8`` and taking the minimum picks the
    smallest distance, then the lowest slot, without a branch.
    """
    best = world.sight[world.sight.size - 1]
    for j in range(count):
        best = min(best, world.sight[base + pos[j]] | (j << 8))
    return best & 0xFF


@numba.njit(cache=True, inline="always")
def _refresh_max(Q, Qmax, Qarg, row):
    """Recompute the cached max and argmax (ties: lowest action) of Q's row."""
    base = row * 9
    m = Q[base]
    arg = 0
    for b in range(1, 9):
        if Q[base + b] > m:
            m = Q[base + b]
            arg = b
    Qmax[row] = m
    Qarg[row] = arg


@numba.njit(cache=True, inline="always")
def _set_q(Q, Qmax, Qarg, row, a, value):
    """Q[row, a] := value, keeping the cached max and argmax of the row right."""
    Q[row * 9 + a] = value
    if value > Qmax[row]:
        Qmax[row] = value
        Qarg[row] = a
    elif a == Qarg[row]:
        _refresh_max(Q, Qmax, Qarg, row)
    elif value == Qmax[row] and a < Qarg[row]:
        Qarg[row] = a


@numba.njit(cache=True, nogil=True)  # nogil: a worker's courier thread talks while a job runs
def _run_job(rng, world, agents, gamma, q_steps, w_steps, test_steps, W, Q, visits):
    """The whole job; fills W, Q, visits; returns (delivered, encounters) of the test."""
    size = world.size
    span = 2 * size - 1
    empty = span * span
    nest_x = size // 2
    nest_y = size // 2
    n_food = world.n_food
    n_pred = world.n_predators
    n_agents = agents.n_agents
    w_offset = agents.w_offset
    state_map = agents.state_map
    reward_table = agents.reward_table

    # tables: W uniform in [-0.001, 0), agent by agent, state by state; Q zero
    for j in range(W.size):
        W[j] = -0.001 * (1.0 - uniform(rng))
    n_q = np.zeros(Q.size, dtype=np.int64)
    n_w = np.zeros(W.size, dtype=np.int64)
    Qmax = np.zeros(W.size)
    Qarg = np.zeros(W.size, dtype=np.int64)

    food_pos = np.full(n_food, empty, dtype=np.int64)
    food_at = np.full(size * size, -1, dtype=np.int64)
    pred_x = np.zeros(n_pred, dtype=np.int64)
    pred_y = np.zeros(n_pred, dtype=np.int64)
    pred_pos = np.zeros(n_pred, dtype=np.int64)
    rx = nest_x
    ry = nest_y
    carrying = 0

    rows = np.zeros(n_agents, dtype=np.int64)  # each agent's Q/W row for x
    suggested = np.zeros(n_agents, dtype=np.int64)
    run_step = -1  # steps taken in the current run; -1 = no run yet
    x = 0
    delivered = 0
    encounters = 0
    training = q_steps + w_steps
    for t in range(training + test_steps):
        if t == training and world.run_steps > 0:
            run_step = -1  # the test phase starts a fresh run
        # --- a run starts: lay the world anew ---
        if run_step < 0 or run_step == world.run_steps:
            rx = nest_x
            ry = nest_y
            carrying = 0
            food_at[:] = -1
            food_pos[:] = empty
            for slot in range(n_food):
                _place_food(rng, slot, ry * size + rx, world, food_pos, food_at)
            for j in range(n_pred):
                cell = below(rng, size * size)
                pred_x[j] = cell % size
                pred_y[j] = cell // size
                pred_pos[j] = pred_x[j] * span + pred_y[j]
            run_step = 0
            base = (size - 1 - rx) * span + (size - 1 - ry)
            x = (
                world.nest_sense[ry * size + rx] * 100
                + _nearest(base, food_pos, n_food, world) * 10
                + _nearest(base, pred_pos, n_pred, world)
            )
        run_step += 1

        # --- 1. sense x (kept from the last step), choose the action ---
        if t < training:
            visits[x] += 1
        for i in range(n_agents):
            rows[i] = w_offset[i] + state_map[i, x]
        if t < q_steps:
            a = below(rng, 9)
            k = -1
        else:
            k = 0
            for i in range(1, n_agents):
                if W[rows[i]] > W[rows[k]]:
                    k = i
            if t < training:
                for i in range(n_agents):
                    suggested[i] = Qarg[rows[i]]
            a = Qarg[rows[k]]

        # --- 2.-7. the world moves ---
        events = 0
        was_at_nest = rx == nest_x and ry == nest_y
        rx = _step_coord(rx, _MOVE_X[a], size)
        ry = _step_coord(ry, _MOVE_Y[a], size)
        cell = ry * size + rx
        if carrying == 0 and food_at[cell] >= 0:
            slot = food_at[cell]
            food_at[cell] = -1
            food_pos[slot] = empty
            carrying = 1
            events |= PICKED_UP_FOOD
            if world.regrows:
                _place_food(rng, slot, cell, world, food_pos, food_at)
        at_nest = rx == nest_x and ry == nest_y
        if carrying == 1 and at_nest:
            carrying = 0
            events |= DELIVERED_FOOD
        if at_nest and not was_at_nest:
            events |= ARRIVED_AT_NEST
        met = False
        for j in range(n_pred):
            move = below(rng, 9)
            pred_x[j] = _step_coord(pred_x[j], _MOVE_X[move], size)
            pred_y[j] = _step_coord(pred_y[j], _MOVE_Y[move], size)
            pred_pos[j] = pred_x[j] * span + pred_y[j]
            met |= pred_x[j] == rx and pred_y[j] == ry
        if met:
            events |= ENCOUNTERED_PREDATOR

        # --- 8. sense y ---
        base = (size - 1 - rx) * span + (size - 1 - ry)
        p = _nearest(base, pred_pos, n_pred, world)
        y = carrying * 1000 + world.nest_sense[cell] * 100 + _nearest(base, food_pos, n_food, world) * 10 + p
        if x % 10 != NONE and p == NONE:
            events |= SHOOK_OFF_PREDATOR

        # --- 9. learn (Q phase: eq. 2; W phase: eq. 2 and, for i != k, eq. 3) or count ---
        if t < training:
            for i in range(n_agents):
                row = rows[i]
                row_y = w_offset[i] + state_map[i, y]
                r = reward_table[i, events]
                j = row * 9 + a
                n_q[j] += 1
                alpha = 1.0 / n_q[j]
                _set_q(Q, Qmax, Qarg, row, a, (1.0 - alpha) * Q[j] + alpha * (r + gamma * Qmax[row_y]))
                if k >= 0 and i != k:
                    n_w[row] += 1
                    alpha = 1.0 / n_w[row]
                    W[row] = (1.0 - alpha) * W[row] + alpha * (Q[row * 9 + suggested[i]] - (r + gamma * Qmax[row_y]))
        else:
            delivered += (events & DELIVERED_FOOD) != 0
            encounters += met
        x = y
    return delivered, encounters
