"""Action-selection methods: how a collection of Q-learners decides what the robot does.

A method (``Training.method``) is a name and its engines: functions taking a
:class:`wcore.job.Job` and returning the raw :class:`wcore.wlearning.Outcome`
of training and testing it.  Every method offers a readable ``"reference"``
engine and may offer a fast ``"kernel"`` that must agree with it bit for bit.

Humphrys' other schemes (W=Q, negotiated W-learning, collective Q-sum,
minimize-the-worst-unhappiness, monolithic Q) plug in here as further entries
of :data:`METHODS`, each with its own module; ``wcore.job.METHODS`` lists the
names a job may ask for.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

from wcore import kernel, wlearning
from wcore.job import Job
from wcore.validate import JobError
from wcore.wlearning import Outcome

Engine = Callable[[Job], Outcome]


@dataclass(frozen=True)
class Method:
    """An action-selection method and the engines that run it."""

    name: str
    engines: Mapping[str, Engine]


#: The methods by name; W-learning is the paper's (section 3).
METHODS: dict[str, Method] = {
    "w-learning": Method("w-learning", {"kernel": kernel.run, "reference": wlearning.run}),
}


def engine_for(method: str, engine: str) -> Engine:
    """The engine ``engine`` of the method ``method``; unknown names raise JobError."""
    if method not in METHODS:
        raise JobError("training.method", f"unknown method {method!r} (known: {', '.join(METHODS)})")
    engines = METHODS[method].engines
    if engine not in engines:
        raise JobError("engine", f"unknown engine {engine!r} (known: {', '.join(engines)})")
    return engines[engine]
