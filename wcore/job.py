"""A job and its result: the plain typed values one training run takes and gives.

A :class:`Job` is everything one training-and-test run of a W-collection needs
(SPEC sections 1-3): the world, the agents with concrete rewards, the training
budget, the fitness weights and the seed.  A :class:`Result` is everything the
run reports.  Both are frozen dataclasses made of numbers, strings and tuples,
so they compare by value, hash, and round-trip through JSON exactly
(``Job.from_dict(json.loads(json.dumps(job.to_dict()))) == job``).  The service
sends these same values over the wire.

Constructing a value validates it; a bad value raises :class:`JobError`, whose
message names the field (``world.radius``) and the value.
"""

from __future__ import annotations

import base64
import binascii
import dataclasses
import math
import zlib
from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: The robot's senses, in the order of the full state ``x = (i, n, f, p)``,
#: with the number of values each takes (SPEC 1, "Directions and senses").
SENSES: dict[str, int] = {"i": 2, "n": 10, "f": 10, "p": 10}

#: Size of the full state space: 2 x 10 x 10 x 10.
N_FULL_STATES = 2000

#: Actions 0..7 move N, NE, E, SE, S, SW, W, NW; 8 stays still.
N_ACTIONS = 9

#: The events a reward may name, in a fixed order (their bit in the kernel's mask).
EVENTS: tuple[str, ...] = (
    "picked_up_food",
    "delivered_food",
    "arrived_at_nest",
    "shook_off_predator",
    "encountered_predator",
)

#: The action-selection methods a job may name.  W-learning is the paper's;
#: the others of Humphrys' thesis plug in here (see ``wcore.selection``).
METHODS: tuple[str, ...] = ("w-learning",)

#: Largest seed accepted: seeds are stored as SQLite integers (signed 64-bit).
MAX_SEED = 2**63 - 1


class JobError(ValueError):
    """A job, config or result value is malformed; the message names the field."""

    def __init__(self, path: str, message: str):
        self.path = path
        super().__init__(f"{path}: {message}" if path else message)


def _check_int(path: str, value: Any, lo: int | None = None, hi: int | None = None) -> None:
    if isinstance(value, bool) or not isinstance(value, int):
        raise JobError(path, f"must be an integer, got {value!r}")
    if lo is not None and value < lo:
        raise JobError(path, f"must be >= {lo}, got {value!r}")
    if hi is not None and value > hi:
        raise JobError(path, f"must be <= {hi}, got {value!r}")


