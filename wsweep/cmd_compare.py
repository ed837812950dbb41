"""``wsweep compare``: several sweeps' ranked rows side by side, matched by point."""

from __future__ import annotations

import argparse
import csv
import json
import sys

from wcore.ranking import RANKINGS
from wcore.validate import JobError
from wsweep.args import add_service_source, service
from wsweep.client import parse_sweep_ref
from wsweep.compare import compare, format_compare


def add_parser(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser(
        "compare",
        help="show several sweeps' results side by side, matched by point",
        description="Show the ranked rows of several sweeps side by side: points matched by the values of the "
        "axes the sweeps share, what differs between the sweeps (e.g. training.method) named in the heading, "
        "mean and spread over seeds for each.",
        epilog="example: wsweep compare 3 4 --rank F --top 10 --db sweeps.db",
    )
    parser.add_argument("sweeps", metavar="SWEEP", nargs="+", help="two or more sweep ids (or 'latest')")
    parser.add_argument("--rank", choices=list(RANKINGS), default="F", help="order by the mean of this over the sweeps")
    parser.add_argument("--top", type=int, default=10, help="rows to print (default 10)")
    fmt = parser.add_mutually_exclusive_group()
    fmt.add_argument("--json", action="store_true", help="print one JSON document (all rows)")
    fmt.add_argument("--csv", action="store_true", help="print all rows as CSV")
    add_service_source(parser)
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    if len(args.sweeps) < 2:
        raise JobError("SWEEP", f"compare needs two or more sweeps, got {len(args.sweeps)}")
    if args.top < 1:
        raise JobError("--top", f"must be >= 1, got {args.top}")
    refs = [parse_sweep_ref(text) for text in args.sweeps]
    with service(args) as source:
        doc = compare([source.results(ref) for ref in refs], args.rank)
    if args.json:
        print(json.dumps(doc, indent=1))
    elif args.csv:
        writer = csv.writer(sys.stdout)
        n = len(doc["sweeps"])
        writer.writerow([*doc["axes"], *(f"{name}[{k + 1}]" for k in range(n) for name in ("F", "F_sd", "P", "P_sd"))])
        for row in doc["rows"]:
            writer.writerow([*(row["params"][path] for path in doc["axes"]),
                             *(s[name] for s in row["sweeps"] for name in ("F", "F_sd", "P", "P_sd"))])
    else:
        print(format_compare(doc, args.top))
    return 0
