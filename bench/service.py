"""Service benchmarks (not tests): they print their figures.

``efficiency``  the paper grid (125 jobs) with N workers: wall time from the first
                lease to the last stored result against (sum of job times) / N.
``throughput``  a grid of tiny jobs (a few hundred steps each) through coordinator,
                workers and store: jobs per second, end to end.
``memory``      the coordinator's resident memory before and after a 100 000-job grid
                is submitted, and while it is being leased.

Every part runs a real coordinator process and real worker processes over Zenoh
on 127.0.0.1 (scouting off), as the tests do.

    python bench/service.py [efficiency|throughput|memory|all] [--workers 2]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path

import yaml

from coordinator.store import Store
from wsweep.cluster import LocalCluster, wait_for


def machine() -> str:
    model = next((line.split(":", 1)[1].strip() for line in Path("/proc/cpuinfo").read_text().splitlines()
                  if line.startswith("model name")), platform.processor())
    return f"{model}, {os.cpu_count()} cores, Python {platform.python_version()}"


def span(db: str, sweep_id: int) -> tuple[float, float, int]:
    """(first lease -> last stored result in seconds, sum of job seconds, results)."""
    with Store(db, readonly=True) as store:
        first = store.first_lease_time(sweep_id)
        rows = [row for row in store.jobs_with_results(sweep_id) if row["body"] is not None]
    last = max(r["stored"] for r in rows)
    return last - first, sum(json.loads(r["body"])["seconds"] for r in rows), len(rows)


def tiny_grid(training: dict, grid: dict) -> dict:
    """The quick config's world with the given training budget and grid."""
    config = yaml.safe_load(Path("configs/quick.yaml").read_text())
    return {**config, "replicates": 1, "training": training, "grid": grid}


def with_cluster(workers: int, fn, **kw):
    with tempfile.TemporaryDirectory() as tmp:
        cluster = LocalCluster(Path(tmp) / "sweeps.db", log_dir=tmp, verbosity=("-q",), **kw)
        try:
            cluster.start_coordinator()
            for _ in range(workers):
                cluster.start_worker()
            wait_for(lambda: len(cluster.service.status(None)["workers"]) == workers, 60, what="the workers")
            return fn(cluster)
        finally:
            cluster.close()


def efficiency(workers: int) -> None:
    def run(cluster: LocalCluster) -> None:
        sweep_id = cluster.submit(yaml.safe_load(Path("configs/paper-systematic.yaml").read_text()))
        cluster.wait_done(sweep_id, timeout=600)
        wall, job_seconds, n = span(cluster.db, sweep_id)
        ideal = job_seconds / workers
        print(f"efficiency: paper grid, {n} jobs, {workers} workers: wall {wall:.2f} s, "
              f"sum of job times {job_seconds:.2f} s, (sum)/{workers} = {ideal:.2f} s -> "
              f"wall is {100 * (wall / ideal - 1):+.1f}% of ideal (parallel efficiency {100 * ideal / wall:.1f}%)")

    with_cluster(workers, run)


def throughput(workers: int, points: int = 4000) -> None:
    def run(cluster: LocalCluster) -> None:
        values = [round(0.1 + 0.9 * k / (points - 1), 9) for k in range(points)]
        config = tiny_grid(training={"q_steps": 100, "w_steps": 100, "test_steps": 100},
                           grid={"rewards.r1": values})
        sweep_id = cluster.submit(config)
        cluster.wait_done(sweep_id, timeout=600)
        wall, job_seconds, n = span(cluster.db, sweep_id)
        print(f"throughput: {n} jobs of 300 steps, {workers} workers: {wall:.2f} s -> {n / wall:.0f} jobs/s "
              f"(compute alone: {1000 * job_seconds / n:.2f} ms a job)")

    with_cluster(workers, run)


def rss_kib(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise RuntimeError("no VmRSS")


def memory(workers: int) -> None:
    def run(cluster: LocalCluster) -> None:
        pid = cluster.coordinator.pid
        before = rss_kib(pid)
        axis = [round(0.001 * k, 6) for k in range(1, 101)]
        config = tiny_grid(training={"q_steps": 100, "w_steps": 100, "test_steps": 100},
                           grid={"rewards.r1": axis, "rewards.r3": axis, "rewards.r5": axis[:10]})
        started = time.monotonic()
        sweep_id = cluster.submit(config)
        submitted = rss_kib(pid)
        print(f"memory: coordinator RSS {before / 1024:.0f} MiB before; a {100 * 100 * 10}-job grid stored in "
              f"{time.monotonic() - started:.1f} s; RSS {submitted / 1024:.0f} MiB after")
        samples = []
        for _ in range(8):
            time.sleep(5)
            samples.append((cluster.sweep_status(sweep_id)["counts"]["done"], rss_kib(pid)))
        series = ", ".join(f"{done} done: {rss / 1024:.0f}" for done, rss in samples)
        print(f"memory: RSS (MiB) while {workers} workers work through it: {series}")

    with_cluster(workers, run)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("part", nargs="?", default="all", choices=["efficiency", "throughput", "memory", "all"])
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    print(f"machine: {machine()}")
    for part in ("efficiency", "throughput", "memory"):
        if args.part in (part, "all"):
            globals()[part](args.workers)


if __name__ == "__main__":
    main()