def _check_number(path: str, value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise JobError(path, f"must be a number, got {value!r}")
    if not math.isfinite(value):
        raise JobError(path, f"must be finite, got {value!r}")


@dataclass(frozen=True)
class World:
    """The Ant World (SPEC 1): a toroidal grid with a nest, food and predators."""

    size: int = 15
    """Side of the torus."""
    food: int = 10
    """Pieces of food (the paper's NOFOOD)."""
    predators: int = 1
    """Randomly moving predators (NOPREDATORS)."""
    radius: int = 3
    """Food and predators are visible within this Chebyshev distance."""
    nest_radius: int | None = None
    """None: the nest is always visible; N: visible within Chebyshev distance N."""
    food_regrows: bool = True
    """A picked piece is replaced at once by one at a random free cell."""
    run_steps: int | None = None
    """None: one continuous run; N: the world restarts every N steps (STEPSPERRUN)."""

    def __post_init__(self) -> None:
        _check_int("world.size", self.size, 2, 255)
        # Food may not cover the nest nor the robot's cell: at least two cells stay free.
        _check_int("world.food", self.food, 0, self.size * self.size - 2)
        _check_int("world.predators", self.predators, 0, 64)
        _check_int("world.radius", self.radius, 0, self.size // 2)
        if self.nest_radius is not None:
            _check_int("world.nest_radius", self.nest_radius, 0, self.size // 2)
        if not isinstance(self.food_regrows, bool):
            raise JobError("world.food_regrows", f"must be true or false, got {self.food_regrows!r}")
        if self.run_steps is not None:
            _check_int("world.run_steps", self.run_steps, 1)

    @property
    def nest(self) -> tuple[int, int]:
        return (self.size // 2, self.size // 2)


@dataclass(frozen=True)
class Agent:
    """A selfish Q-learner (SPEC 2): its senses and its reward function.

    The reward is the sum of ``rewards[e]`` over the events ``e`` it names that
    fired this step, or ``else_reward`` when none of them fired.
    """

    name: str
    """Shown in tables and owner maps."""
    senses: tuple[str, ...]
    """A projection of the full state, e.g. ``("i", "f")``; the order sets the index."""
    rewards: tuple[tuple[str, float], ...]
    """(event, reward) pairs, events from :data:`EVENTS`."""
    else_reward: float = 0.0
    """The reward when none of its events fired."""

    def validate(self, path: str) -> None:
        if not isinstance(self.name, str) or not self.name.strip():
            raise JobError(f"{path}.name", f"must be a non-empty string, got {self.name!r}")
        if not isinstance(self.senses, tuple) or not self.senses:
            raise JobError(f"{path}.senses", f"must be a non-empty list of {list(SENSES)}, got {self.senses!r}")
        for s in self.senses:
            if s not in SENSES:
                raise JobError(f"{path}.senses", f"unknown sense {s!r} (known: {', '.join(SENSES)})")
        if len(set(self.senses)) != len(self.senses):
            raise JobError(f"{path}.senses", f"names a sense twice: {list(self.senses)}")
        seen = set()
        for event, reward in self.rewards:
            if event not in EVENTS:
                raise JobError(f"{path}.rewards", f"unknown event {event!r} (known: {', '.join(EVENTS)})")
            if event in seen:
                raise JobError(f"{path}.rewards", f"names event {event!r} twice")
            seen.add(event)
            _check_number(f"{path}.rewards.{event}", reward)
        _check_number(f"{path}.else", self.else_reward)

    @property
    def n_states(self) -> int:
        """Size of this agent's own state space (product of its senses' sizes)."""
        return math.prod(SENSES[s] for s in self.senses)

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "senses": list(self.senses),
            "rewards": dict(self.rewards),
            "else": self.else_reward,
        }

    @classmethod
    def from_dict(cls, data: Any, path: str = "agent") -> Agent:
        d = _as_mapping(data, path, {"name", "senses", "rewards", "else"}, required={"name", "senses"})
        senses = d["senses"]
        if not isinstance(senses, (list, tuple)):
            raise JobError(f"{path}.senses", f"must be a list of {list(SENSES)}, got {senses!r}")
        rewards = _as_mapping(d.get("rewards", {}), f"{path}.rewards", None)
        agent = cls(
            name=d["name"],
            senses=tuple(senses),
            rewards=tuple((str(k), v) for k, v in rewards.items()),
            else_reward=d.get("else", 0.0),
        )
        agent.validate(path)  # here, to name the path; Job.__post_init__ checks again under agents[k]
        return agent


@dataclass(frozen=True)
class Training:
    """The learning and test budget (SPEC 3)."""

    gamma: float = 0.9
    """Discount factor, 0 <= gamma < 1."""
    q_steps: int = 300_000
    """Q-learning phase: random actions, every agent learns Q."""
    w_steps: int = 300_000
    """W-learning phase: the leader's action, Q and W learnt."""
    test_steps: int = 100_000
    """Test phase in continuous mode (ignored when world.run_steps is set)."""
    test_runs: int = 10
    """Test phase in runs mode: this many whole runs of world.run_steps."""
    method: str = "w-learning"
    """Action-selection method, one of :data:`METHODS`."""

    def __post_init__(self) -> None:
        _check_number("training.gamma", self.gamma)
        if not 0 <= self.gamma < 1:
            raise JobError("training.gamma", f"must be in [0, 1), got {self.gamma!r}")
        _check_int("training.q_steps", self.q_steps, 0, 10**10)
        _check_int("training.w_steps", self.w_steps, 0, 10**10)
        _check_int("training.test_steps", self.test_steps, 1, 10**10)
        _check_int("training.test_runs", self.test_runs, 1, 10**8)
        if self.method not in METHODS:
            raise JobError("training.method", f"unknown method {self.method!r} (known: {', '.join(METHODS)})")


@dataclass(frozen=True)
class Fitness:
    """GA fitness weights: fitness = c_f * F - c_p * P (SPEC 3)."""

    c_f: float = 1.0
    c_p: float = 1.0

    def __post_init__(self) -> None:
        _check_number("fitness.c_f", self.c_f)
        _check_number("fitness.c_p", self.c_p)


@dataclass(frozen=True)
class Job:
    """One training-and-test run of one W-collection in one world, from one seed."""

    agents: tuple[Agent, ...]
    world: World = field(default_factory=World)
    training: Training = field(default_factory=Training)
    fitness: Fitness = field(default_factory=Fitness)
    seed: int = 0

    def __post_init__(self) -> None:
        if not isinstance(self.agents, tuple) or not self.agents:
            raise JobError("agents", "a collection needs at least one agent")
        if len(self.agents) > 64:
            raise JobError("agents", f"at most 64 agents, got {len(self.agents)}")
        for k, agent in enumerate(self.agents):
            agent.validate(f"agents[{k}]")
        _check_int("seed", self.seed, 0, MAX_SEED)

    @property
    def test_steps(self) -> int:
        """Length of the test phase: test_steps, or test_runs whole runs."""
        if self.world.run_steps is None:
            return self.training.test_steps
        return self.training.test_runs * self.world.run_steps

    def to_dict(self) -> dict[str, Any]:
        return {
            "world": dataclasses.asdict(self.world),
            "agents": [a.to_dict() for a in self.agents],
            "training": dataclasses.asdict(self.training),
            "fitness": dataclasses.asdict(self.fitness),
            "seed": self.seed,
        }

    @classmethod
    def from_dict(cls, data: Any) -> Job:
        d = _as_mapping(data, "job", {"world", "agents", "training", "fitness", "seed"}, required={"agents"})
        agents = d["agents"]
        if not isinstance(agents, (list, tuple)):
            raise JobError("agents", f"must be a list of agents, got {agents!r}")
        return cls(
            world=_from_fields(World, d.get("world", {}), "world"),
            agents=tuple(Agent.from_dict(a, f"agents[{k}]") for k, a in enumerate(agents)),
            training=_from_fields(Training, d.get("training", {}), "training"),
            fitness=_from_fields(Fitness, d.get("fitness", {}), "fitness"),
            seed=d.get("seed", 0),
        )


@dataclass(frozen=True)
class Result:
    """What one job reports (SPEC 3).

    Tables are per agent, in the job's agent order.  ``owners`` covers the 2000
    full states ``x = (i, n, f, p)`` at index ``i*1000 + n*100 + f*10 + p``: the
    owning agent's index, or -1 where ``n == 9`` (not part of the ownership).
    ``visits`` counts how often each full state was sensed during training.
    """

    F: float
    """Food delivered per 100 test steps (runs mode: per run)."""
    P: float
    """Predator encounters per 100 test steps (runs mode: per run)."""
    fitness: float
    """c_f * F - c_p * P."""
    delivered: int
    """Food delivered in the test phase."""
    encounters: int
    """Predator encounters in the test phase."""
    ownership: tuple[float, ...]
    """Each agent's share of the owned states, in percent; sums to 100."""
    owners: tuple[int, ...]
    """Owner of each full state (2000 entries), -1 where n == 9."""
    visits: tuple[int, ...]
    """Times each full state was sensed during the Q and W phases (2000 entries)."""
    W: tuple[tuple[float, ...], ...]
    """Each agent's W table, indexed by its own state."""
    Q: tuple[tuple[tuple[float, ...], ...], ...]
    """Each agent's Q table, [state][action]."""
    seconds: float
    """Wall time of the computation."""
    steps_per_second: float
    """World steps (all phases) per second of wall time."""
    code_version: str
    """Version of wcore that computed it."""
    engine: str
    """Which implementation ran the loop: "kernel" or "reference"."""

    def science(self) -> dict[str, Any]:
        """Everything but timing and engine: what must be bit-identical across engines."""
        d = self.to_dict()
        for key in ("seconds", "steps_per_second", "engine"):
            del d[key]
        return d

    def to_dict(self) -> dict[str, Any]:
        # Built by hand: dataclasses.asdict deep-copies every float and costs ~8 ms on a result.
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        d["ownership"] = list(self.ownership)
        d["owners"] = list(self.owners)
        d["visits"] = list(self.visits)
        d["W"] = [list(w) for w in self.W]
        d["Q"] = [[list(row) for row in q] for q in self.Q]
        return d

    # -- the compact form, for the wire and the store ------------------------------------
    #
    # The same values with the tables packed as base64 of little-endian arrays
    # (owners int8 and visits int64, both deflated; W and Q float64, Q row-major):
    # exact, small, and far cheaper to encode, decode and check than lists of numbers.

    def to_wire(self) -> dict[str, Any]:
        d = {name: getattr(self, name) for name in _WIRE_SCALARS}
        d["ownership"] = list(self.ownership)
        d["owners"] = _pack(self.owners, "<i1", deflate=True)
        d["visits"] = _pack(self.visits, "<i8", deflate=True)
        d["W"] = [_pack(w, "<f8") for w in self.W]
        d["Q"] = [_pack(q, "<f8") for q in self.Q]
        return d

    @classmethod
    def from_wire(cls, data: Any) -> Result:
        arrays = cls.check_wire(data)
        d = dict(data)
        d["owners"] = arrays["owners"].tolist()
        d["visits"] = arrays["visits"].tolist()
        d["W"] = [w.tolist() for w in arrays["W"]]
        d["Q"] = [q.reshape(-1, N_ACTIONS).tolist() for q in arrays["Q"]]
        return cls.from_dict(d)

    @staticmethod
    def check_wire(data: Any, job: Job | None = None) -> dict[str, Any]:
        """Validate a result in the compact form without building it; returns its decoded tables.

        Every number must be finite and of the right kind; with ``job``, the
        tables must fit it (one per agent, each of its agent's states x 9
        actions, owners naming its agents).  Raises JobError naming the field.
        """
        names = {*_WIRE_SCALARS, "ownership", "owners", "visits", "W", "Q"}
        d = _as_mapping(data, "result", names, required=names)
        for name in ("F", "P", "fitness", "seconds", "steps_per_second"):
            _check_number(f"result.{name}", d[name])
        for name in ("delivered", "encounters"):
            _check_int(f"result.{name}", d[name], 0)
        for name in ("code_version", "engine"):
            if not isinstance(d[name], str) or not d[name] or len(d[name]) > 128:
                raise JobError(f"result.{name}", f"must be a non-empty string, got {d[name]!r:.80}")
        ownership = _floats("result.ownership", d["ownership"])
        n = len(job.agents) if job is not None else len(ownership)
        if not 1 <= n <= 64:
            raise JobError("result.ownership", f"must hold one share per agent (1 to 64), got {len(ownership)}")
        for name in ("ownership", "W", "Q"):
            if len(_list(f"result.{name}", d[name])) != n:
                raise JobError(f"result.{name}", f"has {len(d[name])} tables for a job of {n} agents")
        owners = _unpack(d["owners"], "<i1", "result.owners", N_FULL_STATES, deflate=True)
        visits = _unpack(d["visits"], "<i8", "result.visits", N_FULL_STATES, deflate=True)
        if owners.min() < -1 or owners.max() >= n:
            raise JobError("result.owners", f"names an agent outside -1 .. {n - 1}")
        if visits.min() < 0:
            raise JobError("result.visits", "holds a negative count")
        W, Q = [], []
        for i in range(n):
            w = _unpack(d["W"][i], "<f8", f"result.W[{i}]")
            q = _unpack(d["Q"][i], "<f8", f"result.Q[{i}]")
            states = job.agents[i].n_states if job is not None else w.size
            if w.size != states or w.size == 0:
                name = job.agents[i].name if job is not None else str(i)
                raise JobError(f"result.W[{i}]", f"has {w.size} values; agent {name!r} has {states} states")
            if q.size != N_ACTIONS * states:
                raise JobError(f"result.Q[{i}]", f"must be {states} states x {N_ACTIONS} actions")
            for path, table in ((f"result.W[{i}]", w), (f"result.Q[{i}]", q)):
                if not np.isfinite(table).all():
                    raise JobError(path, "must hold finite numbers only")
            W.append(w)
            Q.append(q)
        return {"owners": owners, "visits": visits, "W": W, "Q": Q}

    @classmethod
    def from_dict(cls, data: Any) -> Result:
        """A result from plain values; every number must be a finite number of the right kind.

        Nothing is coerced: a string, a bool, a NaN or an infinity anywhere is a
        JobError naming its place (``result.W[1][3]``).
        """
        names = {f.name for f in dataclasses.fields(cls)}
        d = _as_mapping(data, "result", names, required=names)
        for name in ("code_version", "engine"):
            if not isinstance(d[name], str) or not d[name] or len(d[name]) > 128:
                raise JobError(f"result.{name}", f"must be a non-empty string, got {d[name]!r:.80}")
        return cls(
            F=_float("result.F", d["F"]),
            P=_float("result.P", d["P"]),
            fitness=_float("result.fitness", d["fitness"]),
            delivered=_int("result.delivered", d["delivered"]),
            encounters=_int("result.encounters", d["encounters"]),
            ownership=_floats("result.ownership", d["ownership"]),
            owners=_ints("result.owners", d["owners"], -1),
            visits=_ints("result.visits", d["visits"]),
            W=tuple(_floats(f"result.W[{i}]", w) for i, w in enumerate(_list("result.W", d["W"]))),
            Q=tuple(
                tuple(_floats(f"result.Q[{i}][{s}]", row) for s, row in enumerate(_list(f"result.Q[{i}]", q)))
                for i, q in enumerate(_list("result.Q", d["Q"]))
            ),
            seconds=_float("result.seconds", d["seconds"]),
            steps_per_second=_float("result.steps_per_second", d["steps_per_second"]),
            code_version=d["code_version"],
            engine=d["engine"],
        )


_WIRE_SCALARS = ("F", "P", "fitness", "delivered", "encounters", "seconds", "steps_per_second",
                 "code_version", "engine")


def _pack(values: Any, dtype: str, deflate: bool = False) -> str:
    raw = np.asarray(values, dtype=dtype).tobytes()
    return base64.b64encode(zlib.compress(raw, 1) if deflate else raw).decode("ascii")


def _unpack(text: Any, dtype: str, path: str, length: int | None = None, deflate: bool = False) -> np.ndarray:
    """A packed table back as an array; JobError naming ``path`` if it is not one.

    A deflated table must have a known ``length``: it is never inflated past it.
    """
    if not isinstance(text, str):
        raise JobError(path, f"must be a base64 string, got {type(text).__name__}")
    try:
        raw = base64.b64decode(text, validate=True)
    except (binascii.Error, ValueError):
        raise JobError(path, "is not valid base64") from None
    itemsize = np.dtype(dtype).itemsize
    if deflate:
        inflater = zlib.decompressobj()
        try:
            raw = inflater.decompress(raw, length * itemsize + 1)
        except zlib.error:
            raise JobError(path, "is not valid deflate data") from None
        if not inflater.eof or inflater.unconsumed_tail:
            raise JobError(path, f"inflates to more than {length} entries, or is cut short")
    if len(raw) % itemsize:
        raise JobError(path, f"holds {len(raw)} bytes, not a whole number of {itemsize}-byte values")
    if length is not None and len(raw) != length * itemsize:
        raise JobError(path, f"has {len(raw) // itemsize} entries, not {length}")
    return np.frombuffer(raw, dtype=dtype)


def _as_mapping(data: Any, path: str, allowed: set[str] | None, required: set[str] = frozenset()) -> dict:
    """Check that ``data`` is a mapping with only ``allowed`` keys and every ``required`` one."""
    if not isinstance(data, dict):
        raise JobError(path, f"must be a mapping, got {data!r}")
    for key in data:
        if not isinstance(key, str):
            raise JobError(path, f"keys must be strings, got {key!r}")
        if allowed is not None and key not in allowed:
            raise JobError(f"{path}.{key}" if path else key, f"unknown key (known: {', '.join(sorted(allowed))})")
    for key in required:
        if key not in data:
            raise JobError(f"{path}.{key}" if path else key, "is required")
    return data


def _list(path: str, value: Any) -> list:
    if not isinstance(value, (list, tuple)):
        raise JobError(path, f"must be a list, got {value!r:.80}")
    return value


def _float(path: str, value: Any) -> float:
    _check_number(path, value)
    return float(value)


def _int(path: str, value: Any, lo: int = 0) -> int:
    _check_int(path, value, lo)
    return value


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _floats(path: str, values: Any) -> tuple[float, ...]:
    values = _list(path, values)
    if not all(map(_is_number, values)):
        k = next(k for k, v in enumerate(values) if not _is_number(v))
        _check_number(f"{path}[{k}]", values[k])
    return tuple(float(v) for v in values)


def _ints(path: str, values: Any, lo: int = 0) -> tuple[int, ...]:
    values = _list(path, values)
    if not all(isinstance(v, int) and not isinstance(v, bool) and v >= lo for v in values):
        k = next(k for k, v in enumerate(values) if not (isinstance(v, int) and not isinstance(v, bool) and v >= lo))
        _check_int(f"{path}[{k}]", values[k], lo)
    return tuple(int(v) for v in values)


def _from_fields(cls: type, data: Any, path: str) -> Any:
    """Build a flat dataclass from a mapping, rejecting unknown keys."""
    allowed = {f.name for f in dataclasses.fields(cls)}
    return cls(**_as_mapping(data, path, allowed))


#: The paper's six GA rewards in order: food (r1, else r2), nest (r3, else r4),
#: predator (r5, else r6).  The systematic search uses r2 = r4 = r6 = 0.
PAPER_REWARD_NAMES: tuple[str, ...] = ("r1", "r2", "r3", "r4", "r5", "r6")


def paper_collection(r: tuple[float, ...] | list[float]) -> tuple[Agent, ...]:
    """The paper's three agents A_f, A_n, A_p (paper 4.2, 4.3.1) for rewards r1..r6."""
    if len(r) != 6:
        raise JobError("rewards", f"needs the six values r1..r6, got {len(r)}: {list(r)!r}")
    return (
        Agent("food", ("i", "f"), (("picked_up_food", r[0]),), r[1]),
        Agent("nest", ("n",), (("arrived_at_nest", r[2]),), r[3]),
        Agent("predator", ("p",), (("shook_off_predator", r[4]),), r[5]),
    )
