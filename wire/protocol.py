"""The wire protocol between coordinator, workers and users: every byte that crosses.

Every message is one JSON object (UTF-8) carried as a Zenoh query payload or
reply; every message names the protocol version ``"v": 1``.  A result message
carries its results' tables as bytes after the JSON (:class:`ResultRequest`).  Workers *pull*:
they ask for leases when they have room, so a job is never pushed to a worker
that cannot take it.  All queries are sent with ``CongestionControl.BLOCK``
(replies inherit the query's QoS), so nothing is dropped under load.

=====================  ==========  =======================  ==============================================
key expression         kind        from -> to               payload -> reply
=====================  ==========  =======================  ==============================================
wsweep/workers/<wid>   liveliness  worker                   token: present while the worker's session lives
wsweep/lease           query       worker -> coordinator    LeaseRequest -> LeaseReply
wsweep/renew           query       worker -> coordinator    RenewRequest -> RenewReply
wsweep/result          query       worker -> coordinator    ResultRequest -> ResultReply
wsweep/release         query       worker -> coordinator    ReleaseRequest -> ReleaseReply
wsweep/wake            put         coordinator -> workers   {"v": 1} : new jobs are queued; idle workers ask now
wsweep/ended/<id>      put         coordinator -> users     {"v": 1} : sweep <id> left running; who follows it
                                                            asks its status now (a hint, dropped if congested)
wsweep/submit          query       user -> coordinator      SubmitRequest -> SubmitReply
wsweep/status          query       user -> coordinator      StatusRequest -> a status document
wsweep/results         query       user -> coordinator      ResultsRequest -> a results document
wsweep/job             query       user -> coordinator      JobRequest -> a job document
wsweep/manage          query       user -> coordinator      ManageRequest -> ManageReply
wsweep/extend          query       user -> coordinator      ExtendRequest -> ExtendReply
=====================  ==========  =======================  ==============================================

Each message type below is encoded (:meth:`Message.encode`) and decoded
(:meth:`Message.decode`, checking every field) here and nowhere else; both
ends use the same class.  A request the coordinator cannot accept gets an
error reply (``reply_err``) whose payload is :func:`encode_error`'s
``{"error": message}``; the message names the bad field.  The documents users
are shown (status, results, job) are built by ``coordinator.documents``.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from enum import StrEnum
from typing import Any, ClassVar, NamedTuple, Self

import orjson
import zenoh

PREFIX = "wsweep"
KEY_WORKERS = f"{PREFIX}/workers"
KEY_LEASE = f"{PREFIX}/lease"
KEY_RENEW = f"{PREFIX}/renew"
KEY_RESULT = f"{PREFIX}/result"
KEY_RELEASE = f"{PREFIX}/release"
KEY_WAKE = f"{PREFIX}/wake"
KEY_ENDED = f"{PREFIX}/ended"
KEY_SUBMIT = f"{PREFIX}/submit"
KEY_STATUS = f"{PREFIX}/status"
KEY_RESULTS = f"{PREFIX}/results"
KEY_JOB = f"{PREFIX}/job"
KEY_MANAGE = f"{PREFIX}/manage"
KEY_EXTEND = f"{PREFIX}/extend"

VERSION = 1
#: Largest request the coordinator reads; larger ones are rejected unread.
MAX_REQUEST_BYTES = 8 * 1024 * 1024
#: Most leases one request may ask for, and most outcomes one result message may carry.
MAX_BATCH = 256
#: Longest worker id, lease id or error text accepted.
MAX_ID = 128
MAX_ERROR_TEXT = 16 * 1024
#: Longest sweep config text a submit may carry (``wcore.config.MAX_CONFIG_TEXT``).
MAX_CONFIG_TEXT = 1024 * 1024
#: Most ``--set`` overrides a submit may carry.
MAX_OVERRIDES = 1000


class ProtocolError(ValueError):
    """A message is garbled, truncated, oversized or malformed; the text says what is wrong."""


class NotNowError(RuntimeError):
    """The coordinator cannot take a well-formed request now (its store is busy, the sender's
    liveliness token is not seen yet, it is stopping): the sender should send it again later."""


def worker_key(worker: str) -> str:
    return f"{KEY_WORKERS}/{worker}"


def ended_key(sweep_id: int) -> str:
    return f"{KEY_ENDED}/{sweep_id}"


# -- encoding -------------------------------------------------------------------------


def encode(message: dict[str, Any]) -> bytes:
    """One JSON document; ``allow_nan=False`` so every float is standard JSON."""
    return json.dumps({"v": VERSION, **message}, allow_nan=False, separators=(",", ":")).encode()


def decode(raw: bytes | None, what: str) -> dict[str, Any]:
    """Parse a message: bounded size, valid UTF-8 JSON object, no key twice in an object, protocol
    version 1.

    Read by orjson, three to five times faster than the standard library, which reads the rest:
    a document orjson refuses (the standard library names the fault) and one that may hold a key
    twice, which orjson reads as its last value and the standard library refuses here.  A
    document orjson writes back byte for byte has every key once (a key read once is written
    once): every message wsweep sends, orjson's own writing, is known so at a third of the cost
    of counting its pairs.  Of any other, the colons are counted: each pair has its colon, so a
    document with as many colons as pairs read has every key once; one with more (a colon in a
    string, or a key given twice) goes to the standard library.  Integers past 64 bits read as
    floats, refused where an integer is expected.
    """
    if raw is None:
        raise ProtocolError(f"{what}: empty payload")
    if len(raw) > MAX_REQUEST_BYTES:
        raise ProtocolError(f"{what}: payload of {len(raw)} bytes exceeds the limit of {MAX_REQUEST_BYTES}")
    try:
        message = orjson.loads(raw)
        read = _written_back(message, raw) or raw.count(b":") == _pairs(message)
    except orjson.JSONDecodeError:
        read = False
    if not read:
        message = _strict_loads(raw, what)
    if not isinstance(message, dict):
        raise ProtocolError(f"{what}: expected a JSON object, got {type(message).__name__}")
    version = message.pop("v", None)
    if type(version) is not int or version != VERSION:  # not 1.0, not true
        raise ProtocolError(f"{what}.v: expected protocol version {VERSION}, got {version!r:.80}")
    return message


def encode_error(text: str, retry: bool = False) -> bytes:
    """The payload of an error reply: a refusal for good (``retry`` false: the request is wrong and
    will be refused again) or for now (the same request may succeed later)."""
    return encode({"error": text[:MAX_ERROR_TEXT], "retry": retry})


def decode_error(raw: bytes) -> tuple[str, bool]:
    """(text, retry) of an error reply; a reply that is not one is described, cut short, and retried."""
    try:
        message = decode(raw, "error")
        return get_str(message, "error", "error", MAX_ERROR_TEXT), message.get("retry") is True
    except ProtocolError:
        return f"a malformed error reply: {raw[:200]!r}", True


def _written_back(message: Any, raw: bytes) -> bool:
    """Whether orjson writes a document it read as the very bytes it read."""
    try:
        return orjson.dumps(message) == raw
    except orjson.JSONEncodeError:  # nested deeper than orjson writes (254 levels; it reads 1 024)
        return False


def _pairs(value: Any) -> int:
    """The key-value pairs of a parsed document, all levels (iteratively: it may nest deep)."""
    n, todo = 0, [value]
    while todo:
        item = todo.pop()
        if type(item) is dict:
            n += len(item)
            todo.extend(item.values())
        elif type(item) is list:
            todo.extend(item)
    return n


def _strict_loads(raw: bytes, what: str) -> Any:
    """The standard library's reading of a document orjson refused, or one that may hold a key twice
    (it has more colons than pairs): the fault named, or the document read — its integers as orjson
    reads them (past 64 bits, floats), so a message means the same whichever parser read it."""
    try:
        return json.loads(raw.decode("utf-8"), parse_constant=_reject_constant, object_pairs_hook=_unique_keys,
                          parse_int=_int_as_orjson)
    except (UnicodeDecodeError, json.JSONDecodeError, ValueError) as exc:
        raise ProtocolError(f"{what}: not a JSON document ({exc})") from None
    except RecursionError:
        raise ProtocolError(f"{what}: not a JSON document (nested too deeply)") from None


def _int_as_orjson(text: str) -> int | float:
    value = int(text)
    return value if -(2**63) <= value < 2**64 else float(value)


def _reject_constant(name: str) -> float:
    raise ValueError(f"{name} is not allowed")


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    message = dict(pairs)
    if len(message) != len(pairs):
        seen = set()
        twice = next(key for key, _ in pairs if key in seen or seen.add(key))
        raise ValueError(f"key {twice!r:.80} given twice")
    return message


# -- field checks ---------------------------------------------------------------------


def get_str(message: dict[str, Any], key: str, what: str, max_len: int = MAX_ID) -> str:
    value = message.get(key)
    if not isinstance(value, str) or not value or len(value) > max_len:
        raise ProtocolError(f"{what}.{key}: expected a non-empty string of at most {max_len} characters, "
                            f"got {value!r:.80}")
    return value


def get_int(message: dict[str, Any], key: str, what: str, lo: int = 0, hi: int = 2**63 - 1) -> int:
    value = message.get(key)
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise ProtocolError(f"{what}.{key}: expected an integer in [{lo}, {hi}], got {value!r:.80}")
    return value


def get_float(message: dict[str, Any], key: str, what: str, lo: float = 0.0, hi: float = 1e9) -> float:
    value = message.get(key)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not lo <= value <= hi:
        raise ProtocolError(f"{what}.{key}: expected a number in [{lo}, {hi}], got {value!r:.80}")
    return float(value)


def get_list(message: dict[str, Any], key: str, what: str, max_len: int = MAX_BATCH) -> list[Any]:
    value = message.get(key)
    if not isinstance(value, list) or len(value) > max_len:
        raise ProtocolError(f"{what}.{key}: expected a list of at most {max_len} items, got {value!r:.80}")
    return value


def get_ids(message: dict[str, Any], key: str, what: str) -> tuple[str, ...]:
    """A list of lease ids (non-empty strings of at most MAX_ID characters)."""
    return tuple(get_str({key: item}, key, f"{what}.{key}[]") for item in get_list(message, key, what))


def get_sweep_ref(message: dict[str, Any], what: str) -> int | str | None:
    """A sweep reference: an id, "latest", or null for all."""
    value = message.get("sweep")
    if value is None or value == "latest":
        return value
    if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value < 2**63:
        raise ProtocolError(f"{what}.sweep: expected a sweep id, 'latest' or null, got {value!r:.80}")
    return value


# -- message types ----------------------------------------------------------------------


class Message:
    """A message type: its fields, their encoding, and their checks.

    Subclasses are frozen dataclasses with a ``WHAT`` (the name errors use, e.g.
    ``lease.max``) and a :meth:`parse` that builds one from a decoded JSON
    object, raising :class:`ProtocolError` naming the bad field.
    """

    WHAT: ClassVar[str]

    def fields(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    def encode(self) -> bytes:
        return encode(self.fields())

    @classmethod
    def decode(cls, raw: bytes | None, what: str | None = None) -> Self:
        return cls.parse(decode(raw, what or cls.WHAT))

    @classmethod
    def parse(cls, message: dict[str, Any]) -> Self:
        raise NotImplementedError


@dataclass(frozen=True)
class LeaseRequest(Message):
    """A worker asks for up to ``max`` jobs."""

    WHAT: ClassVar[str] = "lease"
    worker: str
    max: int

    @classmethod
    def parse(cls, m: dict[str, Any]) -> LeaseRequest:
        return cls(get_str(m, "worker", cls.WHAT), get_int(m, "max", cls.WHAT, 1, MAX_BATCH))


# Grant, Outcome and AckItem, made once a job, are named tuples: a third of a frozen dataclass's cost.
class Grant(NamedTuple):
    """One leased job.  ``job`` is the job spec: its JSON text as stored when the coordinator
    encodes a grant (spliced in, not parsed and re-encoded), the parsed mapping once decoded."""

    lease: str
    job_id: int
    sweep_id: int
    job: Any

    def encode(self) -> str:
        return (f'{{"lease":{orjson.dumps(self.lease).decode()},"job_id":{self.job_id},"sweep_id":{self.sweep_id},'
                f'"job":{self.job}}}')

    @classmethod
    def parse(cls, m: Any, what: str) -> Grant:
        if not isinstance(m, dict) or not isinstance(m.get("job"), dict):
            raise ProtocolError(f"{what}: expected an object with a job spec, got {m!r:.80}")
        return cls(get_str(m, "lease", what), get_int(m, "job_id", what, 1), get_int(m, "sweep_id", what, 1), m["job"])


@dataclass(frozen=True)
class LeaseReply(Message):
    """The jobs leased (maybe none), how long a lease lasts, and when to ask again if none."""

    WHAT: ClassVar[str] = "lease reply"
    grants: tuple[Grant, ...]
    lease_seconds: float
    retry_after: float

    def encode(self) -> bytes:
        items = ",".join(grant.encode() for grant in self.grants)
        return (f'{{"v":{VERSION},"leases":[{items}],"lease_seconds":{float(self.lease_seconds)!r},'
                f'"retry_after":{float(self.retry_after)!r}}}').encode()

    @classmethod
    def parse(cls, m: dict[str, Any]) -> LeaseReply:
        grants = tuple(Grant.parse(g, f"{cls.WHAT}.leases[{k}]")
                       for k, g in enumerate(get_list(m, "leases", cls.WHAT)))
        return cls(grants, get_float(m, "lease_seconds", cls.WHAT, 0.001, 1e6),
                   get_float(m, "retry_after", cls.WHAT, 0.0, 3600.0))


@dataclass(frozen=True)
class LeasesMessage(Message):
    """A worker's message about leases it holds: ``{worker, leases}``."""

    worker: str
    leases: tuple[str, ...]

    @classmethod
    def parse(cls, m: dict[str, Any]) -> Self:
        return cls(get_str(m, "worker", cls.WHAT), get_ids(m, "leases", cls.WHAT))


