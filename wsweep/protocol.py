"""The wire protocol between coordinator, workers and users.

Every message is one JSON object (UTF-8) carried as a Zenoh query payload or
reply; every request names the protocol version ``"v": 1``.  Workers *pull*:
they ask for leases when they have room, so a job is never pushed to a worker
that cannot take it.  All queries are sent with ``CongestionControl.BLOCK``
(replies inherit the query's QoS), so nothing is dropped under load.

=====================  ==========  =======================  ==============================================
key expression         kind        from -> to               payload -> reply
=====================  ==========  =======================  ==============================================
wsweep/workers/<wid>   liveliness  worker                   token: present while the worker's session lives
wsweep/lease           query       worker -> coordinator    {worker, max} -> {leases: [{lease, job_id,
                                                            sweep_id, job}], retry_after}
wsweep/renew           query       worker -> coordinator    {worker, leases} -> {lost: [lease]}
wsweep/result          query       worker -> coordinator    {worker, outcomes: [{lease, job_id, result |
                                                            error}]} -> {acks: [{job_id, status}]}
wsweep/release         query       worker -> coordinator    {worker, leases} -> {released: n}
wsweep/wake            put         coordinator -> workers   {} : new jobs are queued; idle workers ask now
wsweep/submit          query       user -> coordinator      {config, overrides, source} -> {sweep_id}
wsweep/status          query       user -> coordinator      {sweep} -> {sweeps, workers, counters}
wsweep/results         query       user -> coordinator      {sweep} -> {sweep, rows, generations}
wsweep/job             query       user -> coordinator      {job_id} -> {job_id, sweep_id, job, result}
=====================  ==========  =======================  ==============================================

A request the coordinator cannot accept gets an error reply (``reply_err``)
whose payload is ``{"error": message}``; the message names the bad field.
"""

from __future__ import annotations

import json
from typing import Any

PREFIX = "wsweep"
KEY_WORKERS = f"{PREFIX}/workers"
KEY_LEASE = f"{PREFIX}/lease"
KEY_RENEW = f"{PREFIX}/renew"
KEY_RESULT = f"{PREFIX}/result"
KEY_RELEASE = f"{PREFIX}/release"
KEY_WAKE = f"{PREFIX}/wake"
KEY_SUBMIT = f"{PREFIX}/submit"
KEY_STATUS = f"{PREFIX}/status"
KEY_RESULTS = f"{PREFIX}/results"
KEY_JOB = f"{PREFIX}/job"

VERSION = 1
#: Largest request the coordinator reads; larger ones are rejected unread.
MAX_REQUEST_BYTES = 8 * 1024 * 1024
#: Most leases one request may ask for, and most outcomes one result message may carry.
MAX_BATCH = 64
#: Longest worker id, lease id or error text accepted.
MAX_ID = 128
MAX_ERROR_TEXT = 16 * 1024


class ProtocolError(ValueError):
    """A message is garbled, truncated, oversized or malformed; the text says what is wrong."""


def worker_key(worker: str) -> str:
    return f"{KEY_WORKERS}/{worker}"


def encode(message: dict[str, Any]) -> bytes:
    """One JSON document; ``allow_nan=False`` so every float is standard JSON."""
    return json.dumps({"v": VERSION, **message}, allow_nan=False, separators=(",", ":")).encode()


def decode(raw: bytes | None, what: str) -> dict[str, Any]:
    """Parse a request: bounded size, valid UTF-8 JSON object, protocol version 1."""
    if raw is None:
        raise ProtocolError(f"{what}: empty payload")
    if len(raw) > MAX_REQUEST_BYTES:
        raise ProtocolError(f"{what}: payload of {len(raw)} bytes exceeds the limit of {MAX_REQUEST_BYTES}")
    try:
        message = json.loads(raw.decode("utf-8"), parse_constant=_reject_constant, object_pairs_hook=_unique_keys)
    except (UnicodeDecodeError, json.JSONDecodeError, ValueError) as exc:
        raise ProtocolError(f"{what}: not a JSON document ({exc})") from None
    except RecursionError:
        raise ProtocolError(f"{what}: not a JSON document (nested too deeply)") from None
    if not isinstance(message, dict):
        raise ProtocolError(f"{what}: expected a JSON object, got {type(message).__name__}")
    version = message.get("v")
    if type(version) is not int or version != VERSION:  # not 1.0, not true
        raise ProtocolError(f"{what}.v: expected protocol version {VERSION}, got {version!r:.80}")
    return message


def _reject_constant(name: str) -> float:
    raise ValueError(f"{name} is not allowed")


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    message = dict(pairs)
    if len(message) != len(pairs):
        seen = set()
        twice = next(key for key, _ in pairs if key in seen or seen.add(key))
        raise ValueError(f"key {twice!r:.80} given twice")
    return message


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


def get_list(message: dict[str, Any], key: str, what: str, max_len: int = MAX_BATCH) -> list[Any]:
    value = message.get(key)
    if not isinstance(value, list) or len(value) > max_len:
        raise ProtocolError(f"{what}.{key}: expected a list of at most {max_len} items, got {value!r:.80}")
    return value


def get_sweep_ref(message: dict[str, Any], what: str) -> int | str | None:
    """A sweep reference: an id, "latest", or null for all."""
    value = message.get("sweep")
    if value is None or value == "latest":
        return value
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ProtocolError(f"{what}.sweep: expected a sweep id, 'latest' or null, got {value!r:.80}")
    return value
