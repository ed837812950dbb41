"""Chaos: a sweep on loopback while workers and the coordinator are SIGKILLed at random moments.

Not a benchmark of speed: a check of SPEC 5's promises under faults.  It

1. computes the undisturbed answer in this process: every job of the sweep by
   ``wcore.train.run_job`` (a GA: the serial reference loop ``wcore.ga.evolve``);
2. starts a coordinator (``--lease-seconds``, default 3) and ``--workers``
   worker processes on 127.0.0.1 (multicast scouting off, a free port), and
   submits the sweep;
3. while it runs, SIGKILLs a random worker ``--kills`` times (each is restarted
   a moment later) and the coordinator ``--coordinator-kills`` times (restarted
   on the same store after a moment).  Kill moments are drawn from ``--seed`` as
   points of progress (results stored so far, up to three quarters of the
   jobs): the coordinator is killed the instant a new result lands, while
   results stream in, and a random worker among those holding a lease, so it
   dies mid-job;
4. checks the store: exactly one result per job, each equal to the undisturbed
   one (``Result.science()``, bit for bit), nothing failed, and for a GA the same
   generations (genomes and fitnesses) and the same winner.

It prints the kills done, what was lost or duplicated (the goal: nothing) and
the messages the coordinator ignored (late or duplicate outcomes).  The exit
status is 0 when nothing was lost, duplicated or changed.

    python bench/chaos.py grid --kills 10 --coordinator-kills 3 --seed 1
    python bench/chaos.py ga --kills 5 --coordinator-kills 2
    python bench/chaos.py grid --replicates 6 --kills 30 --coordinator-kills 6
    python bench/chaos.py --config my-sweep.yaml --kills 30 --workers 3 --json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import random
import re
import signal
import socket
import sqlite3
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:  # run as a script from anywhere
    sys.path.insert(0, str(ROOT))

from wcore import codec, ga  # noqa: E402
from wcore.job import Result  # noqa: E402
from wcore.sweep import parse_sweep_text  # noqa: E402
from wcore.train import run_job  # noqa: E402

#: Jobs of about a third of a second: long enough to be killed mid-job, short enough for a test.
TRAINING = {"q_steps": 1_500_000, "w_steps": 500_000, "test_steps": 2000}
#: Retries generous enough that repeated kills never exhaust a job's attempts (each kill costs one).
RETRIES = 100

GRID = {
    "name": "chaos-grid",
    "kind": "grid",
    "seed": 11,
    "retries": RETRIES,
    "replicates": 2,
    "world": {"size": 8, "food": 3},
    "training": TRAINING,
    "rewards": {"r1": 0, "r2": 0, "r3": 0, "r4": 0, "r5": 0, "r6": 0},
    "grid": {"rewards.r1": [0.1, 0.5, 0.9], "rewards.r3": [0.1, 0.5, 0.9]},
}

GA = {
    "name": "chaos-ga",
    "kind": "ga",
    "seed": 5,
    "retries": RETRIES,
    "world": {"size": 8, "food": 3, "food_regrows": False, "run_steps": 200},
    "training": {"q_steps": 1_500_000, "w_steps": 500_000, "test_runs": 2},
    "fitness": {"c_f": 10, "c_p": 1},
    "rewards": {"r1": 0, "r2": 0, "r3": 0, "r4": 0, "r5": 0, "r6": 0},
    "ga": {"population": 6, "generations": 3, "genes": {"r1": [0, 2], "r3": [0, 2], "r5": [0, 2]}, "seed": 1},
}

BUILTIN = {"grid": GRID, "ga": GA}


# -- the undisturbed answer --------------------------------------------------------


def spec_key(spec: dict[str, Any]) -> str:
    """A job spec as canonical text, to match stored jobs with reference ones."""
    return json.dumps(spec, sort_keys=True)


@dataclass
class Reference:
    """What an undisturbed run stores: each job's science, and a GA's generations."""

    science: dict[str, dict[str, Any]]  # spec_key -> Result.science()
    generations: list[tuple[list[list[float]], list[float]]] | None = None

    @property
    def jobs(self) -> int:
        return len(self.science)


def reference(config_dict: dict[str, Any]) -> Reference:
    """Run the sweep serially in this process, every job by ``wcore.train.run_job``."""
    config = parse_sweep_text(json.dumps(config_dict), "chaos.yaml", [])
    science: dict[str, dict[str, Any]] = {}

    def evaluate(params: dict[str, Any]) -> float:
        values = []
        for k in range(config.replicates):
            job = config.job(params, k)
            result = run_job(job)
            science[spec_key(job.to_dict())] = result.science()
            values.append(result.fitness)
        return statistics.fmean(values)

    if config.kind == "grid":
        for params in config.grid_points():
            evaluate(params)
        return Reference(science)

    def evaluate_genomes(genomes: list[ga.Genome]) -> list[float]:
        return [evaluate({f"rewards.{k}": v for k, v in ga.genome_rewards(config.ga.genes, g).items()})
                for g in genomes]

    history = ga.evolve(config.ga, None, evaluate_genomes)
    return Reference(science, [([list(x) for x in pop], list(fit)) for pop, fit in history])


# -- the processes ------------------------------------------------------------------


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Processes:
    """A coordinator and worker processes on loopback, each in its own process group."""

    def __init__(self, workdir: Path, lease_seconds: float):
        self.workdir = workdir
        self.db = str(workdir / "sweeps.db")
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.lease_seconds = lease_seconds
        self.coordinator: subprocess.Popen | None = None
        self.workers: dict[int, subprocess.Popen] = {}
        self.started = 0

    @property
    def connect(self) -> list[str]:
        return ["--connect", self.endpoint, "--no-multicast-scouting"]

    def _spawn(self, args: list[str], log: str) -> subprocess.Popen:
        with open(self.workdir / log, "ab") as out:
            return subprocess.Popen([sys.executable, "-m", "wsweep", *args], stdout=out, stderr=subprocess.STDOUT,
                                    cwd=ROOT, start_new_session=True)

    def start_coordinator(self) -> None:
        self.coordinator = self._spawn(
            ["coordinator", "--listen", self.endpoint, "--no-multicast-scouting", "--db", self.db,
             "--lease-seconds", str(self.lease_seconds)],
            "coordinator.log",
        )

    def start_worker(self, slot: int) -> None:
        self.started += 1
        self.workers[slot] = self._spawn(["worker", *self.connect, "--procs", "1"], f"worker{slot}.log")

    def worker_id(self, slot: int) -> str | None:
        """The worker id of the process now in ``slot``, once it has logged its start."""
        proc = self.workers[slot]
        if proc.poll() is not None:
            return None
        text = (self.workdir / f"worker{slot}.log").read_text(errors="replace")
        ids = re.findall(rf"worker\[{proc.pid}\] worker (\S+) started", text)
        return ids[-1] if ids else None

    @staticmethod
    def kill(proc: subprocess.Popen | None) -> None:
        if proc is not None and proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        if proc is not None:
            proc.wait(30)

    def submit(self, config_dict: dict[str, Any], timeout: float = 120) -> int:
        """Submit once the coordinator answers (``wsweep submit`` waits for the router)."""
        path = self.workdir / "sweep.yaml"
        path.write_text(yaml.safe_dump(config_dict, sort_keys=False))
        deadline = time.monotonic() + timeout
        while True:
            proc = subprocess.run([sys.executable, "-m", "wsweep", "submit", str(path), *self.connect],
                                  capture_output=True, text=True, cwd=ROOT, timeout=timeout)
            if proc.returncode == 0:
                return int(proc.stdout.strip().splitlines()[-1])
            if proc.returncode == 2 or time.monotonic() > deadline:  # 2: the coordinator refused it
                raise RuntimeError(f"wsweep submit failed: {proc.stderr.strip()}")
            time.sleep(0.5)

    def close(self) -> None:
        for proc in self.workers.values():
            self.kill(proc)
        self.kill(self.coordinator)


# -- the chaos -----------------------------------------------------------------------


@dataclass
class Report:
    """What a chaos run did and what it found."""

    kind: str
    jobs: int
    workers: int
    lease_seconds: float
    planned_kills: int = 0
    planned_coordinator_kills: int = 0
    worker_kills: int = 0
    worker_restarts: int = 0
    coordinator_kills: int = 0
    coordinator_kills_while_streaming: int = 0
    coordinator_restarts: int = 0
    finished: bool = False
    seconds: float = 0.0
    results: int = 0
    missing: list[int] = field(default_factory=list)  # jobs without a result (including failed ones)
    failed: list[int] = field(default_factory=list)
    duplicated: list[int] = field(default_factory=list)  # jobs with more than one stored result
    mismatched: list[int] = field(default_factory=list)  # results that differ from the undisturbed run
    unexpected: list[int] = field(default_factory=list)  # jobs the undisturbed run does not have
    generations_equal: bool | None = None
    winner_equal: bool | None = None
    counters: dict[str, int] = field(default_factory=dict)
    attempts: dict[str, int] = field(default_factory=dict)  # attempts by outcome
    workdir: str = ""

    @property
    def lost(self) -> int:
        return len(set(self.missing) | set(self.mismatched))

    @property
    def ok(self) -> bool:
        return (self.finished and not self.missing and not self.failed and not self.duplicated
                and not self.mismatched and not self.unexpected and self.generations_equal is not False
                and self.winner_equal is not False)

    def to_dict(self) -> dict[str, Any]:
        return {**dataclasses.asdict(self), "lost": self.lost, "ok": self.ok}

    def text(self) -> str:
        lines = [
            f"chaos {self.kind}: {self.jobs} jobs, {self.workers} workers, lease {self.lease_seconds:g} s, "
            f"{'finished' if self.finished else 'NOT FINISHED'} in {self.seconds:.1f} s",
            f"  kills: {self.worker_kills} of {self.planned_kills} worker (restarted {self.worker_restarts}), "
            f"{self.coordinator_kills} of {self.planned_coordinator_kills} coordinator "
            f"({self.coordinator_kills_while_streaming} as a result landed; restarted {self.coordinator_restarts})",
            f"  results: {self.results} stored for {self.jobs} jobs; lost {self.lost}, duplicated "
            f"{len(self.duplicated)}, failed {len(self.failed)}, different from the undisturbed run "
            f"{len(self.mismatched)}, unexpected {len(self.unexpected)}",
        ]
        if self.generations_equal is not None:
            lines.append(f"  GA: generations {'identical' if self.generations_equal else 'DIFFERENT'}, "
                         f"winner {'identical' if self.winner_equal else 'DIFFERENT'}")
        ignored = ", ".join(f"{k} {v}" for k, v in sorted(self.counters.items())) or "none"
        lines.append(f"  ignored by the coordinator: {ignored}")
        lines.append("  attempts: " + ", ".join(f"{k} {v}" for k, v in sorted(self.attempts.items())))
        for name in ("missing", "failed", "duplicated", "mismatched", "unexpected"):
            if getattr(self, name):
                lines.append(f"  {name} job ids: {getattr(self, name)}")
        lines.append(f"  {'OK: nothing lost, duplicated or changed' if self.ok else 'FAILED'} (store: {self.workdir})")
        return "\n".join(lines)


def run_chaos(config_dict: dict[str, Any], *, workers: int = 3, kills: int = 10, coordinator_kills: int = 3,
              seed: int = 1, lease_seconds: float = 3.0, workdir: Path | None = None, timeout: float = 600.0,
              ref: Reference | None = None, log: Callable[[str], None] = lambda _text: None) -> Report:
    """Run one sweep under kills and check its store against the undisturbed run; see the module doc."""
    rng = random.Random(seed)
    workdir = Path(workdir or tempfile.mkdtemp(prefix="wsweep-chaos-"))
    workdir.mkdir(parents=True, exist_ok=True)
    log("computing the undisturbed run ...")
    ref = ref or reference(config_dict)
    report = Report(kind=config_dict.get("kind", "grid"), jobs=ref.jobs, workers=workers,
                    lease_seconds=lease_seconds, workdir=str(workdir))
    # Kill moments, as numbers of results stored: from the first to three quarters of the jobs, so that
    # every planned kill happens before the sweep ends.
    last = max(1, ref.jobs * 3 // 4)
    events = sorted([(rng.randint(1, last), "worker") for _ in range(kills)]
                    + [(rng.randint(1, last), "coordinator") for _ in range(coordinator_kills)])
    report.planned_kills, report.planned_coordinator_kills = kills, coordinator_kills
    procs = Processes(workdir, lease_seconds)
    started = time.monotonic()
    try:
        procs.start_coordinator()
        for slot in range(workers):
            procs.start_worker(slot)
        sweep_id = procs.submit(config_dict)
        log(f"sweep {sweep_id} submitted; {len(events)} kills planned")
        _drive(procs, sweep_id, events, rng, report, started + timeout, log)
        report.seconds = time.monotonic() - started
    finally:
        procs.close()
    check(procs.db, sweep_id, ref, report)
    return report


def _drive(procs: Processes, sweep_id: int, events: list[tuple[int, str]], rng: random.Random, report: Report,
           deadline: float, log: Callable[[str], None]) -> None:
    """Poll the store; kill and restart as planned until the sweep is done."""
    db = None
    restarts: list[tuple[float, str, int]] = []  # (when, what, slot)
    last_done, last_change = 0, time.monotonic()
    while time.monotonic() < deadline:
        now = time.monotonic()
        if db is None:
            db = _open(procs.db)
        state, done = _progress(db, sweep_id) if db is not None else (None, last_done)
        if done != last_done:
            last_done, last_change = done, now
        if state == "done":
            report.finished = True
            return
        for item in [r for r in restarts if r[0] <= now]:
            restarts.remove(item)
            if item[1] == "coordinator":
                procs.start_coordinator()
                report.coordinator_restarts += 1
                log(f"  coordinator restarted ({done} results)")
            else:
                procs.start_worker(item[2])
                report.worker_restarts += 1
        coordinator_up = not any(r[1] == "coordinator" for r in restarts)
        if events and events[0][0] <= done:
            _, what = events[0]
            if what == "coordinator" and coordinator_up:
                events.pop(0)
                streaming = now - last_change < 0.25
                procs.kill(procs.coordinator)
                report.coordinator_kills += 1
                report.coordinator_kills_while_streaming += streaming
                restarts.append((now + rng.uniform(0.2, 1.5), "coordinator", -1))
                log(f"  coordinator killed at {done} results{' as one landed' if streaming else ''}")
            elif what == "worker" and db is not None:
                holding = _holding(db, procs)
                if holding:  # else wait until a worker holds a lease: every kill lands mid-job
                    events.pop(0)
                    slot = rng.choice(holding)
                    procs.kill(procs.workers[slot])
                    report.worker_kills += 1
                    restarts.append((now + rng.uniform(0.0, 1.0), "worker", slot))
                    log(f"  worker {slot} killed at {done} results")
        time.sleep(0.02)
    log("timed out")


def _open(path: str) -> sqlite3.Connection | None:
    if not os.path.exists(path):
        return None
    db = sqlite3.connect(f"file:{path}?mode=ro", uri=True, timeout=5, isolation_level=None)
    db.row_factory = sqlite3.Row
    return db


def _holding(db: sqlite3.Connection, procs: Processes) -> list[int]:
    """The worker slots whose process holds a lease now."""
    try:
        leased = {row[0] for row in db.execute("SELECT DISTINCT worker FROM jobs WHERE state = 'leased'")}
    except sqlite3.Error:
        return []
    return [slot for slot in procs.workers if procs.worker_id(slot) in leased]


def _progress(db: sqlite3.Connection, sweep_id: int) -> tuple[str | None, int]:
    """The sweep's state and its number of stored results."""
    try:
        row = db.execute("SELECT state FROM sweeps WHERE id = ?", (sweep_id,)).fetchone()
        done = db.execute("SELECT COUNT(*) FROM results WHERE sweep_id = ?", (sweep_id,)).fetchone()[0]
    except sqlite3.Error:
        return None, 0
    return (row["state"] if row else None), done


