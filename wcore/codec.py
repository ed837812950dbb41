"""The compact form of a :class:`~wcore.job.Result`: how results travel and are stored.

The scalars of ``Result.to_dict()`` as they are, and every table in one field,
``arrays``: the Zstandard-compressed (level 1, the frame declaring its size)
little-endian bytes of ::

    owners int8[2000] | visits int64[2000] | W float64 | Q float64 | the method's tables float64

W and Q each agent's in turn (Q row-major, 9 actions a state), the method's own
tables in :data:`~wcore.job.METHOD_TABLES` order, row-major.  ``states`` (each
agent's number of states) and ``own`` (the method's table names) say where each
table lies.  Exact, a few KB for the paper's jobs, and checked with a handful of
vectorised operations: :func:`check_wire` validates the compact form against
its job without building a Result, so the coordinator stores the bytes it
received.  ``arrays`` is bytes: results travel in binary frames
(:class:`wire.protocol.ResultRequest`) and are stored in a BLOB column
(:func:`to_stored`, :func:`from_stored`).

Two earlier forms are read too, from old stores and old exports:
:func:`check_wire` and :func:`from_wire` take ``arrays`` as text (base64 of the
same bytes deflated by zlib), and one base64 field per table (``owners``,
``visits``, ``W``, ``Q``, ``tables``).
"""

from __future__ import annotations

import base64
import binascii
import functools
import json
import math
import threading
import zlib
from dataclasses import dataclass
from typing import Any

import numpy as np
import orjson
import zstandard

from wcore.job import ACTION_METHODS, COMPROMISE, METHOD_TABLES, TABLE_NAMES, Job, Result, table_shape
from wcore.scoring import fitness, owner_counts, rates, shares_of
from wcore.validate import JobError, as_floats, as_list, as_mapping, check_int, check_name, check_number
from wcore.world import N_ACTIONS, N_FULL_STATES

SCALARS = ("F", "P", "fitness", "delivered", "encounters", "seconds", "steps_per_second", "code_version", "engine",
           "compromise")  # fmt: skip
FIELDS = frozenset({*SCALARS, "ownership", "states", "own", "arrays"})
#: The fields of the form before ``arrays`` (read, never written).
OLD_FIELDS = frozenset({*SCALARS, "ownership", "owners", "visits", "W", "Q", "tables"})
OPTIONAL = frozenset({"compromise", "tables"})
REQUIRED = FIELDS - OPTIONAL
#: Agents a result may have, and the bytes of its owners and visits.
MAX_AGENTS = 64
_HEAD = N_FULL_STATES * (1 + 8)


@dataclass(frozen=True)
class Tables:
    """A checked result's tables, decoded (read-only views of the bytes received)."""

    owners: np.ndarray  # int8[2000]
    visits: np.ndarray  # int64[2000]
    W: list[np.ndarray]  # each agent's float64[states]
    Q: list[np.ndarray]  # each agent's float64[states, 9]
    tables: dict[str, np.ndarray]  # the method's, float64[rows, columns]


#: Zstandard's compressor and decompressor, one each a thread (each takes ~15 us to make, and
#: neither may be shared between threads).
_zstd = threading.local()


def _compressor() -> zstandard.ZstdCompressor:
    if not hasattr(_zstd, "compressor"):
        _zstd.compressor = zstandard.ZstdCompressor(level=1)
    return _zstd.compressor


def _decompressor() -> zstandard.ZstdDecompressor:
    if not hasattr(_zstd, "decompressor"):
        _zstd.decompressor = zstandard.ZstdDecompressor()
    return _zstd.decompressor


def to_wire(result: Result) -> dict[str, Any]:
    d = {name: getattr(result, name) for name in SCALARS}
    d["ownership"] = list(result.ownership)
    d["states"] = [w.size for w in result.W]
    d["own"] = [name for name, _ in result.tables]
    floats = np.concatenate([*result.W, *(q.ravel() for q in result.Q), *(t.ravel() for _, t in result.tables)])
    raw = b"".join((result.owners.astype("<i1").tobytes(), result.visits.astype("<i8").tobytes(),
                    floats.astype("<f8", copy=False).tobytes()))
    d["arrays"] = _compressor().compress(raw)
    return d


def dumps(value: Any) -> str:
    """Compact JSON text of checked plain data (every float finite: orjson would write a NaN as
    null), numpy scalars as numbers — what the coordinator stores, at a tenth of ``json.dumps``'s
    cost."""
    return orjson.dumps(value, option=orjson.OPT_SERIALIZE_NUMPY).decode()