@dataclass(frozen=True)
class RenewRequest(LeasesMessage):
    """A worker extends the leases it holds."""

    WHAT: ClassVar[str] = "renew"


@dataclass(frozen=True)
class RenewReply(Message):
    """The leases the worker no longer holds: it drops the jobs not yet started."""

    WHAT: ClassVar[str] = "renew reply"
    lost: tuple[str, ...]

    @classmethod
    def parse(cls, m: dict[str, Any]) -> RenewReply:
        return cls(get_ids(m, "lost", cls.WHAT))


@dataclass(frozen=True)
class ReleaseRequest(LeasesMessage):
    """A stopping worker hands back the leases it has not started."""

    WHAT: ClassVar[str] = "release"


@dataclass(frozen=True)
class ReleaseReply(Message):
    WHAT: ClassVar[str] = "release reply"
    released: int

    @classmethod
    def parse(cls, m: dict[str, Any]) -> ReleaseReply:
        return cls(get_int(m, "released", cls.WHAT, 0, MAX_BATCH))


class Outcome(NamedTuple):
    """What became of one leased job on its worker: its result (compact form) or its error."""

    lease: str
    job_id: int
    result: dict[str, Any] | None = None
    error: str | None = None

    def fields(self) -> dict[str, Any]:
        d: dict[str, Any] = {"lease": self.lease, "job_id": self.job_id}
        if self.result is not None:
            d["result"] = self.result
        else:
            d["error"] = self.error
        return d

    @classmethod
    def parse(cls, raw: Any, what: str) -> Outcome:
        """The structure of an outcome; the result's content is checked against its job by the receiver."""
        if not isinstance(raw, dict):
            raise ProtocolError(f"{what}: expected an object")
        lease, job_id = get_str(raw, "lease", what), get_int(raw, "job_id", what, 1)
        if ("result" in raw) == ("error" in raw):
            raise ProtocolError(f"{what}: needs exactly one of 'result' and 'error'")
        if "error" in raw:
            return cls(lease, job_id, error=get_str(raw, "error", what, MAX_ERROR_TEXT))
        return cls(lease, job_id, result=raw["result"])


