"""The compact form of a :class:`~wcore.job.Result`: how results travel and are stored.

The same values as ``Result.to_dict()`` with the tables packed as base64 of
little-endian arrays (owners int8 and visits int64, both deflated; W and Q
float64, Q row-major; a method's own ``tables`` float64 row-major, deflated: a
state never met leaves zeros): exact, 5-9 KB for the paper's jobs instead of
20 KB of JSON numbers, and far cheaper to encode, decode and check.
``compromise`` and ``tables`` may be missing (results stored before the
thesis's methods): they read as 0 and none.
:func:`check_wire` validates the compact form against its job without building
a Result, so the coordinator can store what it received as it is.
"""

from __future__ import annotations

import base64
import binascii
import zlib
from typing import Any

import numpy as np

from wcore.job import ACTION_METHODS, COMPROMISE, METHOD_TABLES, TABLE_NAMES, Job, Result, table_shape
from wcore.scoring import fitness, rates, shares
from wcore.validate import JobError, as_floats, as_list, as_mapping, check_int, check_name, check_number
from wcore.world import N_ACTIONS, N_FULL_STATES

SCALARS = ("F", "P", "fitness", "delivered", "encounters", "seconds", "steps_per_second", "code_version", "engine",
           "compromise")  # fmt: skip
FIELDS = frozenset({*SCALARS, "ownership", "owners", "visits", "W", "Q", "tables"})
OPTIONAL = frozenset({"compromise", "tables"})


def to_wire(result: Result) -> dict[str, Any]:
    d = {name: getattr(result, name) for name in SCALARS}
    d["ownership"] = list(result.ownership)
    d["owners"] = _pack(result.owners, "<i1", deflate=True)
    d["visits"] = _pack(result.visits, "<i8", deflate=True)
    d["W"] = [_pack(w, "<f8") for w in result.W]
    d["Q"] = [_pack(q, "<f8") for q in result.Q]
    d["tables"] = {name: _pack(table, "<f8", deflate=True) for name, table in result.tables}
    return d


def from_wire(data: Any) -> Result:
    arrays = check_wire(data)
    d = dict(data)
    d["owners"] = arrays["owners"].tolist()
    d["visits"] = arrays["visits"].tolist()
    d["W"] = [w.tolist() for w in arrays["W"]]
    d["Q"] = [q.reshape(-1, N_ACTIONS).tolist() for q in arrays["Q"]]
    d["tables"] = {name: table.tolist() for name, table in arrays["tables"].items()}
    return Result.from_dict(d)


def check_wire(data: Any, job: Job | None = None) -> dict[str, Any]:
    """Validate a result in the compact form without building it; returns its decoded tables.

    Every number must be finite and of the right kind; with ``job``, the
    tables must fit it (one per agent, each of its agent's states x 9
    actions, owners naming its agents or, for a method choosing actions, a
    compromise; exactly its method's own tables, each of its shape).  Raises
    JobError naming the field.
    """
    d = as_mapping(data, "result", FIELDS, required=FIELDS - OPTIONAL)
    for name in ("F", "P", "fitness", "seconds", "steps_per_second"):
        check_number(f"result.{name}", d[name])
    check_number("result.compromise", d.get("compromise", 0.0))
    for name in ("delivered", "encounters"):
        check_int(f"result.{name}", d[name], 0)
    for name in ("code_version", "engine"):
        check_name(f"result.{name}", d[name])
    ownership = as_floats("result.ownership", d["ownership"])
    n = len(job.agents) if job is not None else len(ownership)
    if not 1 <= n <= 64:
        raise JobError("result.ownership", f"must hold one share per agent (1 to 64), got {len(ownership)}")
    for name in ("ownership", "W", "Q"):
        if len(as_list(f"result.{name}", d[name])) != n:
            raise JobError(f"result.{name}", f"has {len(d[name])} tables for a job of {n} agents")
    owners = _unpack(d["owners"], "<i1", "result.owners", N_FULL_STATES, deflate=True)
    visits = _unpack(d["visits"], "<i8", "result.visits", N_FULL_STATES, deflate=True)
    lowest = COMPROMISE if job is None or job.training.method in ACTION_METHODS else -1
    if owners.min() < lowest or owners.max() >= n:
        raise JobError("result.owners", f"names an agent outside {lowest} .. {n - 1}")
    if visits.min() < 0:
        raise JobError("result.visits", "holds a negative count")
    W, Q = [], []
    for i in range(n):
        w = _unpack(d["W"][i], "<f8", f"result.W[{i}]")
        q = _unpack(d["Q"][i], "<f8", f"result.Q[{i}]")
        states = job.agents[i].n_states if job is not None else w.size
        if w.size != states or w.size == 0:
            name = job.agents[i].name if job is not None else str(i)
            raise JobError(f"result.W[{i}]", f"has {w.size} values; agent {name!r} has {states} states")
        if q.size != N_ACTIONS * states:
            raise JobError(f"result.Q[{i}]", f"must be {states} states x {N_ACTIONS} actions")
        for path, table in ((f"result.W[{i}]", w), (f"result.Q[{i}]", q)):
            if not np.isfinite(table).all():
                raise JobError(path, "must hold finite numbers only")
        W.append(w)
        Q.append(q)
    tables = _check_tables(d.get("tables", {}), n, job)
    if job is not None:
        _check_scores(d, ownership, owners, job)
    return {"owners": owners, "visits": visits, "W": W, "Q": Q, "tables": tables}


