"""Scenarios: what the rail does, what the driver asks for, and how an episode starts.

A :class:`Scenario` bundles a :class:`~railgym.physics.rail.RailSchedule` (by time or by position), the
driver's traction demand (a piecewise-linear notch profile, as a fraction of the drive's torque limit),
the episode duration, the initial speed, the vehicle mode and domain-randomisation factors (wheel load,
sensor noise).

Named scenarios (``list_scenarios()``):

| name | rail | demand | start |
|---|---|---|---|
| paper | the paper's mu_0 schedule, dry/wet/low/very low, 10 s each (35 s) | full notch | 15 m/s, constant |
| dry, wet, low, very_low | one condition, 20 s | full notch | 10 m/s, dynamic vehicle |
| dry_to_very_low | dry, very low from t = 5 s (15 s) | full notch | 10 m/s, dynamic |
| leaves | dry rail, a 60 m very-low patch from 150 m (25 s) | full notch | 10 m/s, dynamic |
| oil | wet rail, a 30 m low patch from 100 m, 2 m ramps (20 s) | full notch | 8 m/s, dynamic |
| random | 3-6 seeded random segments, random demand, speed, load, noise (30 s) | random | random |
| random:N | the random scenario drawn with seed N (0 <= N < 100000 is reserved for evaluation) | | |

``random`` draws its scenario seed from the env's generator in ``[100000, 2**31)``, so the held-out
scenarios ``random:0`` ... ``random:99999`` are never seen in training.

User scenarios come from a Python :class:`Scenario`, a dict, or a YAML/JSON file (``load_scenario``; the
full schema with units, bounds and defaults is in docs/scenarios.md, and ``EXAMPLE_FILE`` is a commented
example)::

    name: my_line
    duration: 30            # s
    initial_speed: 12       # m/s
    vehicle_mode: dynamic   # or constant (optional: the preset's)
    demand: [[0, 0.5], [2, 1.0]]   # (time [s], fraction of the torque limit), linear in between
    rail:
      axis: time            # or position
      transition: 0.5       # s or m (linear blend at each change)
      segments:
        - {start: 0, condition: dry}
        - {start: 10, condition: {mu_0: 0.1, k_a: 1.0, k_s: 0.4, d: 0.2, b: 0.4}}

Every scenario is bounded when it is built (``MAX_DURATION``, ``MAX_SEGMENTS``, ...: the constants below),
so a file, a dict and a ``Scenario`` are checked at load time, never first at an env's reset. Files are
read by :func:`railgym.io.read_document` within ``MAX_FILE_BYTES``, ``MAX_FILE_DEPTH`` and
``MAX_FILE_NODES`` (counted after YAML alias expansion). Numbers are never read from strings or bools;
numpy scalars count as numbers. Every error is a ``ValueError`` naming the file (or ``scenario``) and the
field.
"""

from __future__ import annotations

import difflib
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from railgym._validation import check_choice, check_range, is_finite_real, label, short_path, short_repr
from railgym.io import read_document
from railgym.physics.contact import CONDITIONS, PolachCondition
from railgym.physics.rail import RailSchedule, Segment

HELD_OUT_SEEDS = 100_000  # random:N with N < HELD_OUT_SEEDS is reserved for evaluation
MAX_SEED = 2**63 - 1
VEHICLE_MODES = (None, "constant", "dynamic")

# Bounds every scenario satisfies (checked when a Scenario is built, so also when a file is loaded).
MAX_SEGMENTS = 16  # rail segments per scenario (the env's compiled rail table holds this many)
MAX_DURATION = 600.0  # [s] episode length
MAX_POSITION = 100_000.0  # [m] |start| of a segment on the position axis
MAX_SPEED = 40.0  # [m/s] initial speed
MAX_DEMAND_POINTS = 64  # (time, fraction) points of the demand profile
MAX_NAME_CHARS = 100
MAX_DESCRIPTION_CHARS = 1000
# Limits of a scenario file (railgym.io.read_document): a valid scenario is a few kB, 6 levels deep.
MAX_FILE_BYTES = 64 * 1024
MAX_FILE_DEPTH = 12
MAX_FILE_NODES = 2_000
SCENARIO_SUFFIXES = (".yaml", ".yml", ".json")
#: A documented example scenario file shipped with the package.
EXAMPLE_FILE = Path(__file__).resolve().parent / "data" / "scenarios" / "example_line.yaml"