@dataclass(frozen=True)
class ResultRequest(Message):
    """A batch of a worker's outcomes.  Each outcome is parsed on its own (:meth:`Outcome.parse`),
    so one malformed outcome is refused alone, not with the batch.

    Sent as a frame: the JSON message (one line), a newline, then each result's ``arrays``
    bytes (:mod:`wcore.codec`) one after another, in the order of the outcomes; in the JSON a
    result's ``arrays`` is its number of bytes.  So the tables cross as the bytes they are,
    neither base64 nor JSON, and are stored as received.  A message with no newline is all
    JSON (its results' ``arrays`` base64 text, the form before frames) and is read so.
    """

    WHAT: ClassVar[str] = "result"
    worker: str
    outcomes: tuple[Any, ...]

    def fields(self) -> dict[str, Any]:
        return {"worker": self.worker,
                "outcomes": [o.fields() if isinstance(o, Outcome) else o for o in self.outcomes]}

    def encode(self) -> bytes:
        """The frame; its JSON written by orjson, a fifth of the standard library's time: a worker
        has checked its results' numbers finite (orjson writes a NaN as null, which the coordinator
        refuses naming the field)."""
        fields = self.fields()
        parts = [framed(outcome) for outcome in fields["outcomes"]]
        fields["outcomes"] = [head for head, _ in parts]
        packed = [data for _, data in parts if data is not None]
        head = _dumps({"v": VERSION, **fields})
        return b"".join((head, b"\n", *packed)) if packed else head

    @classmethod
    def decode(cls, raw: bytes | None, what: str | None = None) -> ResultRequest:
        what = what or cls.WHAT
        if raw is not None and len(raw) > MAX_REQUEST_BYTES:
            raise ProtocolError(f"{what}: payload of {len(raw)} bytes exceeds the limit of {MAX_REQUEST_BYTES}")
        head, newline, packed = raw.partition(b"\n") if raw is not None else (None, b"", b"")
        request = cls.parse(decode(head, what))
        if newline:
            _unpack_arrays(request.outcomes, memoryview(packed), what)
        return request

    @classmethod
    def parse(cls, m: dict[str, Any]) -> ResultRequest:
        return cls(get_str(m, "worker", cls.WHAT), tuple(get_list(m, "outcomes", cls.WHAT)))


