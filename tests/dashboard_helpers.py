"""Real parts for dashboard tests and benchmarks: ``wsweep dashboard`` as a process, headless Chromium."""

from __future__ import annotations

import re
import select
import subprocess
import sys

from tests.service_helpers import ROOT

#: Debian's Chromium and its driver (apt-get install chromium chromium-driver).
CHROMIUM, CHROMEDRIVER = "/usr/bin/chromium", "/usr/bin/chromedriver"


def start_dashboard(*source: str) -> tuple[subprocess.Popen, str]:
    """``wsweep dashboard`` on a free port; returns the process and the URL it printed."""
    proc = subprocess.Popen([sys.executable, "-m", "wsweep", "dashboard", *source, "--listen", "127.0.0.1:0"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
                            start_new_session=True)
    ready, _, _ = select.select([proc.stdout], [], [], 60)
    line = proc.stdout.readline() if ready else ""
    match = re.search(r"http://127\.0\.0\.1:\d+/", line)
    if not match:
        proc.kill()
        raise AssertionError(f"the dashboard printed no URL: {line!r} {proc.stderr.read()}")
    return proc, match.group(0)


def stop(proc: subprocess.Popen) -> None:
    proc.terminate()
    proc.wait(15)


def chromium():
    """A headless Chromium at 1280 x 800 that keeps the console log."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    for arg in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage", "--window-size=1280,800",
                "--enable-unsafe-swiftshader"):  # WebGL (parallel coordinates) in software, without a warning
        options.add_argument(arg)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(service=Service(CHROMEDRIVER), options=options)
    driver.set_script_timeout(30)
    return driver