def _text_field(owner: str, name: str, value, max_chars: int) -> str:
    if not isinstance(value, str):
        raise ValueError(f"{label(owner, name)} must be a string, got {short_repr(value)} ({type(value).__name__})")
    if len(value) > max_chars:
        raise ValueError(f"{label(owner, name)} must have at most {max_chars} characters, got {len(value)}")
    return str(value)


def _demand_points(owner: str, demand) -> tuple[tuple[float, float], ...]:
    if isinstance(demand, np.ndarray):
        demand = demand.tolist()
    if not isinstance(demand, (list, tuple)):
        raise ValueError(f"{label(owner, 'demand')} must be a list of (time [s], fraction) pairs, got "
                         f"{short_repr(demand)} ({type(demand).__name__})")
    if not 1 <= len(demand) <= MAX_DEMAND_POINTS:
        raise ValueError(f"{label(owner, 'demand')} must hold 1 to {MAX_DEMAND_POINTS} (time, fraction) points, "
                         f"got {len(demand)}")
    out = []
    for i, p in enumerate(demand):
        if isinstance(p, np.ndarray):
            p = p.tolist()
        if not isinstance(p, (list, tuple)) or len(p) != 2:
            raise ValueError(f"{label(owner, f'demand[{i}]')} must be a (time [s], fraction) pair, got "
                             f"{short_repr(p)}")
        check_range(owner, f"demand[{i}] time", p[0], 0.0, MAX_DURATION)
        check_range(owner, f"demand[{i}] fraction", p[1], 0.0, 1.0)
        out.append((float(p[0]), float(p[1])))
    times = [t for t, _ in out]
    if any(b <= a for a, b in zip(times, times[1:], strict=False)):
        raise ValueError(f"{label(owner, 'demand')} times must be strictly increasing, got {short_repr(times)}")
    return tuple(out)


@dataclass(frozen=True)
class Scenario:
    """One episode's conditions. ``demand``: ((time [s], fraction of the torque limit in [0, 1]), ...).

    Bounds (``ValueError`` naming the field otherwise): ``duration`` in (0, MAX_DURATION] s,
    ``initial_speed`` in [0, MAX_SPEED] m/s, at most MAX_SEGMENTS rail segments starting within
    MAX_DURATION s (time axis) or MAX_POSITION m (position axis), 1 to MAX_DEMAND_POINTS demand points with
    times in [0, MAX_DURATION], ``wheel_load_factor`` in [0.5, 1.5], ``sensor_noise_scale`` in [0, 10].
    Numbers may be Python or numpy integers or floats (stored as float); strings and bools are refused.
    """

    name: str
    schedule: RailSchedule
    demand: tuple[tuple[float, float], ...] = ((0.0, 1.0),)
    duration: float = 20.0
    initial_speed: float = 10.0
    vehicle_mode: str | None = None
    wheel_load_factor: float = 1.0
    sensor_noise_scale: float = 1.0
    description: str = ""
    seed: int | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        name = _text_field("Scenario", "name", self.name, MAX_NAME_CHARS)
        owner = f"Scenario {short_repr(name)}"
        if not isinstance(self.schedule, RailSchedule):
            raise ValueError(f"{owner}: schedule must be a RailSchedule, got {type(self.schedule).__name__}")
        segs = self.schedule.segments
        if len(segs) > MAX_SEGMENTS:
            raise ValueError(f"{owner}: schedule has {len(segs)} rail segments; at most {MAX_SEGMENTS} are "
                             f"supported")
        bound = MAX_DURATION if self.schedule.axis == "time" else MAX_POSITION
        for i, seg in enumerate(segs):
            check_range(owner, f"schedule segment {i} start", seg.start, -bound, bound)
        check_range(owner, "duration", self.duration, 0.0, MAX_DURATION, lo_open=True)
        check_range(owner, "initial_speed", self.initial_speed, 0.0, MAX_SPEED)
        mode = check_choice(owner, "vehicle_mode", self.vehicle_mode, VEHICLE_MODES)
        check_range(owner, "wheel_load_factor", self.wheel_load_factor, 0.5, 1.5)
        check_range(owner, "sensor_noise_scale", self.sensor_noise_scale, 0.0, 10.0)
        description = _text_field(owner, "description", self.description, MAX_DESCRIPTION_CHARS)
        if self.seed is not None and (not isinstance(self.seed, (int, np.integer)) or isinstance(self.seed, bool)
                                      or not 0 <= self.seed <= MAX_SEED):
            raise ValueError(f"{owner}: seed must be None or an integer in [0, 2**63), got {short_repr(self.seed)}")
        values = {"name": name, "demand": _demand_points(owner, self.demand), "vehicle_mode": mode,
                  "description": description, "seed": None if self.seed is None else int(self.seed)}
        for k in ("duration", "initial_speed", "wheel_load_factor", "sensor_noise_scale"):
            values[k] = float(getattr(self, k))
        for k, v in values.items():
            object.__setattr__(self, k, v)

    def demand_table(self) -> tuple[np.ndarray, np.ndarray]:
        t = np.array([p[0] for p in self.demand])
        f = np.array([p[1] for p in self.demand])
        return t, f

    def demand_at(self, t: float) -> float:
        times, fracs = self.demand_table()
        return float(np.interp(t, times, fracs))


