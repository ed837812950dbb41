"""Dashboard benchmark (not a test): it prints its figures.

- the time until the page of a sweep of 10 000 results is drawn in the browser
  (headless Chromium, from navigation start to the page's ``wsweep-ready`` mark: the
  ranked table and F against P, the first screen at 1280 x 800), the first time (the
  browser compiles plotly.js, the coordinator builds the results document) and again;
  and until the plots below (heat map, parallel coordinates, main effects, drawn when
  scrolled to) are drawn too;
- the interval between the live status events a page receives while a sweep runs;
- the coordinator's throughput on a 10 000-job grid of tiny jobs with no dashboard,
  and again with the dashboard open on that sweep's page (which asks for the growing
  results document again as they come in).

A real coordinator, 2 worker processes and ``wsweep dashboard --connect`` over Zenoh
on 127.0.0.1, as the tests run them.

    python bench/dashboard.py [--points 10000] [--workers 2]
"""

from __future__ import annotations

import argparse
import statistics
import time

from bench.service import machine, span, tiny_grid, with_cluster
from wsweep.cluster import LocalCluster, wait_for


def grid(points: int, name: str) -> dict:
    """``points`` jobs of 300 steps: two reward axes of sqrt(points) values."""
    side = round(points ** 0.5)
    axis = [round(0.1 + 0.9 * k / (side - 1), 9) for k in range(side)]
    return {**tiny_grid({"q_steps": 100, "w_steps": 100, "test_steps": 100}, {"rewards.r1": axis, "rewards.r3": axis}),
            "name": name}


def chromium():
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = "/usr/bin/chromium"
    for arg in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage", "--window-size=1280,800",
                "--enable-unsafe-swiftshader"):
        options.add_argument(arg)
    return webdriver.Chrome(service=Service("/usr/bin/chromedriver"), options=options)


def ready_seconds(driver, url: str) -> float:
    """Seconds from navigation start until the page marked itself drawn."""
    driver.get(url)
    return mark_seconds(driver, "wsweep-ready")


def mark_seconds(driver, mark: str) -> float:
    """Seconds from navigation start to the page's performance mark ``mark`` (``wsweep-table``: the table drawn)."""
    at = wait_for(lambda: driver.execute_script(
        f"const m = performance.getEntriesByName('{mark}'); return m.length ? m[0].startTime : null"),
        120, 0.02, f"the page's mark {mark}")
    return at / 1000


def below_seconds(driver) -> float:
    """Seconds from scrolling to the bottom until every plot drawn on scrolling to it is drawn."""
    started = time.monotonic()
    driver.execute_script("window.scrollTo(0, document.body.scrollHeight)")
    for plot in ("heat", "effects", "parcoords"):
        driver.execute_script(f"document.getElementById('{plot}').scrollIntoView()")
        wait_for(lambda p=plot: driver.execute_script(f"return document.getElementById('{p}').dataset.drawn"),
                 120, 0.02, f"the {plot} plot")
    return time.monotonic() - started


def run(cluster: LocalCluster, points: int, workers: int) -> None:
    quiet = cluster.submit(grid(points, "no-dashboard"))
    cluster.wait_done(quiet, timeout=900)
    wall, _, n = span(cluster.db, quiet)
    print(f"throughput, no dashboard: {n} jobs, {workers} workers: {wall:.2f} s -> {n / wall:.0f} jobs/s")

    _, url = cluster.start_dashboard()
    driver = chromium()
    try:
        first = ready_seconds(driver, f"{url}sweeps/{quiet}")
        table = mark_seconds(driver, "wsweep-table")
        again = [ready_seconds(driver, f"{url}sweeps/{quiet}") for _ in range(3)]
        below = below_seconds(driver)
        print(f"sweep page of {n} results ready in the browser (table, F against P): {first:.2f} s the first time "
              f"(the table alone {table:.2f} s), then {', '.join(f'{s:.2f}' for s in again)} s; the plots below "
              f"it drawn {below:.2f} s after a scroll to them")

        watched = cluster.submit(grid(points, "with-dashboard"))
        driver.get(f"{url}sweeps/{watched}")  # its page, live: the results asked again as they come in
        driver.execute_script("""window.events = [];
            new EventSource('/api/events').addEventListener('status', () => window.events.push(performance.now()));""")
        cluster.wait_done(watched, timeout=900)
        wall, _, n = span(cluster.db, watched)
        print(f"throughput, dashboard open on the sweep's page: {n} jobs: {wall:.2f} s -> {n / wall:.0f} jobs/s")
        events = driver.execute_script("return window.events")
        gaps = [(b - a) / 1000 for a, b in zip(events, events[1:])]
        if gaps:
            print(f"live status events while it ran: {len(events)}, interval min {min(gaps):.3f} s, "
                  f"median {statistics.median(gaps):.3f} s")
    finally:
        driver.quit()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--points", type=int, default=10_000, help="jobs per sweep (default 10000)")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    print(f"machine: {machine()}")
    started = time.monotonic()
    with_cluster(args.workers, lambda cluster: run(cluster, args.points, args.workers))
    print(f"(benchmark took {time.monotonic() - started:.0f} s)")


if __name__ == "__main__":
    main()