def check(path: str, sweep_id: int, ref: Reference, report: Report) -> None:
    """Fill ``report`` with what the store holds compared with the undisturbed run."""
    db = _open(path)
    try:
        jobs = db.execute("SELECT id, state, spec FROM jobs WHERE sweep_id = ? ORDER BY id", (sweep_id,)).fetchall()
        results: dict[int, list[str]] = {}
        for row in db.execute("SELECT job_id, body FROM results WHERE sweep_id = ?", (sweep_id,)):
            results.setdefault(row["job_id"], []).append(row["body"])
        stored = {row["job_id"]: row["n"] for row in db.execute(
            "SELECT job_id, COUNT(*) AS n FROM attempts WHERE outcome = 'stored' GROUP BY job_id")}
        report.results = sum(len(bodies) for bodies in results.values())
        seen = set()
        for job in jobs:
            key = spec_key(json.loads(job["spec"]))
            seen.add(key)
            if job["state"] == "failed":
                report.failed.append(job["id"])
            bodies = results.get(job["id"], [])
            if not bodies:
                report.missing.append(job["id"])
            if len(bodies) > 1 or stored.get(job["id"], 0) > 1:
                report.duplicated.append(job["id"])
            if key not in ref.science:
                report.unexpected.append(job["id"])
            elif bodies and stored_result(bodies[0]).science() != ref.science[key]:
                report.mismatched.append(job["id"])
        report.missing += [-1] * len(set(ref.science) - seen)  # reference jobs never queued
        if ref.generations is not None:
            generations = [(json.loads(g["population"]), json.loads(g["fitness"]) if g["fitness"] else None)
                           for g in db.execute("SELECT population, fitness FROM generations WHERE sweep_id = ?"
                                               " ORDER BY generation", (sweep_id,))]
            report.generations_equal = generations == ref.generations
            report.winner_equal = _winner(generations) == _winner(ref.generations)
        report.counters = {row[0]: row[1] for row in db.execute("SELECT name, value FROM counters")}
        report.attempts = {row[0]: row[1] for row in db.execute(
            "SELECT a.outcome, COUNT(*) FROM attempts a JOIN jobs j ON j.id = a.job_id WHERE j.sweep_id = ?"
            " GROUP BY a.outcome", (sweep_id,))}
    finally:
        db.close()