def to_stored(data: dict[str, Any]) -> tuple[str, bytes | None]:
    """A checked result as the store keeps it: its JSON body and, apart, its ``arrays`` bytes
    (None for a result in an earlier form: its tables stay in the body)."""
    arrays = data.get("arrays")
    if isinstance(arrays, bytes):
        return dumps({k: v for k, v in data.items() if k != "arrays"}), arrays
    return dumps(data), None


def from_stored(body: str, arrays: bytes | None) -> dict[str, Any]:
    """A stored result (:func:`to_stored`) in the compact form again."""
    data = json.loads(body)
    if arrays is not None:
        data["arrays"] = bytes(arrays)
    return data


def stored_result(body: str, arrays: bytes | None) -> Result:
    """A stored result (:func:`to_stored`) as a Result."""
    return from_wire(from_stored(body, arrays))


def from_wire(data: Any) -> Result:
    tables = check_wire(data)
    d = {name: data[name] for name in SCALARS if name in data}
    return Result(
        **d,
        ownership=tuple(data["ownership"]),
        owners=tables.owners.astype(np.int64),
        visits=tables.visits.copy(),
        W=tuple(w.copy() for w in tables.W),
        Q=tuple(q.copy() for q in tables.Q),
        tables=tuple((name, table.copy()) for name, table in tables.tables.items()),
    )


def check_wire(data: Any, job: Job | None = None) -> Tables:
    """Validate a result in the compact form without building it; returns its decoded tables.

    Every number must be finite and of the right kind; with ``job``, the
    tables must fit it (one per agent, each of its agent's states x 9
    actions, owners naming its agents or, for a method choosing actions, a
    compromise; exactly its method's own tables, each of its shape) and the
    scores must be what its counts make.  Raises JobError naming the field.
    """
    if isinstance(data, dict) and "arrays" not in data and "owners" in data:
        return _check_old(data, job)
    d = data if isinstance(data, dict) and data.keys() <= FIELDS and data.keys() >= REQUIRED else as_mapping(
        data, "result", FIELDS, required=REQUIRED)
    ownership = _check_scalars(d)
    states, own = d["states"], d["own"]
    if job is not None:
        expected = _job_layout(job)
        if states != expected.states:
            raise JobError("result.states", f"is {states!r:.80}; the job's agents have {expected.states} states")
        if own != expected.own:
            raise JobError("result.own", f"is {own!r:.80}; method {job.training.method} learns {expected.own}")
    layout = _layout(_states(states), _own(own))
    n = len(states)
    if len(ownership) != n:
        raise JobError("result.ownership", f"has {len(ownership)} shares for a result of {n} agents")
    arrays = d["arrays"]
    raw = _unpack(arrays, layout.size) if isinstance(arrays, bytes) else _inflate(arrays, "result.arrays", layout.size)
    owners = np.frombuffer(raw, "<i1", N_FULL_STATES)
    visits = np.frombuffer(raw, "<i8", N_FULL_STATES, N_FULL_STATES)
    floats = np.frombuffer(raw, "<f8", layout.n_floats, _HEAD)
    counts = _check_counts(owners, visits, n, job)
    if not np.isfinite(floats).all():
        k = int(np.argmin(np.isfinite(floats)))
        raise JobError(next(name for name, hi in layout.ends if k < hi), "must hold finite numbers only")
    pieces = [floats[lo:hi] for lo, hi in layout.spans]
    tables = Tables(owners, visits, pieces[:n], [q.reshape(-1, N_ACTIONS) for q in pieces[n:2 * n]],
                    {name: t.reshape(shape) for name, shape, t in zip(layout.own, layout.shapes, pieces[2 * n:],
                                                                      strict=True)})
    if job is not None:
        _check_scores(d, ownership, counts, job)
    return tables


@dataclass(frozen=True)
class _Layout:
    """Where each table lies in the float section of ``arrays``."""

    states: list[int]
    own: list[str]
    shapes: tuple[tuple[int, int], ...]  # the method's tables'
    spans: tuple[tuple[int, int], ...]  # (start, end) of each W, each Q, each of the method's tables
    ends: tuple[tuple[str, int], ...]  # each table's field and end, for naming a bad value
    n_floats: int
    size: int  # bytes of the whole, inflated


@functools.lru_cache(maxsize=1024)
def _layout(states: tuple[int, ...], own: tuple[str, ...]) -> _Layout:
    n = len(states)
    shapes = tuple(table_shape(name, n) for name in own)
    sizes = [*states, *(N_ACTIONS * s for s in states), *(rows * columns for rows, columns in shapes)]
    names = [*(f"result.W[{i}]" for i in range(n)), *(f"result.Q[{i}]" for i in range(n)),
             *(f"result.tables.{name}" for name in own)]
    bounds = np.cumsum([0, *sizes]).tolist()
    spans = tuple(zip(bounds[:-1], bounds[1:], strict=True))
    return _Layout(list(states), list(own), shapes, spans, tuple(zip(names, bounds[1:], strict=True)), bounds[-1],
                   _HEAD + 8 * bounds[-1])