def framed(outcome: Any) -> tuple[Any, bytes | None]:
    """An outcome's fields as a frame's JSON carries them — its result's ``arrays`` bytes replaced by
    their count — and those bytes (None if it has none: an error, or a result in the all-JSON form)."""
    result = outcome.get("result") if isinstance(outcome, dict) else None
    if isinstance(result, dict) and isinstance(result.get("arrays"), bytes):
        return {**outcome, "result": {**result, "arrays": len(result["arrays"])}}, result["arrays"]
    return outcome, None


def framed_size(outcome: Any) -> int:
    """The bytes an outcome takes in a result message's frame (its JSON, its arrays)."""
    head, packed = framed(outcome)
    return len(_dumps(head)) + len(packed or b"")


def _dumps(value: Any) -> bytes:
    """Compact JSON of plain data whose numbers are finite (orjson writes a NaN as null), by orjson
    where it can (a fifth of the standard library's time), else by the standard library (a lone
    surrogate in a text, an integer past 64 bits) in as many bytes as orjson's, text for text: UTF-8,
    a lone surrogate as its escape (so :func:`framed_size` holds for every outcome of a frame)."""
    try:
        return orjson.dumps(value)
    except orjson.JSONEncodeError:
        text = json.dumps(value, ensure_ascii=False, allow_nan=False, separators=(",", ":"))
        return text.encode("utf-8", "backslashreplace")


