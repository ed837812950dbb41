"""Evaluation, ownership, tracing, reports, validation and the ``wsweep train`` command."""

import json

import pytest

from wcore.config import job_from_config
from wcore.job import Agent, Job, Result, paper_collection
from wcore.report import format_owner_map, format_summary, format_w_listing
from wcore.scoring import rates
from wcore.train import owner_map, run_job, trace_test
from wcore.validate import JobError
from wcore.wlearning import Outcome
from wcore.world import World
from wsweep.cli import main

TINY = {"training": {"q_steps": 2000, "w_steps": 2000, "test_steps": 1500}, "seed": 4}


@pytest.fixture(scope="module")
def tiny():
    job = job_from_config(TINY)
    return job, run_job(job)


def test_ownership_shares_sum_to_100(tiny):
    job, result = tiny
    assert sum(result.ownership) == pytest.approx(100)
    assert len(result.ownership) == len(job.agents)
    owned = [o for o in result.owners if o >= 0]
    assert len(owned) == 1800
    assert result.ownership[0] == pytest.approx(100 * owned.count(0) / 1800)


def test_owners_are_the_largest_w_ties_lowest():
    job = job_from_config(TINY)
    W = [[0.0] * 20, [0.0] * 10, [0.0] * 10]
    W[1][3] = 0.5  # nest agent wins every state with n = 3
    Q = [[[0.0] * 9 for _ in w] for w in W]
    owners = owner_map(job, Outcome(0, 0, [0] * 2000, W, Q, {}))
    for x, owner in enumerate(owners):
        n = x // 100 % 10
        assert owner == (-1 if n == 9 else 1 if n == 3 else 0)


def test_visits_count_training_steps(tiny):
    job, result = tiny
    assert sum(result.visits) == job.training.q_steps + job.training.w_steps


def test_rates_and_fitness(tiny):
    job, result = tiny
    per_100_steps = 100 * result.delivered / job.test_steps
    assert rates(job, result.delivered, result.encounters) == (result.F, result.P)
    assert per_100_steps == result.F
    assert result.fitness == result.F - result.P
    runs = job_from_config({"world": {"run_steps": 50}, "training": {"test_runs": 4}})
    assert rates(runs, 10, 2) == (2.5, 0.5)


def test_result_round_trips_json_exactly(tiny):
    _, result = tiny
    assert Result.from_dict(json.loads(json.dumps(result.to_dict()))) == result


def test_trace_is_the_scored_run():
    job = job_from_config(TINY | {"world": {"size": 9, "food": 5}})
    result = run_job(job)
    trace = trace_test(job, job.test_steps)
    assert len(trace.frames) == job.test_steps
    F, P = rates(job, trace.frames[-1].delivered, trace.frames[-1].encounters)
    assert (F, P) == (result.F, result.P)
    short = trace_test(job, 10)
    assert short.frames == trace.frames[:10]
    frame = short.frames[0]
    assert 0 <= frame.leader < 3 and len(frame.food) == 5 and len(frame.predators) == 1


def test_trace_in_runs_mode_scores_the_same():
    training = TINY["training"] | {"test_runs": 3}
    job = job_from_config(TINY | {"world": {"run_steps": 300, "food_regrows": False}, "training": training})
    trace = trace_test(job, job.test_steps)
    result = run_job(job)
    assert rates(job, trace.frames[-1].delivered, trace.frames[-1].encounters) == (result.F, result.P)


def test_trace_rejects_bad_length():
    job = job_from_config(TINY)
    with pytest.raises(JobError, match="steps"):
        trace_test(job, job.test_steps + 1)


def test_report_texts(tiny):
    job, result = tiny
    summary = format_summary(job, result)
    assert "F = " in summary and "food-nest-predator" in summary
    owner = format_owner_map(job, result)
    lines = owner.splitlines()
    assert lines[0] == "p=7:" and lines[1] == "  i=0:"
    assert "n=8" in lines[12]
    row_f8 = next(line for line in lines[:12] if line.strip().startswith("f=8"))
    assert set(row_f8.split()[1:]) == {"...."}  # not carrying on food never happens
    assert set(" ".join(lines).split()) >= {"o"}
    listing = format_w_listing(job, result).splitlines()
    assert len(listing) == 40
    values = [float(line.split()[1]) for line in listing]
    assert values == sorted(values, reverse=True)
    assert any("food.W(0,8)" in line and "(never visited)" in line for line in listing)
    with pytest.raises(JobError, match="slice"):
        format_owner_map(job, result, "q=3")


@pytest.mark.parametrize(
    ("make", "field"),
    [
        (lambda: World(size=-3), "world.size"),
        (lambda: World(radius=8), "world.radius"),
        (lambda: World(radius=-1), "world.radius"),
        (lambda: World(size=4, food=15), "world.food"),
        (lambda: World(nest_radius=9), "world.nest_radius"),
        (lambda: World(run_steps=0), "world.run_steps"),
        (lambda: Job(agents=(Agent("a", ("i", "x"), ()),)), "agents[0].senses"),
        (lambda: Job(agents=(Agent("a", ("i",), (("ate", 1.0),)),)), "agents[0].rewards"),
        (lambda: paper_collection([0.1] * 5), "rewards"),
        (lambda: job_from_config({"training": {"test_steps": 0}}), "training.test_steps"),
        (lambda: job_from_config({"training": {"q_steps": -1}}), "training.q_steps"),
    ],
)
def test_bad_job_values_name_the_field(make, field):
    with pytest.raises(JobError) as info:
        make()
    assert info.value.path == field


def test_unknown_engine_is_rejected():
    with pytest.raises(JobError, match="engine"):
        run_job(job_from_config(TINY), engine="gpu")


# --- the command -------------------------------------------------------------------------

BUDGET = ["--set", "training.q_steps=500", "--set", "training.w_steps=500", "--set", "training.test_steps=300"]


def test_train_command_prints_the_paper_tables(capsys):
    assert main(["train", "--rewards", "0.7,0,0.1,0,0.5,0", "--seed", "3", *BUDGET]) == 0
    out = capsys.readouterr().out
    assert "F = " in out and "p=7:" in out and "food.W(" in out


def test_train_command_json_is_one_document(capsys):
    assert main(["train", "--json", "--engine", "reference", "--set", "world.size=9", *BUDGET]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["engine"] == "reference" and len(data["owners"]) == 2000


def test_train_command_reads_a_config(tmp_path, capsys):
    config = tmp_path / "job.yaml"
    config.write_text("world: {size: 9}\nseed: 2\nrewards: {r1: 0.9}\n")
    assert main(["train", "--config", str(config), "--json", *BUDGET]) == 0
    assert json.loads(capsys.readouterr().out)["code_version"]


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--rewards", "0.7,0,0.1"], "--rewards"),
        (["--rewards", "a,b,c,d,e,f"], "--rewards"),
        (["--set", "world.size=-3"], "world.size"),
        (["--set", "world.colour=3"], "world.colour"),
        (["--config", "/nonexistent/job.yaml"], "--config"),
    ],
)
def test_train_command_rejects_bad_values(argv, message, capsys):
    assert main(["train", *argv, *BUDGET]) == 2
    assert message in capsys.readouterr().err


def test_train_help_has_an_example(capsys):
    with pytest.raises(SystemExit) as info:
        main(["train", "--help"])
    assert info.value.code == 0
    out = capsys.readouterr().out
    assert "example:" in out and "--rewards" in out