def _job_layout(job: Job) -> _Layout:
    return _layout(tuple(a.n_states for a in job.agents), METHOD_TABLES.get(job.training.method, ()))


def _states(states: Any) -> tuple[int, ...]:
    if not isinstance(states, list) or not 1 <= len(states) <= MAX_AGENTS or not all(
            type(s) is int and 1 <= s <= N_FULL_STATES for s in states):
        raise JobError("result.states", f"must list 1 to {MAX_AGENTS} agents' numbers of states (1 to "
                       f"{N_FULL_STATES}), got {states!r:.80}")
    return tuple(states)


def _own(own: Any) -> tuple[str, ...]:
    if not isinstance(own, list) or not all(isinstance(name, str) and name in TABLE_NAMES for name in own) or len(
            set(own)) != len(own):
        raise JobError("result.own", f"must name distinct tables of {sorted(TABLE_NAMES)}, got {own!r:.80}")
    return tuple(own)


_NUMBERS = ("F", "P", "fitness", "seconds", "steps_per_second")


def _check_scalars(d: dict[str, Any]) -> tuple[float, ...]:
    """The scalar fields; returns the ownership split."""
    numbers = [d[name] for name in _NUMBERS]
    numbers.append(d.get("compromise", 0.0))
    ownership = d["ownership"]
    delivered, encounters, version, engine = d["delivered"], d["encounters"], d["code_version"], d["engine"]
    if (type(ownership) is list and set(map(type, numbers + ownership)) == {float} and _finite(numbers + ownership)
            and type(delivered) is int and type(encounters) is int and delivered >= 0 and encounters >= 0
            and type(version) is str and type(engine) is str and 0 < len(version) <= 128 and 0 < len(engine) <= 128):
        return tuple(ownership)  # the common case, checked at once; else the field at fault is named below
    for name in _NUMBERS:
        check_number(f"result.{name}", d[name])
    check_number("result.compromise", d.get("compromise", 0.0))
    for name in ("delivered", "encounters"):
        check_int(f"result.{name}", d[name], 0)
    for name in ("code_version", "engine"):
        check_name(f"result.{name}", d[name])
    return as_floats("result.ownership", ownership)


def _finite(values: list[float]) -> bool:
    """Whether floats are all finite: their exact sum is (a NaN or an infinity makes it one; a sum
    too large for a float, or infinities of both signs, raise)."""
    try:
        return math.isfinite(math.fsum(values))
    except (OverflowError, ValueError):
        return all(map(math.isfinite, values))


def _check_counts(owners: np.ndarray, visits: np.ndarray, n: int, job: Job | None) -> np.ndarray:
    """Owners name one of the ``n`` agents, -1 or (for a method choosing actions) a compromise;
    visits are counts.  Returns the owners' :func:`~wcore.scoring.owner_counts`."""
    lowest = COMPROMISE if job is None or job.training.method in ACTION_METHODS else -1
    counts = owner_counts(owners)
    if counts[n:256 + lowest].any():  # agents past the last, or values below the lowest
        raise JobError("result.owners", f"names an agent outside {lowest} .. {n - 1}")
    if visits.min() < 0:
        raise JobError("result.visits", "holds a negative count")
    return counts


def _check_scores(d: dict[str, Any], ownership: tuple[float, ...], counts: np.ndarray, job: Job) -> None:
    """The scores must be what the counts make under the job (:mod:`wcore.scoring`), exactly:
    F and P from the deliveries and encounters, the fitness from F and P with the job's weights,
    the ownership split and the compromise share from the owner table (``counts``: its
    :func:`~wcore.scoring.owner_counts`).  So a buggy or hostile worker cannot steer a GA or a
    ranking with numbers its own tables contradict."""
    F, P = rates(job, d["delivered"], d["encounters"])
    for name, value in (("F", F), ("P", P)):
        if d[name] != value:
            raise JobError(f"result.{name}", f"is {d[name]!r:.40} but the test's counts "
                           f"(delivered {d['delivered']}, encounters {d['encounters']}) make {value!r}")
    expected = fitness(job, F, P)
    if d["fitness"] != expected:
        raise JobError("result.fitness", f"is {d['fitness']!r:.40}, not c_f*F - c_p*P = {expected!r}")
    if counts[255] == N_FULL_STATES:
        raise JobError("result.owners", "owns no state")
    split, compromise = shares_of(counts, len(job.agents))
    if ownership != split:
        raise JobError("result.ownership",
                       f"is {list(ownership)!r:.80}, not the owner table's split {list(split)!r:.80}")
    if d.get("compromise", 0.0) != compromise:
        raise JobError("result.compromise",
                       f"is {d.get('compromise', 0.0)!r:.40}, not the owner table's {compromise!r}")


