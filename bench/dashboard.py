"""Dashboard benchmark (not a test): it prints its figures.

- the time until the page of a sweep of 10 000 results is drawn in the browser
  (headless Chromium, from navigation start to the page's ``wsweep-ready`` mark: the
  ranked table and F against P, the first screen at 1280 x 800), the first time (the
  browser compiles plotly.js, the coordinator builds the results document) and again;
  and until the plots below (heat map, parallel coordinates, main effects, drawn when
  scrolled to) are drawn too;
- the coordinator's throughput on a 10 000-job grid of tiny jobs with no dashboard,
  with the dashboard sending live status to a listener (one status request a second),
  with a browser (on the same 2 cores) showing that sweep's page live (which also asks
  for the growing results document as they come in), and with no dashboard again;
- the interval between the live status events while a sweep runs.

A real coordinator, 2 worker processes and ``wsweep dashboard --connect`` over Zenoh
on 127.0.0.1, as the tests run them.

    python bench/dashboard.py [--points 10000] [--workers 2]
"""

from __future__ import annotations

import argparse
import signal
import statistics
import sys
import threading
import time
import urllib.request
from pathlib import Path

from wsweep.cluster import LocalCluster, wait_for

sys.path.insert(0, str(Path(__file__).parent))  # the service benchmark's helpers, run from anywhere
from service import machine, span, tiny_grid, with_cluster  # noqa: E402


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


def listen(url: str, times: list[float], until: threading.Event) -> None:
    """Record when each status event arrives, until ``until`` is set (then at the next event)."""
    with urllib.request.urlopen(f"{url}api/events", timeout=60) as stream:
        while not until.is_set():
            if stream.readline().startswith(b"event: status"):
                times.append(time.monotonic())


def throughput(cluster: LocalCluster, points: int, name: str) -> float:
    """Jobs per second through the service for a grid of tiny jobs submitted now."""
    sweep_id = cluster.submit(grid(points, name))
    return watched_throughput(cluster, sweep_id)


def watched_throughput(cluster: LocalCluster, sweep_id: int) -> float:
    cluster.wait_done(sweep_id, timeout=900)
    wall, _, n = span(cluster.db, sweep_id)
    return n / wall


def run(cluster: LocalCluster, points: int, workers: int) -> None:
    alone = throughput(cluster, points, "no-dashboard")
    print(f"throughput, {points} jobs on {workers} workers, no dashboard: {alone:.0f} jobs/s")

    dashboard, url = cluster.start_dashboard()
    events: list[float] = []
    done = threading.Event()
    threading.Thread(target=listen, args=(url, events, done), daemon=True).start()
    listened = throughput(cluster, points, "status-listener")
    done.set()
    gaps = [b - a for a, b in zip(events, events[1:])]
    print(f"throughput with the dashboard sending live status to a listener: {listened:.0f} jobs/s; "
          f"{len(events)} status events, interval min {min(gaps):.3f} s, median {statistics.median(gaps):.3f} s")

    driver = chromium()
    try:
        first = ready_seconds(driver, f"{url}sweeps/1")
        table = mark_seconds(driver, "wsweep-table")
        again = [ready_seconds(driver, f"{url}sweeps/1") for _ in range(3)]
        below = below_seconds(driver)
        print(f"sweep page of {points} results ready in the browser (table, F against P): {first:.2f} s the first "
              f"time (the table alone {table:.2f} s), then {', '.join(f'{s:.2f}' for s in again)} s; the plots "
              f"below it drawn {below:.2f} s after a scroll to them")
        watched = cluster.submit(grid(points, "page-open"))
        driver.get(f"{url}sweeps/{watched}")  # its page, live: the results asked again as they come in
        print(f"throughput with a browser on this machine showing the sweep's page live: "
              f"{watched_throughput(cluster, watched):.0f} jobs/s")
    finally:
        driver.quit()
    cluster.kill(dashboard, signal.SIGTERM)
    print(f"throughput with no dashboard again: {throughput(cluster, points, 'no-dashboard-again'):.0f} jobs/s")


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
