"""The compact form of a result (wire and store): exact round trip, and clear errors."""

import base64
import json
import zlib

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


@pytest.mark.parametrize(
    ("change", "field"),
    [
        (lambda d: d.pop("visits"), "result.visits"),
        (lambda d: d.update(extra=1), "result.extra"),
        (lambda d: d.update(F="7"), "result.F"),
        (lambda d: d.update(owners="not base64!"), "result.owners"),
        (lambda d: d.update(owners=base64.b64encode(b"\0" * 10).decode()), "result.owners"),  # not deflated
        (lambda d: d.update(owners=deflated(b"\0" * 10)), "result.owners"),  # too short
        (lambda d: d.update(owners=deflated(b"\0" * 20_000)), "result.owners"),  # inflates too far
        (lambda d: d.update(owners=deflated(b"\x07" * 2000)), "result.owners"),  # no such agent
        (lambda d: d["W"].pop(), "result.W"),
        (lambda d: d["Q"].__setitem__(0, d["Q"][1]), "result.Q[0]"),
        (lambda d: d["W"].__setitem__(0, base64.b64encode(b"\0\0\0\0\0\0\xf8\x7f" * 20).decode()), "result.W[0]"),
        (lambda d: d.update(ownership=[]), "result.ownership"),
    ],
)
def test_a_malformed_compact_result_is_rejected_naming_the_field(result, change, field):
    wire = codec.to_wire(result)
    wire["W"], wire["Q"] = list(wire["W"]), list(wire["Q"])
    change(wire)
    with pytest.raises(JobError) as err:
        codec.check_wire(wire)
    assert str(err.value).startswith(field)
