"""What users are shown, as plain documents: the same from the store file and over Zenoh.

Rows are aggregated per point: with replicates, F, P and fitness are the mean
over the point's seeds, with the sample standard deviation beside them.
"""

from __future__ import annotations

import json
import statistics
import sys
from typing import Any

from coordinator.store import Store
from wcore import codec
from wcore.config import job_from_config
from wcore.sweep import point_name
from wcore.validate import JobError


def sweep_summary(store: Store, sweep: Any) -> dict[str, Any]:
    """A sweep's identity, state and job counts (a GA's: also its generation and their number)."""
    summary = {
        "id": sweep["id"],
        "name": sweep["name"],
        "kind": sweep["kind"],
        "state": sweep["state"],
        "total": sweep["total"],
        "counts": store.counts(sweep["id"]),
        "created": sweep["created"],
        "finished": sweep["finished"],
        "error": sweep["error"],  # why it failed (state "failed"), else None
    }
    if sweep["kind"] == "ga":
        summary["generation"] = store.current_generation(sweep["id"])
        summary["generations"] = json.loads(sweep["config"])["ga"]["generations"]
    return summary


def sweep_report(store: Store, sweep: Any) -> dict[str, Any]:
    """Everything ``wsweep results`` shows of one sweep, as JSON-ready data."""
    config = json.loads(sweep["config"])
    agents = [a.name for a in job_from_config({k: config[k] for k in ("agents", "rewards") if k in config}).agents]
    by_point: dict[int, list[Any]] = {}
    for row in store.result_rows(sweep["id"]):
        by_point.setdefault(row["point"], []).append(row)
    rows = [_aggregate(point, results) for point, results in sorted(by_point.items())]
    generations = [
        {
            "generation": g["generation"],
            "size": len(json.loads(g["population"])),
            "points": json.loads(g["points"]),  # the row (point) of each genome of the population
            "best": g["best"],
            "mean": g["mean"],
            "complete": g["fitness"] is not None,
        }
        for g in store.generations(sweep["id"])
    ]
    failed = [
        {"job_id": f["id"], "params": json.loads(f["params"]), "attempts": f["attempts"], "error": f["error"]}
        for f in store.failed_jobs(sweep["id"])
    ]
    return {
        "sweep": sweep_summary(store, sweep),
        "agents": agents,
        "varying": _varying(config),
        "fitness_weights": config.get("fitness", {}),
        "rows": rows,
        "generations": generations,
        "failed": failed,
    }


def _aggregate(point: int, results: list[Any]) -> dict[str, Any]:
    params = json.loads(results[0]["params"])
    row: dict[str, Any] = {
        "point": point,
        "name": point_name(params),
        "params": params,
        "n": len(results),
        "seeds": [r["seed"] for r in results],
        "job_ids": [r["job_id"] for r in results],
    }
    for key in ("F", "P", "fitness"):
        values = [r[key] for r in results]
        row[key], row[f"{key}_sd"] = _mean_sd(values)
    shares = [json.loads(r["ownership"]) for r in results]
    row["ownership"] = [statistics.fmean(column) for column in zip(*shares)]
    return row


def _mean_sd(values: list[float]) -> tuple[float, float]:
    """Mean and sample standard deviation, finite for any finite values (scaled where the plain
    sums would overflow: results with fitness near 1e308 are legal when the weights are huge)."""
    scale = max(abs(v) for v in values) or 1.0
    if scale < 1e150:  # the plain formulas, exact as before
        return statistics.fmean(values), statistics.stdev(values) if len(values) > 1 else 0.0
    scaled = [v / scale for v in values]
    sd = statistics.stdev(scaled) * scale if len(values) > 1 else 0.0
    return statistics.fmean(scaled) * scale, min(sd, sys.float_info.max)


def _varying(config: dict[str, Any]) -> list[str]:
    if config.get("kind") == "ga":
        return [f"rewards.{name}" for name in config["ga"]["genes"]]
    return list(config.get("grid", {}))


def status_document(store: Store, sweeps: list[Any], workers: list[str]) -> dict[str, Any]:
    """What ``wsweep status`` shows: sweeps with counts and failed jobs, workers, counters."""
    out = []
    for sweep in sweeps:
        summary = sweep_summary(store, sweep)
        summary["failed_jobs"] = [
            {"job_id": f["id"], "params": json.loads(f["params"]), "attempts": f["attempts"], "error": f["error"]}
            for f in store.failed_jobs(sweep["id"])
        ]
        out.append(summary)
    return {"sweeps": out, "workers": workers, "counters": store.counters()}


def job_document(store: Store, job_id: int) -> dict[str, Any]:
    row = store.job_detail(job_id)
    if row is None:
        raise JobError("job_id", f"no job {job_id} in the store")
    return {
        "job_id": row["id"],
        "sweep_id": row["sweep_id"],
        "params": json.loads(row["params"]),
        "state": row["state"],
        "error": row["error"],
        "job": json.loads(row["spec"]),
        "result": codec.from_wire(json.loads(row["body"])).to_dict() if row["body"] is not None else None,
    }