def stored_result(body: str) -> Result:
    """A result as the store keeps it: the compact wire form."""
    return codec.from_wire(json.loads(body))


def _winner(generations: list[tuple[list[Any], list[float] | None]]) -> tuple[Any, float] | None:
    """The best genome of the last generation, with its fitness (ties: the first)."""
    if not generations or generations[-1][1] is None:
        return None
    population, fitness = generations[-1]
    best = max(range(len(population)), key=lambda i: (fitness[i], -i))
    return population[best], fitness[best]


# -- the command line ----------------------------------------------------------------


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python bench/chaos.py",
        description="Run a sweep on loopback while SIGKILLing random workers and the coordinator at random "
        "moments (restarting them), then check that the store holds exactly one result per job, each the same "
        "as an undisturbed run, and for a GA the same generations and winner.",
        epilog="example: python bench/chaos.py grid --kills 10 --coordinator-kills 3 --seed 1",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("kind", nargs="?", choices=sorted(BUILTIN), default="grid",
                        help="a built-in sweep: grid (9 points x 2 seeds) or ga (population 6, 3 generations)")
    parser.add_argument("--config", metavar="FILE", help="a sweep config (YAML) to run instead of a built-in one")
    parser.add_argument("--kills", type=int, default=10, help="worker SIGKILLs, each followed by a restart")
    parser.add_argument("--coordinator-kills", type=int, default=3,
                        help="coordinator SIGKILLs, each followed by a restart on the same store")
    parser.add_argument("--workers", type=int, default=3, help="worker processes (default 3)")
    parser.add_argument("--replicates", type=int, metavar="N",
                        help="seeds per point instead of the config's: more jobs, kills spread wider")
    parser.add_argument("--seed", type=int, default=1, help="seed of the kill schedule")
    parser.add_argument("--lease-seconds", type=float, default=3.0, help="the coordinator's --lease-seconds")
    parser.add_argument("--timeout", type=float, default=600.0, help="give up after this many seconds")
    parser.add_argument("--workdir", metavar="DIR", help="where the store and logs go (default: a new temp dir)")
    parser.add_argument("--json", action="store_true", help="print the report as one JSON document")
    args = parser.parse_args(argv)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # run the cleanup: no process left behind
    if args.config:
        config = yaml.safe_load(Path(args.config).read_text())
        config.setdefault("name", Path(args.config).stem)
    else:
        config = BUILTIN[args.kind]
    if args.replicates is not None:
        config = {**config, "replicates": args.replicates}
    report = run_chaos(config, workers=args.workers, kills=args.kills, coordinator_kills=args.coordinator_kills,
                       seed=args.seed, lease_seconds=args.lease_seconds, timeout=args.timeout,
                       workdir=Path(args.workdir) if args.workdir else None,
                       log=(lambda _t: None) if args.json else (lambda t: print(t, flush=True)))
    print(json.dumps(report.to_dict(), indent=1) if args.json else report.text())
    return 0 if report.ok else 1


if __name__ == "__main__":
    sys.exit(main())