# ----------------------------------------------------------------------------------------------------
# Named scenarios.
# ----------------------------------------------------------------------------------------------------


def _paper() -> Scenario:
    return Scenario("paper", RailSchedule.paper(), duration=35.0, initial_speed=15.0, vehicle_mode="constant",
                    description="the paper's mu_0 schedule at a constant 15 m/s, full notch")


def _single(name: str) -> Scenario:
    return Scenario(name, RailSchedule.constant(name), duration=20.0, initial_speed=10.0,
                    vehicle_mode="dynamic", description=f"{name} rail, full notch from 10 m/s")


def _dry_to_very_low() -> Scenario:
    sched = RailSchedule.from_segments([(0.0, "dry"), (5.0, "very_low")], axis="time")
    return Scenario("dry_to_very_low", sched, duration=15.0, initial_speed=10.0, vehicle_mode="dynamic",
                    description="dry rail, very low adhesion from t = 5 s")


def _leaves() -> Scenario:
    sched = RailSchedule.patch("dry", "very_low", start=150.0, length=60.0, axis="position")
    return Scenario("leaves", sched, duration=25.0, initial_speed=10.0, vehicle_mode="dynamic",
                    description="dry rail with a 60 m leaf patch (very low) from 150 m")


def _oil() -> Scenario:
    sched = RailSchedule.patch("wet", "low", start=100.0, length=30.0, transition=2.0, axis="position")
    return Scenario("oil", sched, duration=20.0, initial_speed=8.0, vehicle_mode="dynamic",
                    description="wet rail with a 30 m oil patch (low) from 100 m, 2 m ramps")


