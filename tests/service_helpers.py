"""Real parts for service tests: a coordinator and workers as separate processes on
127.0.0.1 (multicast scouting off, a free port each), and a client Zenoh session.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import zenoh

from wire.zconf import ZenohOptions
from wsweep.client import RemoteService

ROOT = Path(__file__).resolve().parent.parent


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wsweep(*args: str, timeout: float = 120, check: bool = False, **kw: Any) -> subprocess.CompletedProcess:
    """Run a wsweep command to completion, capturing its output."""
    proc = subprocess.run([sys.executable, "-m", "wsweep", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=kw.pop("cwd", ROOT), **kw)
    if check and proc.returncode != 0:
        raise AssertionError(f"wsweep {' '.join(args)} exited {proc.returncode}:\n{proc.stdout}\n{proc.stderr}")
    return proc


def wait_for(predicate: Callable[[], Any], timeout: float = 60, every: float = 0.1, what: str = "condition") -> Any:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(every)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


class Cluster:
    """A coordinator process, worker processes, and a client session, all on loopback."""

    def __init__(self, tmp: Path, lease_seconds: float = 30.0):
        self.tmp = tmp
        self.db = str(tmp / "sweeps.db")
        self.port = free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        self.lease_seconds = lease_seconds
        self.coordinator: subprocess.Popen | None = None
        self.workers: list[subprocess.Popen] = []
        self.session: zenoh.Session | None = None
        self.service: RemoteService | None = None

    def client_options(self) -> ZenohOptions:
        return ZenohOptions(mode="client", connect=[self.endpoint], multicast_scouting=False, wait_for_router=True)

    @property
    def connect_args(self) -> list[str]:
        return ["--connect", self.endpoint, "--no-multicast-scouting"]

    def _spawn(self, args: list[str], log: str) -> subprocess.Popen:
        out = open(self.tmp / log, "ab")  # noqa: SIM115 - the file outlives this call, closed with the process
        return subprocess.Popen([sys.executable, "-m", "wsweep", *args], stdout=out, stderr=subprocess.STDOUT,
                                cwd=ROOT, start_new_session=True)

    def start_coordinator(self) -> None:
        self.coordinator = self._spawn(
            ["coordinator", "--listen", self.endpoint, "--no-multicast-scouting", "--db", self.db,
             "--lease-seconds", str(self.lease_seconds), "-v"],
            "coordinator.log",
        )
        if self.session is None:  # opening waits for the router; after a restart the session reconnects
            self.session = zenoh.open(self.client_options().to_config())
            self.service = RemoteService(self.session, timeout=10)
        wait_for(self._answers, 60, what="the coordinator to answer")

    def _answers(self) -> bool:
        try:
            self.service.status(None)
            return True
        except Exception:
            return False

    def start_worker(self, *extra: str) -> subprocess.Popen:
        worker = self._spawn(["worker", *self.connect_args, "--procs", "1", *extra],
                             f"worker{len(self.workers)}.log")
        self.workers.append(worker)
        return worker

    def kill(self, proc: subprocess.Popen, sig: int = signal.SIGKILL) -> None:
        if proc.poll() is None:
            os.killpg(proc.pid, sig)
        proc.wait(30)

    def submit(self, config: dict[str, Any], name: str = "test.yaml") -> int:
        path = self.tmp / name
        path.write_text(json.dumps(config))
        proc = wsweep("submit", str(path), *self.connect_args, check=True)
        return int(proc.stdout.strip().splitlines()[-1])

    def sweep_status(self, sweep_id: int) -> dict[str, Any]:
        return self.service.status(sweep_id)["sweeps"][0]

    def wait_done(self, sweep_id: int, timeout: float = 120) -> dict[str, Any]:
        return wait_for(lambda: (s := self.sweep_status(sweep_id))["state"] == "done" and s, timeout,
                        0.2, f"sweep {sweep_id} to finish")

    def logs(self) -> str:
        logs = sorted(self.tmp.glob("*.log"))
        return "\n".join(f"--- {p.name}\n{p.read_text(errors='replace')[-3000:]}" for p in logs)

    def close(self) -> None:
        for worker in self.workers:
            self.kill(worker)
        if self.coordinator is not None:
            self.kill(self.coordinator)
        if self.session is not None:
            self.session.close()


def tiny_grid(**extra: Any) -> dict[str, Any]:
    """A 2 x 2 grid of very short jobs."""
    config = {
        "name": "tiny",
        "kind": "grid",
        "seed": 7,
        "world": {"size": 8, "food": 3},
        "training": {"q_steps": 3000, "w_steps": 3000, "test_steps": 1000},
        "rewards": {"r1": 0, "r2": 0, "r3": 0, "r4": 0, "r5": 0, "r6": 0},
        "grid": {"rewards.r1": [0.3, 0.7], "rewards.r3": [0.1, 0.5]},
    }
    config.update(extra)
    return config
