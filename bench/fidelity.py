"""Fidelity check: does this implementation behave like SPEC's reference figures?

Not a test.  Runs the paper's best forager (0.7, 0, 0.1, 0, 0.5, 0) with the
default world and budget over N seeds and prints mean F (sd), mean P, the split
into stuck (F < 1), foraging (F >= 4) and in between, and F, P within the
foraging group.  SPEC 4 (1000 seeds): mean F ~ 4.8 (sd ~ 2.7), mean P ~ 0.042;
~1/5 stuck, ~2/3 foraging, within those F ~ 6.6, P ~ 0.05.

``--grid`` instead runs the paper's 125-grid (r1, r3, r5 in {0.1, ..., 0.9},
r2 = r4 = r6 = 0) on one seed and prints the ten best foragers and the ten best
predator-avoiders (lowest P, then highest F).  SPEC: every one of the ten best
foragers has nest reward 0.1 or 0.3; the best avoiders have P = 0 with a high
predator reward.

    python bench/fidelity.py [--seeds 100] [--processes 2]
    python bench/fidelity.py --grid [--seed 0]
"""

from __future__ import annotations

import argparse
import itertools
import multiprocessing
import statistics

from wcore.config import job_from_config
from wcore.job import PAPER_REWARD_NAMES
from wcore.train import run_job

BEST_FORAGER = (0.7, 0.0, 0.1, 0.0, 0.5, 0.0)
GRID_VALUES = (0.1, 0.3, 0.5, 0.7, 0.9)


def evaluate(point: tuple[tuple[float, ...], int]) -> tuple[tuple[float, ...], int, float, float]:
    """(rewards, seed, F, P) of one job with the default world and budget."""
    rewards, seed = point
    job = job_from_config({"rewards": dict(zip(PAPER_REWARD_NAMES, rewards, strict=True)), "seed": seed})
    result = run_job(job)
    return rewards, seed, result.F, result.P


def run_all(points: list, processes: int) -> list:
    if processes <= 1:
        return [evaluate(p) for p in points]
    with multiprocessing.get_context("spawn").Pool(processes) as pool:
        return pool.map(evaluate, points, chunksize=4)


def seeds_report(n: int, processes: int) -> None:
    results = run_all([(BEST_FORAGER, seed) for seed in range(n)], processes)
    F = [r[2] for r in results]
    P = [r[3] for r in results]
    stuck = [f for f in F if f < 1]
    foraging = [(f, p) for f, p in zip(F, P, strict=True) if f >= 4]
    print(f"best forager {BEST_FORAGER} over {n} seeds (0..{n - 1}):")
    print(f"  mean F {statistics.mean(F):.2f} (sd {statistics.pstdev(F):.2f}), mean P {statistics.mean(P):.3f}")
    between = n - len(stuck) - len(foraging)
    print(f"  stuck (F < 1): {len(stuck)}   foraging (F >= 4): {len(foraging)}   between: {between}")
    if foraging:
        print(f"  foraging group: mean F {statistics.mean(f for f, _ in foraging):.2f}, "
              f"mean P {statistics.mean(p for _, p in foraging):.3f}")  # fmt: skip
    print("  SPEC (1000 seeds): F 4.8 (sd 2.7), P 0.042; ~1/5 stuck, ~2/3 foraging with F 6.6, P 0.05")


def grid_report(seed: int, processes: int) -> None:
    points = [((r1, 0.0, r3, 0.0, r5, 0.0), seed) for r1, r3, r5 in itertools.product(GRID_VALUES, repeat=3)]
    results = run_all(points, processes)

    def line(r):
        rewards, _, F, P = r
        robot = f"food({rewards[0]:.3f}),nest({rewards[2]:.3f}),predator({rewards[4]:.3f})"
        return f"  robot=[{robot}]  F {F:6.3f}  P {P:.3f}"

    foragers = sorted(results, key=lambda r: -r[2])[:10]
    print(f"125-grid, seed {seed}: the 10 best foragers")
    print("\n".join(line(r) for r in foragers))
    nests = sorted({r[0][2] for r in foragers})
    verdict = "yes" if set(nests) <= {0.1, 0.3} else "NO"
    print(f"  nest rewards among them: {nests}; all 0.1 or 0.3: {verdict}")
    print("the 10 best predator-avoiders (lowest P, then highest F)")
    print("\n".join(line(r) for r in sorted(results, key=lambda r: (r[3], -r[2]))[:10]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=100, help="number of seeds for the best forager")
    parser.add_argument("--grid", action="store_true", help="run the 125-grid on one seed instead")
    parser.add_argument("--seed", type=int, default=0, help="the grid's seed")
    parser.add_argument("--processes", type=int, default=2, help="worker processes (spawned)")
    args = parser.parse_args()
    if args.grid:
        grid_report(args.seed, args.processes)
    else:
        seeds_report(args.seeds, args.processes)


if __name__ == "__main__":
    main()
