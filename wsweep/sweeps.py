"""Submitting a sweep config and following it to the end: shared by ``submit`` and ``run``."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from coordinator.lifecycle import SweepState
from wcore.config import MAX_CONFIG_TEXT
from wcore.sweep import SweepConfig, parse_sweep_text
from wcore.validate import JobError
from wsweep.client import RemoteService
from wsweep.progress import Progress


def read_config_text(path: str, flag: str = "CONFIG") -> str:
    """A config file's text: UTF-8, at most MAX_CONFIG_TEXT characters; errors name ``flag``."""
    try:
        with open(path, encoding="utf-8") as f:
            text = f.read(MAX_CONFIG_TEXT + 1)  # never the whole of a huge file
    except OSError as exc:
        raise JobError(flag, f"cannot read {path!r}: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise JobError(flag, f"{path!r} is not UTF-8 text") from None
    if len(text) > MAX_CONFIG_TEXT:
        raise JobError(path, f"is longer than the limit of {MAX_CONFIG_TEXT} characters")
    return text


def read_config(path: str, overrides: list[str]) -> tuple[str, SweepConfig]:
    """The config file's text, validated here first so bad input never reaches the coordinator."""
    text = read_config_text(path)
    return text, parse_sweep_text(text, path, overrides)


def submit(service: RemoteService, path: str, text: str, overrides: list[str]) -> int:
    return service.submit(text, path, overrides)["sweep_id"]


#: How often a sweep followed to its end is asked for its status: every POLL seconds, and more
#: often as its end nears, down to every SOONEST seconds (:func:`next_poll`) — and at once when
#: the coordinator announces its end.
POLL = 1.0
SOONEST = 0.05


def wait(service: RemoteService, sweep_id: int, progress: Progress | None = None,
         check: Callable[[], None] | None = None) -> dict[str, Any]:
    """Poll the sweep's status until it is no longer running; returns its last status.

    ``check`` is called at every poll and may raise to stop waiting.
    """
    progress = progress or Progress()
    early = False  # a poll was made early, on an announcement
    with service.ended(sweep_id) as ended:
        while True:
            if check is not None:
                check()
            status = service.status(sweep_id)
            sweep = status["sweeps"][0]
            progress.update(sweep, len(status["workers"]))
            if sweep["state"] != SweepState.RUNNING:
                progress.close()
                return sweep
            if ended.wait(next_poll(progress.seconds_left)):
                ended.clear()
                if early:  # the sweep ran on after an announcement: the next ones wait SOONEST, so a
                    time.sleep(SOONEST)  # peer putting on its key again and again gains no faster polls
                early = True


def next_poll(seconds_left: float | None) -> float:
    """Seconds until the next status poll of a sweep expected to end in ``seconds_left`` (None: not
    known, as for a search): POLL while its end is further than four times that, then a quarter
    of the time left, down to SOONEST — so its end is seen within about SOONEST seconds unless the
    estimate was four times too long, with a poll a second rather than ten while it runs (each
    costs the coordinator a status document)."""
    if seconds_left is None:
        return POLL
    return min(POLL, max(SOONEST, seconds_left / 4))
