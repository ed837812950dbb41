"""Many worker sessions against one coordinator: its memory per session and the lease round trip.

A real coordinator process on loopback; client processes each hold many Zenoh sessions (one
per simulated worker), each with its own liveliness token, asking for leases (four jobs at a
time; after an empty one, again after the ``retry_after`` it was given, as a worker does) and
sending the results of the jobs it gets (computed once: the point is the coordinator's side).
Every job must be done once; the script prints the coordinator's resident memory idle and
with every session connected (MiB per session beyond its own), its CPU per result, and the
lease round trip (p50 / p99) as the sessions saw it — first for a few sessions making the
same requests (``--baseline``), so the CPU per result of many sessions has its comparison.

    python bench/sessions.py [--sessions 100] [--procs 4] [--jobs 2000] [--baseline 4]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import multiprocessing
import statistics
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

from wcore import codec
from wcore.job import Job
from wcore.train import run_job
from wire import protocol as p
from wsweep.cluster import LocalCluster, wait_for

sys.path.insert(0, str(Path(__file__).parent))
from service import cpu_seconds, rss_kib, tiny_grid  # noqa: E402


@contextlib.contextmanager
def worker_sessions(endpoint: str, names: list[str]) -> Iterator[list]:
    """A Zenoh client session of ``endpoint`` for each simulated worker of ``names``, each holding
    the worker's liveliness token; all closed at the end."""
    import zenoh

    from wire.zconf import ZenohOptions

    options = ZenohOptions(mode="client", connect=[endpoint], multicast_scouting=False)
    sessions = [zenoh.open(options.to_config()) for _ in names]
    tokens = [session.liveliness().declare_token(p.worker_key(name)) for session, name in zip(sessions, names)]
    try:
        yield sessions
    finally:
        for token in tokens:
            token.undeclare()
        for session in sessions:
            session.close()


def clients(endpoint: str, first: int, count: int, until: float, out: multiprocessing.Queue) -> None:
    """``count`` worker sessions in one process, leasing and answering until ``until``."""
    names = [f"sim-{first + k}" for k in range(count)]
    with worker_sessions(endpoint, names) as sessions:
        out.put(_work(sessions, names, until))


def _work(sessions: list, names: list[str], until: float) -> tuple[list[float], int]:
    """Lease and answer with each session in turn until ``until``: (lease round trips, results acknowledged)."""
    results: dict[str, dict] = {}  # one result per job spec: the coordinator's work is what is measured
    round_trips, done = [], 0
    next_ask = [0.0] * len(sessions)  # as a worker does: after an empty lease, ask again after its retry_after
    while time.time() < until:
        for k, (session, name) in enumerate(zip(sessions, names)):
            if time.monotonic() < next_ask[k]:
                continue
            started = time.perf_counter()
            answer = p.ask(session, p.KEY_LEASE, p.LeaseRequest(name, 4).encode(), 10)
            round_trips.append(time.perf_counter() - started)
            if answer is None or answer.ok is None:
                continue
            lease = p.LeaseReply.decode(answer.ok)
            grants = lease.grants
            if not grants:
                next_ask[k] = time.monotonic() + lease.retry_after
            outcomes = []
            for grant in grants:
                key = json.dumps(grant.job, sort_keys=True)
                if key not in results:
                    results[key] = codec.to_wire(run_job(Job.from_dict(grant.job)))
                outcomes.append(p.Outcome(grant.lease, grant.job_id, result=results[key]))
            if outcomes:
                reply = p.ask(session, p.KEY_RESULT, p.ResultRequest(name, tuple(outcomes)).encode(), 10)
                done += len(p.ResultReply.decode(reply.ok).acks) if reply and reply.ok else 0
        time.sleep(0.01)
    return round_trips, done


def run(sessions: int, procs: int, jobs: int, seconds: float) -> float:
    """One run: prints its figures, returns the coordinator's CPU seconds per result."""
    with tempfile.TemporaryDirectory() as tmp:
        cluster = LocalCluster(Path(tmp) / "sweeps.db", log_dir=tmp, verbosity=("-q",))
        try:
            cluster.start_coordinator()
            pid = cluster.coordinator.pid
            idle = rss_kib(pid)
            values = [round(0.1 + 0.9 * k / (jobs - 1), 9) for k in range(jobs)]
            config = tiny_grid(training={"q_steps": 100, "w_steps": 100, "test_steps": 100},
                               grid={"rewards.r1": values})
            ctx = multiprocessing.get_context("spawn")
            out = ctx.Queue()
            until = time.time() + seconds
            per = sessions // procs
            workers = [ctx.Process(target=clients, args=(cluster.endpoint, k * per, per, until, out))
                       for k in range(procs)]
            for proc in workers:
                proc.start()
            wait_for(lambda: len(cluster.service.status(None)["workers"]) == per * procs, 120, 0.5,
                     "every session's token")
            connected = rss_kib(pid)
            cpu_before = cpu_seconds(pid)
            sweep = cluster.submit(config)
            status = cluster.wait_done(sweep, seconds + 60)
            cpu = cpu_seconds(pid) - cpu_before
            after = rss_kib(pid)
            trips = []
            for _ in workers:
                round_trips, _done = out.get(timeout=seconds + 60)
                trips += round_trips
            for proc in workers:
                proc.join(30)
            n = per * procs
            counts = status["counts"]
            print(f"sessions: {n} worker sessions in {procs} processes, {jobs} jobs: done "
                  f"{counts['done']}, failed {counts['failed']}, ignored {cluster.service.status(None)['counters']}")
            print(f"sessions: coordinator RSS idle {idle / 1024:.0f} MiB, {n} sessions connected "
                  f"{connected / 1024:.0f} MiB ({(connected - idle) / 1024 / n:.2f} MiB a session), after the "
                  f"sweep {after / 1024:.0f} MiB ({(after - idle) / 1024 / n:.2f} MiB a session)")
            trips.sort()
            per_result = cpu / max(1, counts["done"])
            print(f"sessions: lease round trip p50 {1000 * statistics.median(trips):.1f} ms, p99 "
                  f"{1000 * trips[int(0.99 * (len(trips) - 1))]:.1f} ms over {len(trips)} requests; "
                  f"coordinator CPU {1e6 * per_result:.0f} us per result")
            return per_result
        finally:
            cluster.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sessions", type=int, default=100)
    parser.add_argument("--procs", type=int, default=4)
    parser.add_argument("--jobs", type=int, default=2000)
    parser.add_argument("--seconds", type=float, default=40.0)
    parser.add_argument("--baseline", type=int, default=4, metavar="N",
                        help="first the same run with N sessions (in two processes), to compare the "
                        "coordinator's CPU per result (0: no baseline)")
    args = parser.parse_args()
    baseline = run(args.baseline, 2, args.jobs, args.seconds) if args.baseline else None
    many = run(args.sessions, args.procs, args.jobs, args.seconds)
    if baseline:
        print(f"sessions: coordinator CPU per result with {args.sessions} sessions / with {args.baseline}, "
              f"the same requests each: {many / baseline:.2f}")


if __name__ == "__main__":
    main()