def _unpack_arrays(outcomes: tuple[Any, ...], packed: memoryview, what: str) -> None:
    """Give each result of a frame whose ``arrays`` is a byte count its bytes, in order; the counts
    must take up the bytes after the JSON exactly."""
    at = 0
    for k, outcome in enumerate(outcomes):
        result = outcome.get("result") if isinstance(outcome, dict) else None
        n = result.get("arrays") if isinstance(result, dict) else None
        if type(n) is not int:
            continue
        if not 0 <= n <= len(packed) - at:
            raise ProtocolError(f"{what}.outcomes[{k}].result.arrays: {n} bytes, but the frame has "
                                f"{len(packed) - at} bytes left")
        result["arrays"] = bytes(packed[at:at + n])
        at += n
    if at != len(packed):
        raise ProtocolError(f"{what}: the frame has {len(packed) - at} bytes after its results' arrays")


class Ack(StrEnum):
    """The coordinator's answer to one outcome a worker sent."""

    STORED = "stored"  # result stored now (the one result of the job)
    RECORDED = "recorded"  # error recorded; the job is retried or marked failed
    DUPLICATE = "duplicate"  # the job already has its result; ignored
    LATE = "late"  # the lease had ended (lapsed or released); ignored
    REJECTED = "rejected"  # unknown lease, a lease of another job or worker, or malformed; ignored


