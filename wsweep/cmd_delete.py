"""``wsweep delete``: see :mod:`wsweep.manage`."""

from __future__ import annotations

import argparse

from wsweep import manage


def add_parser(sub: argparse._SubParsersAction) -> None:
    manage.add_parser(sub, "delete")