def random_scenario(seed: int) -> Scenario:
    """The random scenario drawn with ``seed`` (see the module doc for held-out seeds)."""
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, (bool, np.bool_)) or not 0 <= seed <= MAX_SEED:
        raise ValueError(f"random scenario seed must be an integer in [0, 2**63), got {short_repr(seed)}")
    rng = np.random.default_rng(int(seed))
    n_seg = int(rng.integers(3, 7))
    duration = 30.0
    cuts = np.sort(rng.uniform(2.0, duration - 2.0, n_seg - 1))
    while np.any(np.diff(cuts) < 1.5):  # keep every segment at least 1.5 s long
        cuts = np.sort(rng.uniform(2.0, duration - 2.0, n_seg - 1))
    starts = np.concatenate([[0.0], cuts])
    names = list(CONDITIONS)
    segments = []
    for s in starts:
        if rng.random() < 0.6:
            cond = CONDITIONS[names[int(rng.integers(len(names)))]]
        else:  # an intermediate rail: mu_0 log-uniform between very low and dry
            mu0 = float(np.exp(rng.uniform(np.log(0.03), np.log(0.55))))
            cond = PolachCondition(mu_0=mu0, k_a=1.0, k_s=float(rng.uniform(0.3, 0.5)),
                                   d=float(rng.uniform(0.1, 0.6)), b=float(rng.uniform(0.2, 0.6)))
        segments.append(Segment(float(s), cond))
    transition = float(rng.choice([0.0, 0.0, rng.uniform(0.1, 1.0)]))
    schedule = RailSchedule(tuple(segments), axis="time", transition=min(transition, 1.4))
    n_d = int(rng.integers(1, 4))
    d_times = np.concatenate([[0.0], np.sort(rng.uniform(1.0, duration - 1.0, n_d - 1))])
    d_levels = rng.uniform(0.4, 1.0, n_d)
    demand = tuple((float(t), float(f)) for t, f in zip(d_times, d_levels, strict=True))
    return Scenario(
        f"random:{int(seed)}", schedule, demand=demand, duration=duration,
        initial_speed=float(rng.uniform(3.0, 22.0)), vehicle_mode="dynamic",
        wheel_load_factor=float(rng.uniform(0.9, 1.1)), sensor_noise_scale=float(rng.uniform(0.5, 2.0)),
        description="seeded random piecewise rail, demand, speed, load and noise", seed=int(seed),
    )


_NAMED = {
    "paper": _paper,
    "dry": lambda: _single("dry"),
    "wet": lambda: _single("wet"),
    "low": lambda: _single("low"),
    "very_low": lambda: _single("very_low"),
    "dry_to_very_low": _dry_to_very_low,
    "leaves": _leaves,
    "oil": _oil,
}


def list_scenarios() -> dict[str, str]:
    """Names of the built-in scenarios with a one-line description each."""
    out = {name: make().description for name, make in _NAMED.items()}
    out["random"] = "a new seeded random scenario at every reset (training); random:N for a fixed one"
    return out


def draw_training_scenario(rng: np.random.Generator) -> Scenario:
    """One scenario of the training stream: ``random:N`` with N drawn from ``rng`` in [HELD_OUT_SEEDS, 2**31)."""
    return random_scenario(int(rng.integers(HELD_OUT_SEEDS, 2**31 - 1)))


class ScenarioSource:
    """Where an env's scenarios come from: one fixed scenario, or ``random`` (a new one per reset).

    The spec is checked (and a file loaded) here, at construction, not at the first reset.
    """

    def __init__(self, spec):
        self.random = isinstance(spec, str) and spec == "random"
        self.fixed: Scenario | None = None if self.random else get_scenario(spec)

    def draw(self, rng: np.random.Generator) -> Scenario:
        if self.fixed is not None:
            return self.fixed
        return draw_training_scenario(rng)

    @property
    def name(self) -> str:
        return "random" if self.random else self.fixed.name


def _spec_error(spec) -> ValueError:
    return ValueError(f"scenario must be one of {sorted(list_scenarios())}, random:N, a .yaml/.yml/.json path, "
                      f"a dict or a Scenario; got {short_repr(spec)} ({type(spec).__name__})")