def _check_old(data: dict[str, Any], job: Job | None) -> Tables:
    """A result stored before ``arrays``: each table in a field of its own (owners and visits deflated,
    W and Q not, the method's tables deflated)."""
    d = as_mapping(data, "result", OLD_FIELDS, required=OLD_FIELDS - OPTIONAL)
    ownership = _check_scalars(d)
    n = len(job.agents) if job is not None else len(ownership)
    if not 1 <= n <= MAX_AGENTS:
        raise JobError("result.ownership", f"must hold one share per agent (1 to {MAX_AGENTS}), got {len(ownership)}")
    for name in ("ownership", "W", "Q"):
        if len(as_list(f"result.{name}", d[name])) != n:
            raise JobError(f"result.{name}", f"has {len(d[name])} tables for a job of {n} agents")
    owners = np.frombuffer(_inflate(d["owners"], "result.owners", N_FULL_STATES), "<i1")
    visits = np.frombuffer(_inflate(d["visits"], "result.visits", 8 * N_FULL_STATES), "<i8")
    counts = _check_counts(owners, visits, n, job)
    W, Q = [], []
    for i in range(n):
        w, q = _plain(d["W"][i], f"result.W[{i}]"), _plain(d["Q"][i], f"result.Q[{i}]")
        states = job.agents[i].n_states if job is not None else w.size
        if w.size != states or not 1 <= w.size <= N_FULL_STATES:
            name = job.agents[i].name if job is not None else str(i)
            raise JobError(f"result.W[{i}]", f"has {w.size} values; agent {name!r} has {states} states")
        if q.size != N_ACTIONS * states:
            raise JobError(f"result.Q[{i}]", f"must be {states} states x {N_ACTIONS} actions")
        for path, table in ((f"result.W[{i}]", w), (f"result.Q[{i}]", q)):
            if not np.isfinite(table).all():
                raise JobError(path, "must hold finite numbers only")
        W.append(w)
        Q.append(q.reshape(-1, N_ACTIONS))
    names = set(METHOD_TABLES.get(job.training.method, ())) if job is not None else None
    packed = as_mapping(d.get("tables", {}), "result.tables", names if names is not None else set(TABLE_NAMES),
                        required=names or set())
    tables = {}
    for name, text in packed.items():
        rows, columns = table_shape(name, n)
        table = np.frombuffer(_inflate(text, f"result.tables.{name}", 8 * rows * columns), "<f8")
        if not np.isfinite(table).all():
            raise JobError(f"result.tables.{name}", "must hold finite numbers only")
        tables[name] = table.reshape(rows, columns)
    if job is not None:
        _check_scores(d, ownership, counts, job)
    return Tables(owners, visits, W, Q, tables)


def decode64(text: Any, path: str) -> bytes:
    """Base64 text as bytes; a JobError naming ``path`` if it is not."""
    if not isinstance(text, str):
        raise JobError(path, f"must be a base64 string, got {type(text).__name__}")
    try:
        return base64.b64decode(text, validate=True)
    except (binascii.Error, ValueError):
        raise JobError(path, "is not valid base64") from None


def _inflate(text: Any, path: str, size: int) -> bytes:
    """Base64 of deflated bytes, back as exactly ``size`` bytes (never inflated past them)."""
    inflater = zlib.decompressobj()
    try:
        raw = inflater.decompress(decode64(text, path), size + 1)
    except zlib.error:
        raise JobError(path, "is not valid deflate data") from None
    if not inflater.eof or inflater.unconsumed_tail or len(raw) != size:
        raise JobError(path, f"must inflate to {size} bytes, got {len(raw)}{'+' if not inflater.eof else ''}")
    return raw


def _unpack(packed: bytes, size: int) -> bytes:
    """A Zstandard frame declaring ``size`` bytes, back as exactly those (never inflated past them:
    a frame declaring more is refused unread), with nothing after it."""
    try:
        declared = zstandard.frame_content_size(packed)
        if declared == size:
            return _decompressor().decompress(packed, max_output_size=size, allow_extra_data=False)
    except zstandard.ZstdError as exc:
        raise JobError("result.arrays", f"must be a Zstandard frame of {size} bytes ({exc})") from None
    raise JobError("result.arrays", f"must be a Zstandard frame of {size} bytes; it declares "
                   f"{'no size' if declared == -1 else declared}")


def _plain(text: Any, path: str) -> np.ndarray:
    """Base64 of float64 values, not deflated (the old form's W and Q)."""
    raw = decode64(text, path)
    if len(raw) % 8:
        raise JobError(path, f"holds {len(raw)} bytes, not a whole number of 8-byte values")
    return np.frombuffer(raw, "<f8")
