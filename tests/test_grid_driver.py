"""The grid driver on a real store: a grid's first chunk queued at submission, its later points'
jobs stored as they are leased, each point's jobs once, and the counts users see."""

import itertools
import json

import pytest

from coordinator import grid_driver
from coordinator.lifecycle import JobState
from coordinator.store import NewJob, Store
from wcore.sweep import parse_sweep

#: 1500 points x 2 replicates: a first chunk of 1000 points, 500 more.
CONFIG = {"name": "large", "seed": 7, "replicates": 2,
          "training": {"q_steps": 100, "w_steps": 100, "test_steps": 100},
          "grid": {"rewards.r1": [round(0.01 * k, 2) for k in range(1, 51)],
                   "rewards.r3": [round(0.1 * k, 1) for k in range(1, 31)]}}


@pytest.fixture
def store(tmp_path):
    with Store(str(tmp_path / "sweeps.db"), create=True) as s:
        yield s


@pytest.fixture
def config():
    return parse_sweep(CONFIG)


def lease(store: Store, configs: dict, n: int, worker: str = "w"):
    """A lease as the coordinator makes it: each running grid's points by its config."""
    return store.lease(worker, n, 30.0, 1.0, lambda sweep_id: grid_driver.points(configs[sweep_id]))


def rows(store: Store, sweep_id: int) -> list[dict]:
    """The sweep's jobs in the order of their ids, each as its columns."""
    columns = store.columns("jobs")
    return [row for row in (dict(zip(columns, values, strict=True)) for values in store.snapshot()["jobs"])
            if row["sweep_id"] == sweep_id]


def test_a_grids_later_points_are_stored_leased_as_a_lease_takes_them(store, config):
    sweep_id = grid_driver.start(store, config, "", 1.0)
    configs = {sweep_id: config}
    assert len(rows(store, sweep_id)) == grid_driver.CHUNK * 2 and store.sweep(sweep_id)["materialized"] == 1000
    queued = lease(store, configs, 2 * grid_driver.CHUNK)  # the queued jobs go first
    assert {row["state"] for row in rows(store, sweep_id)} == {JobState.LEASED}

    fresh = lease(store, configs, 3)  # then the next points': 1000 and 1001, three of their four jobs
    assert store.sweep(sweep_id)["materialized"] == 1002
    stored = rows(store, sweep_id)[-4:]
    expected = list(itertools.starmap(NewJob, config.grid_jobs(1000, 1002)))
    assert [(r["point"], r["replicate"], r["params"], r["spec"]) for r in stored] == [
        (j.point, j.replicate, j.params, j.spec) for j in expected]
    assert [r["state"] for r in stored] == [JobState.LEASED] * 3 + [JobState.QUEUED]
    assert [(r["id"], r["lease"], r["worker"], r["attempts"]) for r in stored[:3]] == [
        (f.job_id, f.lease, "w", 1) for f in fresh]
    assert [f.spec for f in fresh] == [j.spec for j in expected[:3]]
    attempts = {row["lease"] for row in store.attempts()}
    assert {f.lease for f in queued + fresh} == attempts

    # The counts a user sees: the points not stored yet are queued (paused, once the sweep is).
    assert store.counts(sweep_id)["queued"] == 1 + 2 * (1500 - 1002)
    assert store.counts(sweep_id)["leased"] == 2003
    (next_one,) = lease(store, configs, 1)  # the point's other replicate, queued, before any new point
    assert next_one.job_id == stored[3]["id"] and store.sweep(sweep_id)["materialized"] == 1002
    store.pause_sweep(sweep_id, 2.0)
    counts = store.counts(sweep_id)
    assert counts["paused"] == 2 * (1500 - 1002) and counts["queued"] == 0
    assert lease(store, configs, 10) == []  # a paused sweep leases nothing, stores no point


def test_each_point_of_a_grid_is_leased_once_however_the_leases_fall(store, config):
    sweep_id = grid_driver.start(store, config, "", 1.0)
    small = parse_sweep({**CONFIG, "name": "small", "grid": {"rewards.r1": [0.1, 0.2]}})
    other = grid_driver.start(store, small, "", 1.0)
    configs = {sweep_id: config, other: small}
    leased = []
    for k in itertools.count():
        got = lease(store, configs, [7, 256, 1, 33][k % 4], worker=f"w{k % 3}")
        if not got:
            break
        leased += got
    assert store.sweep(sweep_id)["materialized"] == 1500 and store.counts(sweep_id)["queued"] == 0
    by_sweep = {sweep_id: [], other: []}
    for job in leased:
        by_sweep[job.sweep_id].append(job.job_id)
    assert len(by_sweep[other]) == 4 and len(by_sweep[sweep_id]) == 3000 == len(set(by_sweep[sweep_id]))
    points = {(r["point"], r["replicate"]) for r in rows(store, sweep_id)}
    assert points == {(point, replicate) for point in range(1500) for replicate in range(2)}
    specs = {(r["point"], r["replicate"]): r["spec"] for r in rows(store, sweep_id)}
    assert all(specs[j.point, j.replicate] == j.spec for j in itertools.starmap(NewJob, config.grid_jobs(0, 1500)))
    assert all(json.loads(lease.spec)["seed"] for lease in leased)