def _check_scores(d: dict[str, Any], ownership: tuple[float, ...], owners: np.ndarray, job: Job) -> None:
    """The scores must be what the counts make under the job (:mod:`wcore.scoring`), exactly:
    F and P from the deliveries and encounters, the fitness from F and P with the job's weights,
    the ownership split and the compromise share from the owner table.  So a buggy or hostile
    worker cannot steer a GA or a ranking with numbers its own tables contradict."""
    F, P = rates(job, d["delivered"], d["encounters"])
    for name, value in (("F", F), ("P", P)):
        if d[name] != value:
            raise JobError(f"result.{name}", f"is {d[name]!r:.40} but the test's counts "
                           f"(delivered {d['delivered']}, encounters {d['encounters']}) make {value!r}")
    expected = fitness(job, F, P)
    if d["fitness"] != expected:
        raise JobError("result.fitness", f"is {d['fitness']!r:.40}, not c_f*F - c_p*P = {expected!r}")
    if not (owners != -1).any():
        raise JobError("result.owners", "owns no state")
    split, compromise = shares(owners, len(job.agents))
    if ownership != split:
        raise JobError("result.ownership",
                       f"is {list(ownership)!r:.80}, not the owner table's split {list(split)!r:.80}")
    if d.get("compromise", 0.0) != compromise:
        raise JobError("result.compromise",
                       f"is {d.get('compromise', 0.0)!r:.40}, not the owner table's {compromise!r}")


def _check_tables(packed: Any, n: int, job: Job | None) -> dict[str, np.ndarray]:
    """A method's own tables, decoded: each a finite [rows, columns] array of its shape."""
    names = set(METHOD_TABLES.get(job.training.method, ())) if job is not None else None
    as_mapping(packed, "result.tables", names if names is not None else set(TABLE_NAMES), required=names or set())
    tables = {}
    for name, text in packed.items():
        rows, columns = table_shape(name, n)
        table = _unpack(text, "<f8", f"result.tables.{name}", rows * columns, deflate=True)
        if not np.isfinite(table).all():
            raise JobError(f"result.tables.{name}", "must hold finite numbers only")
        tables[name] = table.reshape(rows, columns)
    return tables


def _pack(values: Any, dtype: str, deflate: bool = False) -> str:
    raw = np.asarray(values, dtype=dtype).tobytes()
    return base64.b64encode(zlib.compress(raw, 1) if deflate else raw).decode("ascii")


def _unpack(text: Any, dtype: str, path: str, length: int | None = None, deflate: bool = False) -> np.ndarray:
    """A packed table back as an array; JobError naming ``path`` if it is not one.

    A deflated table must have a known ``length``: it is never inflated past it.
    """
    if not isinstance(text, str):
        raise JobError(path, f"must be a base64 string, got {type(text).__name__}")
    try:
        raw = base64.b64decode(text, validate=True)
    except (binascii.Error, ValueError):
        raise JobError(path, "is not valid base64") from None
    itemsize = np.dtype(dtype).itemsize
    if deflate:
        inflater = zlib.decompressobj()
        try:
            raw = inflater.decompress(raw, length * itemsize + 1)
        except zlib.error:
            raise JobError(path, "is not valid deflate data") from None
        if not inflater.eof or inflater.unconsumed_tail:
            raise JobError(path, f"inflates to more than {length} entries, or is cut short")
    if len(raw) % itemsize:
        raise JobError(path, f"holds {len(raw)} bytes, not a whole number of {itemsize}-byte values")
    if length is not None and len(raw) != length * itemsize:
        raise JobError(path, f"has {len(raw) // itemsize} entries, not {length}")
    return np.frombuffer(raw, dtype=dtype)
