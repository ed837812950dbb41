"""Job configs as users write them: YAML mappings with named reward parameters.

A job config is a mapping with these keys, all optional::

    world:    {size: 15, food: 10, ...}          # wcore.job.World fields
    training: {q_steps: 300000, ...}             # wcore.job.Training fields
    fitness:  {c_f: 1, c_p: 1}                   # wcore.job.Fitness fields
    seed: 0
    rewards:  {r1: 0.7, r2: 0, r3: 0.1, r4: 0, r5: 0.5, r6: 0}
    agents:                                      # default: the paper's three
      - {name: food, senses: [i, f], rewards: {picked_up_food: r1}, else: r2}

``rewards`` names the reward parameters; an agent's reward (or ``else``) is a
number or the name of one of them.  Leaving ``agents`` out gives the paper's
food, nest and predator agents on ``r1 .. r6`` (SPEC 2), and the default
parameters are the paper's best forager (0.7, 0, 0.1, 0, 0.5, 0).

Overrides ``KEY=VALUE`` (``world.size=10``, ``rewards.r1=0.5``) set one value
by its dotted path; the value is read as YAML (``true``, ``0.5``, ``null``).
"""

from __future__ import annotations

import copy
from typing import Any

import yaml

from wcore.job import PAPER_REWARD_NAMES, Agent, Job, JobError, _as_mapping

#: The paper's best forager (paper 4.2), the default reward parameters.
DEFAULT_REWARDS: dict[str, float] = dict(zip(PAPER_REWARD_NAMES, (0.7, 0.0, 0.1, 0.0, 0.5, 0.0)))

#: The paper's three agents, rewards named by parameter (SPEC 2, GA column).
PAPER_AGENTS: list[dict[str, Any]] = [
    {"name": "food", "senses": ["i", "f"], "rewards": {"picked_up_food": "r1"}, "else": "r2"},
    {"name": "nest", "senses": ["n"], "rewards": {"arrived_at_nest": "r3"}, "else": "r4"},
    {"name": "predator", "senses": ["p"], "rewards": {"shook_off_predator": "r5"}, "else": "r6"},
]

JOB_KEYS = {"world", "training", "fitness", "seed", "rewards", "agents"}


def load_yaml(text: str, source: str = "config") -> Any:
    """Parse YAML safely; syntax errors become a JobError naming the source and line."""
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise JobError(source, f"is not valid YAML: {exc}") from None


def apply_overrides(data: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """Return a copy of ``data`` with each ``KEY=VALUE`` override set at its dotted path."""
    data = copy.deepcopy(data)
    for item in overrides:
        key, sep, raw = item.partition("=")
        if not sep or not key:
            raise JobError("--set", f"expects KEY=VALUE, got {item!r}")
        value = load_yaml(raw, f"--set {key}")
        *parents, leaf = key.split(".")
        node = data
        for k, part in enumerate(parents):
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise JobError(".".join(parents[: k + 1]), f"is not a mapping, cannot set {key!r}")
            node = child
        node[leaf] = value
    return data


def job_from_config(data: Any, *, allowed_extra: set[str] = frozenset()) -> Job:
    """Build a validated Job from a job-config mapping (see the module docstring).

    ``allowed_extra`` names top-level keys that a caller (a sweep config) handles
    itself; they are ignored here rather than rejected as unknown.
    """
    if data is None:
        data = {}
    d = _as_mapping(data, "", JOB_KEYS | set(allowed_extra))
    params = dict(DEFAULT_REWARDS)
    params.update(_as_mapping(d.get("rewards", {}), "rewards", None))
    agents_data = d.get("agents", PAPER_AGENTS)
    if not isinstance(agents_data, list):
        raise JobError("agents", f"must be a list of agents, got {agents_data!r}")
    agents = []
    for k, a in enumerate(agents_data):
        path = f"agents[{k}]"
        a = dict(_as_mapping(a, path, {"name", "senses", "rewards", "else"}))
        rewards = _as_mapping(a.get("rewards", {}), f"{path}.rewards", None)
        a["rewards"] = {e: _param(params, v, f"{path}.rewards.{e}") for e, v in rewards.items()}
        a["else"] = _param(params, a.get("else", 0.0), f"{path}.else")
        agents.append(Agent.from_dict(a, path))
    job = {key: d[key] for key in ("world", "training", "fitness", "seed") if key in d}
    job["agents"] = [a.to_dict() for a in agents]
    return Job.from_dict(job)


def _param(params: dict[str, Any], value: Any, path: str) -> Any:
    """A reward value: a number as it stands, or the value of the named parameter."""
    if isinstance(value, str):
        if value not in params:
            raise JobError(path, f"names unknown reward parameter {value!r} (known: {', '.join(sorted(params))})")
        return params[value]
    return value