def get_scenario(spec, rng: np.random.Generator | int | None = None) -> Scenario:
    """A scenario from a name, ``random:N``, a file path (.yaml/.yml/.json, any case), a dict or a Scenario.

    ``"random"`` returns one draw of the training stream (``draw_training_scenario``) from ``rng``: a numpy
    Generator, or an integer seed (0 if omitted), so the same ``rng`` gives the same scenario. An env made
    with ``scenario="random"`` instead draws a new one at every reset.
    """
    if isinstance(spec, Scenario):
        return spec
    if isinstance(spec, dict):
        return scenario_from_dict(spec, "scenario")
    if isinstance(spec, os.PathLike):
        return load_scenario(spec)
    if not isinstance(spec, str):
        raise _spec_error(spec)
    if spec in _NAMED:
        return _NAMED[spec]()
    if spec == "random":
        if rng is None:
            rng = 0
        if not isinstance(rng, np.random.Generator):
            if not isinstance(rng, (int, np.integer)) or isinstance(rng, (bool, np.bool_)) or rng < 0:
                raise ValueError(f"get_scenario: rng must be a numpy Generator or an integer seed >= 0, got "
                                 f"{short_repr(rng)}")
            rng = np.random.default_rng(int(rng))
        return draw_training_scenario(rng)
    if spec.startswith("random:"):
        tail = spec.split(":", 1)[1]
        if not (tail.isascii() and tail.isdigit()) or len(tail) > 19 or int(tail) > MAX_SEED:
            raise ValueError(f"scenario {short_repr(spec)}: expected random:N with an integer 0 <= N < 2**63")
        return random_scenario(int(tail))
    if spec.lower().endswith(SCENARIO_SUFFIXES):
        return load_scenario(spec)
    if "\x00" not in spec and len(spec) < 4096 and os.path.exists(spec):
        return load_scenario(spec)  # refused there with the allowed suffixes
    raise _spec_error(spec)


def load_scenario(path) -> Scenario:
    """Read a scenario from a YAML or JSON file; every error names the file and the field (or line).

    The file is read with :func:`railgym.io.read_document` (UTF-8, at most MAX_FILE_BYTES, nesting and
    alias-expanded size bounded, YAML 1.2 core schema) and checked by :func:`scenario_from_dict`.
    """
    data = read_document(path, what="scenario file", max_bytes=MAX_FILE_BYTES, max_depth=MAX_FILE_DEPTH,
                         max_nodes=MAX_FILE_NODES)
    return scenario_from_dict(data, f"scenario file {short_path(path)}")


_TOP_FIELDS = ("name", "duration", "initial_speed", "vehicle_mode", "demand", "rail", "wheel_load_factor",
               "sensor_noise_scale", "description")
_RAIL_FIELDS = ("axis", "transition", "segments")
_SEGMENT_FIELDS = ("start", "condition")
_CONDITION_FIELDS = ("mu_0", "k_a", "k_s", "d", "b")


class _Doc:
    """Checks on a parsed document; every message is ``<where>: field <path> ...``."""

    def __init__(self, where: str):
        self.where = where

    def error(self, path: str, msg: str) -> ValueError:
        return ValueError(f"{self.where}: {f'field {path}' if path else 'the document'} {msg}")

    def mapping(self, value, path: str, allowed: tuple, required: tuple = ()) -> dict:
        if not isinstance(value, dict):
            return_type = type(value).__name__
            raise self.error(path, f"must be a mapping with fields {list(allowed)}, got {short_repr(value)} "
                             f"({return_type})")
        unknown = sorted((k for k in value if k not in allowed), key=repr)
        if unknown:
            hints = [f"{m[0]!r} for {k!r}" for k in unknown[:5] if isinstance(k, str) and len(k) <= 100
                     and (m := difflib.get_close_matches(k, allowed, n=1))]
            hint = f" (did you mean {', '.join(hints)}?)" if hints else ""
            raise self.error(path, f"has unknown field(s) {short_repr(unknown)}{hint}; allowed fields are "
                             f"{list(allowed)}")
        missing = [k for k in required if k not in value]
        if missing:
            raise self.error(path, f"is missing field(s) {missing}")
        return value

    def number(self, value, path: str, default_note: str = "") -> float:
        if value is None:
            raise self.error(path, f"is empty (null); give a number{default_note}")
        if not is_finite_real(value):
            raise self.error(path, f"must be a finite number, got {short_repr(value)} ({type(value).__name__})"
                             + (" (numbers are not read from strings)" if isinstance(value, str) else ""))
        return float(value)

    def text(self, value, path: str, max_chars: int) -> str:
        if not isinstance(value, str):
            raise self.error(path, f"must be a string, got {short_repr(value)} ({type(value).__name__})")
        if len(value) > max_chars:
            raise self.error(path, f"must have at most {max_chars} characters, got {len(value)}")
        return value

    def seq(self, value, path: str, lo: int, hi: int, what: str) -> list:
        if not isinstance(value, list):
            raise self.error(path, f"must be a list of {what}, got {short_repr(value)} ({type(value).__name__})")
        if not lo <= len(value) <= hi:
            raise self.error(path, f"must hold {lo} to {hi} {what}, got {len(value)}")
        return value