class AckItem(NamedTuple):
    job_id: int | None
    status: Ack
    error: str | None = None

    def fields(self) -> dict[str, Any]:
        d: dict[str, Any] = {"job_id": self.job_id, "status": self.status.value}
        if self.error is not None:
            d["error"] = self.error
        return d


@dataclass(frozen=True)
class ResultReply(Message):
    """One acknowledgement per outcome, in order; sent after the batch is stored."""

    WHAT: ClassVar[str] = "result reply"
    acks: tuple[AckItem, ...]

    def fields(self) -> dict[str, Any]:
        return {"acks": [a.fields() for a in self.acks]}

    def encode(self) -> bytes:
        """By :func:`_dumps` (ids, statuses and texts: no float to refuse), a fifth of the standard
        library's time for a reply of 256 acknowledgements."""
        return _dumps({"v": VERSION, **self.fields()})

    @classmethod
    def parse(cls, m: dict[str, Any]) -> ResultReply:
        acks = []
        for k, raw in enumerate(get_list(m, "acks", cls.WHAT)):
            what = f"{cls.WHAT}.acks[{k}]"
            if not isinstance(raw, dict) or raw.get("status") not in set(Ack):
                raise ProtocolError(f"{what}: expected an object with a status in {[a.value for a in Ack]}")
            job_id = raw.get("job_id")
            if job_id is not None:
                job_id = get_int(raw, "job_id", what, 1)
            error = get_str(raw, "error", what, MAX_ERROR_TEXT) if "error" in raw else None
            acks.append(AckItem(job_id, Ack(raw["status"]), error))
        return cls(tuple(acks))


@dataclass(frozen=True)
class SubmitRequest(Message):
    """A user submits a sweep config (its YAML text, where it came from, and ``--set`` overrides)."""

    WHAT: ClassVar[str] = "submit"
    config: str
    source: str = "config"
    overrides: tuple[str, ...] = ()

    def fields(self) -> dict[str, Any]:
        return {"config": self.config, "source": self.source, "overrides": list(self.overrides)}

    @classmethod
    def parse(cls, m: dict[str, Any]) -> SubmitRequest:
        config = get_str(m, "config", cls.WHAT, MAX_CONFIG_TEXT)
        source = get_str(m, "source", cls.WHAT, 4096) if "source" in m else "config"
        overrides = get_list(m, "overrides", cls.WHAT, MAX_OVERRIDES) if "overrides" in m else []
        if not all(isinstance(o, str) for o in overrides):
            raise ProtocolError(f"{cls.WHAT}.overrides: expected a list of KEY=VALUE strings")
        return cls(config, source, tuple(overrides))


@dataclass(frozen=True)
class SubmitReply(Message):
    WHAT: ClassVar[str] = "submit reply"
    sweep_id: int
    jobs: int

    @classmethod
    def parse(cls, m: dict[str, Any]) -> SubmitReply:
        return cls(get_int(m, "sweep_id", cls.WHAT, 1), get_int(m, "jobs", cls.WHAT, 0))


@dataclass(frozen=True)
class StatusRequest(Message):
    """One sweep's status (an id or "latest"), or every sweep's (None)."""

    WHAT: ClassVar[str] = "status"
    sweep: int | str | None

    @classmethod
    def parse(cls, m: dict[str, Any]) -> Self:
        return cls(get_sweep_ref(m, cls.WHAT))


@dataclass(frozen=True)
class ResultsRequest(StatusRequest):
    """One sweep's results document."""

    WHAT: ClassVar[str] = "results"


@dataclass(frozen=True)
class JobRequest(Message):
    """One job with its spec and result."""

    WHAT: ClassVar[str] = "job"
    job_id: int

    @classmethod
    def parse(cls, m: dict[str, Any]) -> JobRequest:
        return cls(get_int(m, "job_id", cls.WHAT, 1))


