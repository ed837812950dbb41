"""``wsweep coordinator`` with the CPU time of its loop's thread accounted by part, for
``bench/cluster.py --breakdown``: where a live coordinator's time per result goes.

    WSWEEP_ACCOUNT=FILE python -m accounted_coordinator coordinator --listen ... (run from bench/)

The parts are the coordinator's handlers of each message, its reading, checking, storing and
leasing in Python, its queueing of the next jobs, its replies, and each SQL statement (by its
first words); each part's *own* time is counted, the parts it calls taken out, so the parts add
up to the thread's time (what none of them covers — the loop, the Zenoh calls between — is the
rest).  A statement's part is its execution up to its first row: the rows a query reads after
that count to the part reading them (the results' attempts, their jobs' check keys: parts of their
own).  Every half second the thread's CPU seconds so far, the
results stored, and each part's own seconds and calls are written to FILE as JSON.  The timers
cost ~1 us a call, a few dozen calls a message: well under 0.5 us a result.
"""

from __future__ import annotations

import collections
import json
import os
import sys
import threading
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # this tree's packages, as `-m wsweep` from its root

from wsweep.cli import BLAS_THREADS, entry  # noqa: E402 (wsweep.cli imports no numpy)

for _name, _value in BLAS_THREADS.items():  # as wsweep.cli.main sets them, before numpy is imported below
    os.environ.setdefault(_name, _value)

from coordinator import service  # noqa: E402
from coordinator.store import Store  # noqa: E402
from wcore import codec  # noqa: E402
from wire import protocol as p  # noqa: E402

#: Seconds between two writes of the account.
EVERY = 0.5


class Account:
    """Each part's own CPU seconds and calls, on the loop's thread only."""

    def __init__(self) -> None:
        self.own: collections.Counter[str] = collections.Counter()
        self.calls: collections.Counter[str] = collections.Counter()
        self.children: list[float] = []  # the time of the parts called by each part running, innermost last
        self.thread: int | None = None
        self.stored = 0  # results stored

    def timed(self, name: str, fn: Any) -> Any:
        def run(*args: Any, **kwargs: Any) -> Any:
            if threading.get_ident() != self.thread:
                return fn(*args, **kwargs)
            start = time.thread_time()
            self.children.append(0.0)
            try:
                return fn(*args, **kwargs)
            finally:
                spent, children = time.thread_time() - start, self.children.pop()
                self.own[name] += spent - children
                self.calls[name] += 1
                if self.children:
                    self.children[-1] += spent
        return run

    def write(self, path: str) -> None:
        """Write the account to ``path`` every EVERY seconds (a daemon thread's loop)."""
        clock = time.pthread_getcpuclockid(self.thread)
        while True:
            text = json.dumps({"thread": time.clock_gettime(clock), "stored": self.stored, "own": self.own,
                               "calls": self.calls})
            Path(f"{path}.tmp").write_text(text)
            os.replace(f"{path}.tmp", path)
            time.sleep(EVERY)


class _Timed:
    """A store's SQLite connection whose statements are parts, named by their first words."""

    def __init__(self, db: Any, account: Account):
        self._db, self._account, self._names = db, account, {}

    def _run(self, fn: Any, sql: str, *args: Any) -> Any:
        name = self._names.get(sql)
        if name is None:
            name = self._names[sql] = "SQL " + " ".join(sql.split())[:48]
        return self._account.timed(name, fn)(sql, *args)

    def execute(self, sql: str, *args: Any) -> Any:
        return self._run(self._db.execute, sql, *args)

    def executemany(self, sql: str, *args: Any) -> Any:
        return self._run(self._db.executemany, sql, *args)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._db, name)


def account_coordinator(path: str) -> None:
    """Wrap the coordinator's parts (the classes' and modules' functions, before any is made) so that
    the coordinator this process runs next accounts its loop's thread, written to ``path``."""
    account = Account()
    coordinator = service.Coordinator
    loop = coordinator._loop

    def accounted_loop(self: Any) -> None:
        account.thread = threading.get_ident()
        threading.Thread(target=account.write, args=(path,), daemon=True).start()
        loop(self)

    coordinator._loop = accounted_loop
    for key in p.REQUESTS:  # the handler of each message: _on_lease for wsweep/lease, ...
        method = f"_on_{key.rsplit('/', 1)[1]}"
        setattr(coordinator, method, account.timed(f"message {key}", getattr(coordinator, method)))
    for name, part in (("handle_results", "result messages' transactions"), ("advance_sweeps", "queueing jobs"),
                       ("tick", "ticks"), ("_liveliness_changed", "liveliness")):
        setattr(coordinator, name, account.timed(part, getattr(coordinator, name)))
    coordinator._send = staticmethod(account.timed("replying", coordinator._send))
    service._payload = account.timed("taking payloads", service._payload)
    p.ResultRequest.decode = classmethod(account.timed("reading result messages", p.ResultRequest.decode.__func__))
    codec.check_results = account.timed("checking results", codec.check_results)
    Store.lease = account.timed("leasing", Store.lease)
    Store.jobs_check_keys = account.timed("the results' jobs' check keys", Store.jobs_check_keys)
    Store._attempts_of = account.timed("the results' attempts", Store._attempts_of)
    record_outcomes = account.timed("storing results", Store.record_outcomes)

    def counted(*args: Any, **kwargs: Any) -> list[Any]:
        acks = record_outcomes(*args, **kwargs)
        account.stored += sum(ack is p.Ack.STORED for ack in acks)
        return acks

    Store.record_outcomes = counted
    # A chunk's jobs are made as the INSERT reads them: made first here, their texts are a part of their own.
    insert_jobs, texts = Store.insert_jobs, account.timed("queueing jobs: their texts", list)
    Store.insert_jobs = lambda self, sweep_id, jobs, *args: insert_jobs(self, sweep_id, texts(jobs), *args)
    init = Store.__init__

    def timed_init(self: Store, *args: Any, **kwargs: Any) -> None:
        init(self, *args, **kwargs)
        self.db = _Timed(self.db, account)

    Store.__init__ = timed_init


if __name__ == "__main__":
    account_coordinator(os.environ["WSWEEP_ACCOUNT"])
    entry()
