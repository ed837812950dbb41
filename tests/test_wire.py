"""The compact form of a result (wire and store): exact round trip, and clear errors."""

import base64
import json
import zlib

import numpy as np
import pytest

from wcore import codec
from wcore.config import job_from_config
from wcore.train import run_job
from wcore.validate import JobError


def deflated(raw: bytes) -> str:
    return base64.b64encode(zlib.compress(raw)).decode()


@pytest.fixture(scope="module")
def result():
    return run_job(job_from_config({"training": {"q_steps": 2000, "w_steps": 2000, "test_steps": 200}, "seed": 4}))


def test_the_compact_form_round_trips_exactly_through_json(result):
    wire = json.loads(json.dumps(codec.to_wire(result)))
    assert codec.from_wire(wire) == result
    assert codec.from_wire(wire).to_dict() == result.to_dict()


def packed(result, owners=None, visits=None, floats=None) -> str:
    """The ``arrays`` field of ``result`` with some of its sections replaced by raw bytes."""
    wire = codec.to_wire(result)
    raw = zlib.decompress(base64.b64decode(wire["arrays"]))
    sections = [raw[:2000], raw[2000:18000], raw[18000:]]
    for k, replacement in enumerate((owners, visits, floats)):
        if replacement is not None:
            sections[k] = replacement
    return deflated(b"".join(sections))


def nan_at(result, k: int) -> bytes:
    """The float section of ``result`` with its k-th value a NaN."""
    values = bytearray(zlib.decompress(base64.b64decode(codec.to_wire(result)["arrays"]))[18000:])
    values[8 * k : 8 * k + 8] = b"\0\0\0\0\0\0\xf8\x7f"
    return bytes(values)


@pytest.mark.parametrize(
    ("change", "field"),
    [
        (lambda d, r: d.pop("arrays"), "result.arrays"),
        (lambda d, r: d.update(extra=1), "result.extra"),
        (lambda d, r: d.update(F="7"), "result.F"),
        (lambda d, r: d.update(arrays="not base64!"), "result.arrays"),
        (lambda d, r: d.update(arrays=base64.b64encode(b"\0" * 10).decode()), "result.arrays"),  # not deflated
        (lambda d, r: d.update(arrays=deflated(b"\0" * 10)), "result.arrays"),  # too short
        (lambda d, r: d.update(arrays=deflated(b"\0" * 20_000_000)), "result.arrays"),  # inflates too far
        (lambda d, r: d.update(arrays=packed(r, owners=b"\x07" * 2000)), "result.owners"),  # no such agent
        (lambda d, r: d.update(arrays=packed(r, visits=b"\xff" * 16000)), "result.visits"),  # negative
        (lambda d, r: d.update(arrays=packed(r, floats=nan_at(r, 3))), "result.W[0]"),
        (lambda d, r: d.update(arrays=packed(r, floats=nan_at(r, 40 + 9 * 20 + 5))), "result.Q[1]"),
        (lambda d, r: d.update(states=[20, 10]), "result.ownership"),  # too few agents for the ownership
        (lambda d, r: d.update(states=[20, 10, 10**9]), "result.states"),
        (lambda d, r: d.update(states=[20, 10, True]), "result.states"),
        (lambda d, r: d.update(own=["W_full", "W_full"]), "result.own"),
        (lambda d, r: d.update(own=["nope"]), "result.own"),
        (lambda d, r: d.update(own=["Q_switch"]), "result.arrays"),  # its table is not there
        (lambda d, r: d.update(ownership=[]), "result.ownership"),
    ],
)
def test_a_malformed_compact_result_is_rejected_naming_the_field(result, change, field):
    wire = codec.to_wire(result)
    change(wire, result)
    with pytest.raises(JobError) as err:
        codec.check_wire(wire)
    assert str(err.value).startswith(field)


def old_form(result) -> dict:
    """``result`` as wsweep stored results before the ``arrays`` field: each table in a field of its own."""
    def plain(values, dtype):
        return base64.b64encode(np.asarray(values, dtype=dtype).tobytes()).decode()

    d = {name: getattr(result, name) for name in codec.SCALARS}
    d["ownership"] = list(result.ownership)
    d["owners"] = deflated(np.asarray(result.owners, "<i1").tobytes())
    d["visits"] = deflated(np.asarray(result.visits, "<i8").tobytes())
    d["W"] = [plain(w, "<f8") for w in result.W]
    d["Q"] = [plain(q, "<f8") for q in result.Q]
    d["tables"] = {name: deflated(np.asarray(t, "<f8").tobytes()) for name, t in result.tables}
    return d


def test_results_stored_in_the_old_form_read_back_exactly(result):
    old = json.loads(json.dumps(old_form(result)))
    assert codec.from_wire(old) == result
    job = job_from_config({"training": {"q_steps": 2000, "w_steps": 2000, "test_steps": 200}, "seed": 4})
    codec.check_wire(old, job)  # and checks against its job


@pytest.mark.parametrize(
    ("change", "field"),
    [
        (lambda d: d.pop("visits"), "result.visits"),
        (lambda d: d.update(owners="not base64!"), "result.owners"),
        (lambda d: d.update(owners=deflated(b"\0" * 20_000)), "result.owners"),  # inflates too far
        (lambda d: d.update(owners=deflated(b"\x07" * 2000)), "result.owners"),  # no such agent
        (lambda d: d["W"].pop(), "result.W"),
        (lambda d: d["Q"].__setitem__(0, d["Q"][1]), "result.Q[0]"),
        (lambda d: d["W"].__setitem__(0, base64.b64encode(b"\0\0\0\0\0\0\xf8\x7f" * 20).decode()), "result.W[0]"),
    ],
)
def test_a_malformed_old_form_result_is_rejected_naming_the_field(result, change, field):
    old = old_form(result)
    change(old)
    with pytest.raises(JobError) as err:
        codec.check_wire(old)
    assert str(err.value).startswith(field)