@dataclass(frozen=True)
class ManageRequest(Message):
    """A user steers a sweep: cancel, pause, resume, retry or delete it."""

    WHAT: ClassVar[str] = "manage"
    ACTIONS: ClassVar[tuple[str, ...]] = ("cancel", "pause", "resume", "retry", "delete")
    action: str
    sweep: int | str

    @classmethod
    def parse(cls, m: dict[str, Any]) -> ManageRequest:
        action = m.get("action")
        if action not in cls.ACTIONS:
            raise ProtocolError(f"{cls.WHAT}.action: expected one of {', '.join(cls.ACTIONS)}, got {action!r:.80}")
        sweep = get_sweep_ref(m, cls.WHAT)
        if sweep is None:
            raise ProtocolError(f"{cls.WHAT}.sweep: expected a sweep id or 'latest', got null")
        return cls(action, sweep)


@dataclass(frozen=True)
class ManageReply(Message):
    """The sweep steered, its state now, and how many of its jobs the change moved."""

    WHAT: ClassVar[str] = "manage reply"
    sweep_id: int
    state: str
    jobs: int

    @classmethod
    def parse(cls, m: dict[str, Any]) -> ManageReply:
        return cls(get_int(m, "sweep_id", cls.WHAT, 1), get_str(m, "state", cls.WHAT), get_int(m, "jobs", cls.WHAT))


@dataclass(frozen=True)
class ExtendRequest(Message):
    """A user grows a sweep: a grid by more seeds a point or more values on its axes (appended), a GA
    by more generations."""

    WHAT: ClassVar[str] = "extend"
    sweep: int | str
    replicates: int | None = None
    axes: dict[str, list[Any]] = dataclasses.field(default_factory=dict)
    generations: int | None = None

    @classmethod
    def parse(cls, m: dict[str, Any]) -> ExtendRequest:
        sweep = get_sweep_ref(m, cls.WHAT)
        if sweep is None:
            raise ProtocolError(f"{cls.WHAT}.sweep: expected a sweep id or 'latest', got null")
        replicates = get_int(m, "replicates", cls.WHAT, 1, 10_000) if m.get("replicates") is not None else None
        generations = get_int(m, "generations", cls.WHAT, 1, 10**6) if m.get("generations") is not None else None
        axes = m.get("axes", {})
        if not isinstance(axes, dict) or not all(isinstance(k, str) and isinstance(v, list) for k, v in axes.items()):
            raise ProtocolError(f"{cls.WHAT}.axes: expected a mapping of grid paths to lists of values")
        if replicates is None and generations is None and not axes:
            raise ProtocolError(f"{cls.WHAT}: name more replicates, more values on an axis, or more generations")
        return cls(sweep, replicates, axes, generations)


@dataclass(frozen=True)
class ExtendReply(Message):
    WHAT: ClassVar[str] = "extend reply"
    sweep_id: int
    added: int
    kept: int

    @classmethod
    def parse(cls, m: dict[str, Any]) -> ExtendReply:
        return cls(get_int(m, "sweep_id", cls.WHAT, 1), get_int(m, "added", cls.WHAT), get_int(m, "kept", cls.WHAT))


#: The request type served on each query key.
REQUESTS: dict[str, type[Message]] = {
    KEY_LEASE: LeaseRequest,
    KEY_RENEW: RenewRequest,
    KEY_RESULT: ResultRequest,
    KEY_RELEASE: ReleaseRequest,
    KEY_SUBMIT: SubmitRequest,
    KEY_STATUS: StatusRequest,
    KEY_RESULTS: ResultsRequest,
    KEY_JOB: JobRequest,
    KEY_MANAGE: ManageRequest,
    KEY_EXTEND: ExtendRequest,
}

#: The payload of a wake put, and of a sweep's ended put.
WAKE = encode({})





# -- asking ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Answer:
    """The first reply to a query: its payload, or the text of an error reply and whether the
    same request may succeed later."""

    ok: bytes | None
    error: str | None = None
    retry: bool = False


def ask(session: zenoh.Session, key: str, payload: bytes, timeout: float) -> Answer | None:
    """One query, sent with ``CongestionControl.BLOCK``: its first reply, or None if none came in time."""
    replies = session.get(key, payload=payload, congestion_control=zenoh.CongestionControl.BLOCK, timeout=timeout)
    for reply in replies:
        if reply.ok is not None:
            return Answer(reply.ok.payload.to_bytes())
        return Answer(None, *decode_error(reply.err.payload.to_bytes()))
    return None