def _condition(doc: _Doc, value, path: str) -> PolachCondition:
    if isinstance(value, str):
        if value not in CONDITIONS:
            raise doc.error(path, f"names an unknown rail condition {short_repr(value)}; allowed names are "
                            f"{list(CONDITIONS)} (or a mapping of {list(_CONDITION_FIELDS)})")
        return CONDITIONS[value]
    fields_ = doc.mapping(value, path, _CONDITION_FIELDS, _CONDITION_FIELDS)
    numbers = {k: doc.number(fields_[k], f"{path}.{k}") for k in _CONDITION_FIELDS}
    try:
        return PolachCondition(**numbers)
    except ValueError as exc:
        raise doc.error(path, f"is not a valid Polach condition: {exc}") from None


def scenario_from_dict(data, where: str = "scenario") -> Scenario:
    """Build a :class:`Scenario` from the mapping of a scenario file (schema: the module doc)."""
    doc = _Doc(where)
    if not isinstance(data, dict):
        raise ValueError(f"{where}: expected a mapping of {list(_TOP_FIELDS)} at the top level, got "
                         f"{type(data).__name__}")
    doc.mapping(data, "", _TOP_FIELDS, ("rail",))
    rail = doc.mapping(data["rail"], "rail", _RAIL_FIELDS, ("segments",))
    segs = doc.seq(rail["segments"], "rail.segments", 1, MAX_SEGMENTS, "segments")
    axis = rail.get("axis", "time")
    if not (isinstance(axis, str) and axis in ("time", "position")):
        raise doc.error("rail.axis", f"must be 'time' or 'position', got {short_repr(axis)}")
    bound = MAX_DURATION if axis == "time" else MAX_POSITION
    segments = []
    for i, s in enumerate(segs):
        path = f"rail.segments[{i}]"
        doc.mapping(s, path, _SEGMENT_FIELDS, _SEGMENT_FIELDS)
        start = doc.number(s["start"], f"{path}.start")
        if not -bound <= start <= bound:
            raise doc.error(f"{path}.start", f"must be in [{-bound}, {bound}] ({'s' if axis == 'time' else 'm'}), "
                            f"got {short_repr(s['start'])}")
        segments.append(Segment(start, _condition(doc, s["condition"], f"{path}.condition")))
    transition = doc.number(rail["transition"], "rail.transition", " (or omit it: 0)") if "transition" in rail \
        else 0.0
    try:
        schedule = RailSchedule(tuple(segments), axis=axis, transition=transition)
    except ValueError as exc:
        raise ValueError(f"{where}: field rail: {exc}") from None
    kwargs: dict = {}
    if "demand" in data:
        demand = doc.seq(data["demand"], "demand", 1, MAX_DEMAND_POINTS, "[time, fraction] pairs")
        points = []
        for i, p in enumerate(demand):
            if not isinstance(p, list) or len(p) != 2:
                raise doc.error(f"demand[{i}]", f"must be a [time, fraction] pair, got {short_repr(p)}")
            points.append((doc.number(p[0], f"demand[{i}] time"), doc.number(p[1], f"demand[{i}] fraction")))
        kwargs["demand"] = tuple(points)
    for k in ("duration", "initial_speed", "wheel_load_factor", "sensor_noise_scale"):
        if k in data:
            kwargs[k] = doc.number(data[k], k, " (or omit the field for its default)")
    if "vehicle_mode" in data:
        kwargs["vehicle_mode"] = data["vehicle_mode"]
    if "description" in data:
        kwargs["description"] = doc.text(data["description"], "description", MAX_DESCRIPTION_CHARS)
    name = doc.text(data["name"], "name", MAX_NAME_CHARS) if "name" in data else "custom"
    try:
        return Scenario(name, schedule, **kwargs)
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None
