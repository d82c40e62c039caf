"""Shared pieces of the property-based fuzz tests (tests/test_fuzz_*.py).

Hypothesis runs derandomized (a fixed seed derived from each test), so a run is reproducible and CI sees
the same cases every time. A watchdog turns a hang into a failure instead of a stalled job.
"""

from __future__ import annotations

import contextlib
import math
import signal

import numpy as np
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

from railgym.physics.contact import CONDITIONS
from railgym.scenarios import MAX_DURATION, MAX_SEGMENTS, MAX_SPEED

WATCHDOG_S = 120  # per test function: far beyond what any fuzz test needs, short of a stalled CI job


def fuzz_settings(n: int) -> settings:
    return settings(max_examples=n, deadline=None, derandomize=True, database=None, print_blob=True,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                           HealthCheck.filter_too_much])


@contextlib.contextmanager
def watchdog(seconds: int = WATCHDOG_S):
    """Raise in the test if it runs for more than ``seconds`` (a hang, not a slow machine)."""
    if not hasattr(signal, "setitimer"):  # pragma: no cover - not on Windows
        yield
        return

    def fire(signum, frame):
        raise TimeoutError(f"a fuzz test ran for more than {seconds} s: a hang")

    old = signal.signal(signal.SIGALRM, fire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


# Values of the wrong kind for any field: what a typo, a bad conversion or a hostile file can produce.
numpy_scalars = st.one_of(
    st.integers(-1000, 1000).map(np.int64), st.integers(0, 100).map(np.int32),
    st.floats(-1e3, 1e3, allow_nan=False).map(np.float64), st.floats(-1e3, 1e3, width=32).map(np.float32),
)
weird_numbers = st.one_of(
    st.just(float("nan")), st.just(float("inf")), st.just(float("-inf")),
    st.builds(pow, st.sampled_from([10, -10]), st.integers(309, 5000)),
    st.just(1e308), st.just(-1e308), st.just(5e-324), st.just(-0.0), st.integers(), st.floats(),
    st.complex_numbers(max_magnitude=10),
)
unicode_text = st.text(alphabet=st.characters(codec="utf-8"), max_size=30)
number_like_strings = st.sampled_from(["1", "0.5", "1e3", "nan", "inf", "yes", "no", "true", "on", "null", "~",
                                       "0x10", "1_000", " 2 ", "", "\u0661", "\u00bd"])
# Each kind equally likely (a plain one_of leans heavily towards its first, simplest branches).
hostile_scalars = st.sampled_from([st.none(), st.booleans(), st.booleans().map(np.bool_), weird_numbers, unicode_text,
                                   number_like_strings, st.binary(max_size=8), numpy_scalars]).flatmap(lambda s: s)
hostile_values = st.recursive(hostile_scalars, lambda inner: st.one_of(
    st.lists(inner, max_size=4), st.dictionaries(st.one_of(unicode_text, st.integers()), inner, max_size=3)),
    max_leaves=8)


def is_real_number(value) -> bool:
    """A finite Python or numpy integer or float (bools excluded): what a numeric option may be."""
    if not isinstance(value, (int, float, np.integer, np.floating)) or isinstance(value, (bool, np.bool_)):
        return False
    try:
        return math.isfinite(float(value))
    except OverflowError:
        return False


# Valid scenario documents (the schema of docs/scenarios.md).

@st.composite
def polach_dicts(draw):
    k_a = draw(st.floats(0.05, 1.0))
    return {"mu_0": draw(st.floats(0.01, 2.0)), "k_a": k_a, "k_s": min(draw(st.floats(0.01, 1.0)), k_a),
            "d": draw(st.floats(0.01, 1.0)), "b": draw(st.floats(0.0, 100.0))}


@st.composite
def valid_docs(draw):
    n = draw(st.integers(1, MAX_SEGMENTS))
    gaps = draw(st.lists(st.floats(0.5, 30.0), min_size=n - 1, max_size=n - 1))
    first = draw(st.sampled_from([0.0, 0, -1.0, -10]))
    starts = [first]
    for g in gaps:
        starts.append(starts[-1] + g)
    segments = [{"start": s, "condition": draw(st.one_of(st.sampled_from(list(CONDITIONS)), polach_dicts()))}
                for s in starts]
    rail = {"segments": segments}
    if draw(st.booleans()):
        rail["axis"] = draw(st.sampled_from(["time", "position"]))
    if draw(st.booleans()):
        rail["transition"] = draw(st.floats(0.0, 1.0)) * (min(gaps) if gaps else 10.0)
    doc = {"rail": rail}
    if draw(st.booleans()):
        k = draw(st.integers(1, 5))
        times = [0.0] + sorted(set(draw(st.lists(st.floats(0.01, MAX_DURATION), min_size=k - 1, max_size=k - 1))))
        doc["demand"] = [[t, draw(st.floats(0.0, 1.0))] for t in times]
    optional = {"name": unicode_text, "description": unicode_text, "duration": st.floats(0.01, MAX_DURATION),
                "initial_speed": st.floats(0.0, MAX_SPEED), "vehicle_mode": st.sampled_from([None, "constant",
                                                                                             "dynamic"]),
                "wheel_load_factor": st.floats(0.5, 1.5), "sensor_noise_scale": st.floats(0.0, 10.0)}
    for key, strat in optional.items():
        if draw(st.booleans()):
            doc[key] = draw(strat)
    return doc
