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

User scenarios come from a Python :class:`Scenario`, a dict, or a YAML/JSON file (``load_scenario``)::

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
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from railgym._validation import check_choice, check_positive, check_range
from railgym.physics.contact import CONDITIONS, PolachCondition
from railgym.physics.rail import RailSchedule, Segment, resolve_condition

HELD_OUT_SEEDS = 100_000  # random:N with N < HELD_OUT_SEEDS is reserved for evaluation
VEHICLE_MODES = (None, "constant", "dynamic")


@dataclass(frozen=True)
class Scenario:
    """One episode's conditions. ``demand``: ((time [s], fraction of the torque limit in [0, 1]), ...)."""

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
        owner = f"Scenario {self.name!r}"
        if not isinstance(self.schedule, RailSchedule):
            raise ValueError(f"{owner}: schedule must be a RailSchedule")
        check_positive(owner, "duration", self.duration)
        check_range(owner, "initial_speed", self.initial_speed, 0.0, 40.0)
        check_choice(owner, "vehicle_mode", self.vehicle_mode, VEHICLE_MODES)
        check_range(owner, "wheel_load_factor", self.wheel_load_factor, 0.5, 1.5)
        check_range(owner, "sensor_noise_scale", self.sensor_noise_scale, 0.0, 10.0)
        demand = tuple((float(t), float(f)) for t, f in self.demand)
        if not demand:
            raise ValueError(f"{owner}: demand needs at least one (time, fraction) point")
        times = [t for t, _ in demand]
        if any(b <= a for a, b in zip(times, times[1:], strict=False)):
            raise ValueError(f"{owner}: demand times must be strictly increasing, got {times}")
        for i, (_, f) in enumerate(demand):
            check_range(owner, f"demand[{i}] fraction", f, 0.0, 1.0)
        object.__setattr__(self, "demand", demand)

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
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"random scenario seed must be an integer >= 0, got {seed!r}")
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


class ScenarioSource:
    """Where an env's scenarios come from: one fixed scenario, or ``random`` (a new one per reset)."""

    def __init__(self, spec):
        self.random = isinstance(spec, str) and spec == "random"
        self.fixed: Scenario | None = None if self.random else get_scenario(spec)

    def draw(self, rng: np.random.Generator) -> Scenario:
        if self.fixed is not None:
            return self.fixed
        return random_scenario(int(rng.integers(HELD_OUT_SEEDS, 2**31 - 1)))

    @property
    def name(self) -> str:
        return "random" if self.random else self.fixed.name


def get_scenario(spec) -> Scenario:
    """A scenario from a name, ``random:N``, a file path (.yaml/.yml/.json), a dict or a Scenario."""
    if isinstance(spec, Scenario):
        return spec
    if isinstance(spec, dict):
        return scenario_from_dict(spec, "scenario")
    if isinstance(spec, Path) or (isinstance(spec, str) and spec.endswith((".yaml", ".yml", ".json"))):
        return load_scenario(spec)
    if isinstance(spec, str):
        if spec in _NAMED:
            return _NAMED[spec]()
        if spec.startswith("random:"):
            tail = spec.split(":", 1)[1]
            if not tail.isdigit():
                raise ValueError(f"scenario {spec!r}: expected random:N with an integer N >= 0")
            return random_scenario(int(tail))
        if spec == "random":
            raise ValueError("scenario 'random' draws a new scenario per reset; use ScenarioSource, "
                             "or random:N for a fixed one")
    raise ValueError(f"scenario must be one of {sorted(list_scenarios())}, random:N, a .yaml/.json path, "
                     f"a dict or a Scenario; got {spec!r}")


def load_scenario(path) -> Scenario:
    """Read a scenario from YAML or JSON; errors name the file and the field (YAML errors the line)."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"scenario file {str(path)!r} does not exist")
    text = path.read_text()
    try:
        if path.suffix == ".json":
            data = json.loads(text)
        else:
            import yaml

            data = yaml.safe_load(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"scenario file {path}: invalid JSON at line {exc.lineno}, column {exc.colno}: "
                         f"{exc.msg}") from None
    except Exception as exc:  # yaml.YAMLError carries the line in its message
        raise ValueError(f"scenario file {path}: invalid YAML: {exc}") from None
    return scenario_from_dict(data, f"scenario file {path}")


_TOP_FIELDS = ("name", "duration", "initial_speed", "vehicle_mode", "demand", "rail", "wheel_load_factor",
               "sensor_noise_scale", "description")


def scenario_from_dict(data, where: str = "scenario") -> Scenario:
    if not isinstance(data, dict):
        raise ValueError(f"{where}: expected a mapping at the top level, got {type(data).__name__}")
    unknown = sorted(set(data) - set(_TOP_FIELDS))
    if unknown:
        raise ValueError(f"{where}: unknown field(s) {unknown}; allowed fields are {list(_TOP_FIELDS)}")
    if "rail" not in data:
        raise ValueError(f"{where}: missing field 'rail'")
    rail = data["rail"]
    if not isinstance(rail, dict) or "segments" not in rail:
        raise ValueError(f"{where}: field 'rail' must be a mapping with 'segments'")
    bad = sorted(set(rail) - {"axis", "transition", "segments"})
    if bad:
        raise ValueError(f"{where}: unknown field(s) rail.{bad}; allowed are axis, transition, segments")
    segs = rail["segments"]
    if not isinstance(segs, list) or not segs:
        raise ValueError(f"{where}: rail.segments must be a non-empty list")
    segments = []
    for i, s in enumerate(segs):
        if not isinstance(s, dict) or set(s) != {"start", "condition"}:
            raise ValueError(f"{where}: rail.segments[{i}] must be a mapping with exactly 'start' and "
                             f"'condition', got {s!r}")
        try:
            segments.append(Segment(float(s["start"]), resolve_condition(s["condition"])))
        except (ValueError, TypeError) as exc:
            raise ValueError(f"{where}: rail.segments[{i}]: {exc}") from None
    try:
        schedule = RailSchedule(tuple(segments), axis=rail.get("axis", "time"),
                                transition=float(rail.get("transition", 0.0)))
    except ValueError as exc:
        raise ValueError(f"{where}: rail: {exc}") from None
    demand = data.get("demand", [[0.0, 1.0]])
    if not isinstance(demand, list) or not all(isinstance(p, (list, tuple)) and len(p) == 2 for p in demand):
        raise ValueError(f"{where}: demand must be a list of [time, fraction] pairs, got {demand!r}")
    kwargs = {k: data[k] for k in ("duration", "initial_speed", "vehicle_mode", "wheel_load_factor",
                                   "sensor_noise_scale", "description") if k in data}
    for k in ("duration", "initial_speed", "wheel_load_factor", "sensor_noise_scale"):
        if k in kwargs:
            try:
                kwargs[k] = float(kwargs[k])
            except (TypeError, ValueError):
                raise ValueError(f"{where}: field {k!r} must be a number, got {kwargs[k]!r}") from None
    try:
        return Scenario(str(data.get("name", "custom")), schedule, demand=tuple(tuple(p) for p in demand),
                        **kwargs)
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None
