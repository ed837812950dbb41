"""Chaos on the command line: a sweep on loopback while workers and the coordinator are SIGKILLed.

The harness is :mod:`wsweep.chaos` (its docstring says what it does and checks).
The exit status is 0 when nothing was lost, duplicated or changed.

    python bench/chaos.py grid --kills 10 --coordinator-kills 3 --seed 1
    python bench/chaos.py ga --kills 5 --coordinator-kills 2
    python bench/chaos.py grid --replicates 6 --kills 30 --coordinator-kills 6
    python bench/chaos.py --config my-sweep.yaml --kills 30 --workers 3 --json
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
from pathlib import Path

import yaml

from wsweep.chaos import BUILTIN, run_chaos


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
