"""The Optuna driver on a real store, its jobs run in this process: batches, restarts, failures, replay checks."""

import json

import pytest

from coordinator import optuna_driver
from coordinator.lifecycle import SweepState
from coordinator.store import Store
from wcore import codec, study
from wcore.job import Job
from wcore.sweep import parse_sweep
from wcore.train import run_job
from wire.protocol import Outcome

CONFIG = {
    "name": "tiny-study", "kind": "optuna", "seed": 3, "replicates": 2, "retries": 0,
    "world": {"size": 8, "food": 3, "food_regrows": False, "run_steps": 100},
    "training": {"q_steps": 2000, "w_steps": 2000, "test_runs": 3},
    "optuna": {"budget": 9, "batch": 4, "seed": 5, "genes": {"r1": [0, 2], "r3": [0, 2]}},
}


@pytest.fixture
def store(tmp_path):
    with Store(str(tmp_path / "sweeps.db"), create=True) as s:
        yield s
    optuna_driver._studies.clear()


def work(store: Store, fail=lambda job: False) -> None:
    """Lease every queued job, run it (or fail it), and record the outcomes, as one worker would."""
    leases = store.lease("w", 1000, 30.0)
    outcomes = []
    for lease in leases:
        job = Job.from_dict(json.loads(lease.spec))
        if fail(job):
            outcomes.append(Outcome(lease.lease, lease.job_id, error="failed on purpose"))
        else:
            outcomes.append(Outcome(lease.lease, lease.job_id, result=codec.to_wire(run_job(job))))
    store.record_outcomes("w", outcomes)


def run(store: Store, config, sweep_id: int, fail=lambda job: False, forget_after: int | None = None) -> None:
    """Work and advance until the sweep is done; with ``forget_after``, drop the live study (a restarted
    coordinator) once that many batches were asked."""
    while store.sweep(sweep_id)["state"] == SweepState.RUNNING:
        work(store, fail)
        optuna_driver.advance(store, store.sweep(sweep_id), config, 0.0)
        if forget_after is not None and store.trials(sweep_id)[-1]["batch"] == forget_after:
            optuna_driver._studies.clear()


def stored(store: Store, sweep_id: int) -> list:
    return [(json.loads(t["genome"]), t["batch"], t["point"], t["told"], t["objective_values"])
            for t in store.trials(sweep_id)]


def test_batches_are_told_and_asked_until_the_budget_and_a_restart_changes_nothing(store):
    config = parse_sweep(CONFIG)
    first = optuna_driver.start(store, config, "", 0.0)
    assert [t["batch"] for t in store.trials(first)] == [0] * 4
    run(store, config, first)
    second = optuna_driver.start(store, config, "", 0.0)
    run(store, config, second, forget_after=1)
    assert stored(store, first) == stored(store, second)
    assert [batch for _, batch, *_ in stored(store, first)] == [0] * 4 + [1] * 4 + [2]
    assert store.counts(first)["done"] == 9 * 2 and all(told for *_, told, _ in stored(store, first))


def test_a_genome_whose_jobs_all_failed_is_told_as_a_failed_trial(store):
    config = parse_sweep(CONFIG)
    sweep_id = optuna_driver.start(store, config, "", 0.0)
    r1 = {k: json.loads(t["genome"])[0] for k, t in enumerate(store.trials(sweep_id))}
    doomed = r1[2]  # the third genome of the first batch: both its replicates fail

    def fail(job):
        return any(reward == doomed for agent in job.agents for _, reward in agent.rewards)

    run(store, config, sweep_id, fail)
    values = [v for *_, v in stored(store, sweep_id)]
    assert values[2] is None and all(v is not None for k, v in enumerate(values) if k != 2)
    assert store.counts(sweep_id)["failed"] == 2 and len({point for _, _, point, *_ in stored(store, sweep_id)}) == 9


def test_stored_trials_the_study_does_not_reproduce_are_refused(store):
    config = parse_sweep(CONFIG)
    sweep_id = optuna_driver.start(store, config, "", 0.0)
    other = parse_sweep({**CONFIG, "optuna": {**CONFIG["optuna"], "seed": 6}})  # as if another Optuna
    work(store)
    optuna_driver._studies.clear()
    with pytest.raises(study.ReplayError, match="trial 0"):
        optuna_driver.advance(store, store.sweep(sweep_id), other, 0.0)
    assert not any(t["told"] for t in store.trials(sweep_id))  # nothing written
