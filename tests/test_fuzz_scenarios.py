"""Property-based fuzzing of scenario documents: dicts, YAML and JSON text, hostile files.

Every case either gives a valid, bounded Scenario or raises ValueError/TypeError whose message names the
document and the field (or the file and the line); nothing else may escape, nothing may hang or take
unbounded memory.
"""

from __future__ import annotations

import copy
import json
import math
import tracemalloc

import numpy as np
import pytest
import yaml
from fuzz_support import fuzz_settings, hostile_scalars, hostile_values, unicode_text, valid_docs, watchdog
from hypothesis import given
from hypothesis import strategies as st

from railgym._validation import is_real
from railgym.io import _Loader
from railgym.physics.contact import CONDITIONS
from railgym.scenarios import (
    MAX_DEMAND_POINTS,
    MAX_DURATION,
    MAX_POSITION,
    MAX_SEGMENTS,
    MAX_SPEED,
    Scenario,
    get_scenario,
    scenario_from_dict,
)

WHERE = "fuzzed doc"
SCHEMA_WORDS = ("name", "duration", "initial_speed", "vehicle_mode", "demand", "rail", "wheel_load_factor",
                "sensor_noise_scale", "description", "axis", "transition", "segments", "start", "condition",
                "top level", "the document", "unknown field", "mu_0", "k_a", "k_s")
PEAK_BYTES = 20e6  # parsing any one fuzzed document may not allocate more than this at its peak


# ----------------------------------------------------------------------------------------------------
# Valid documents (and where each field is).
# ----------------------------------------------------------------------------------------------------

def leaf_paths(doc) -> list[tuple]:
    """Every path of the document (mappings by key, lists by index), containers included."""
    out = []
    stack = [((), doc)]
    while stack:
        path, value = stack.pop()
        if path:
            out.append(path)
        if isinstance(value, dict):
            stack.extend(((*path, k), v) for k, v in value.items())
        elif isinstance(value, list):
            stack.extend(((*path, i), v) for i, v in enumerate(value))
    return sorted(out, key=repr)


def label_words(path: tuple) -> tuple[str, ...]:
    """What an error caused by changing ``path`` must mention (any one of)."""
    if path[0] == "demand":
        return ("demand",)
    if path[0] != "rail" or len(path) == 1:
        return (str(path[0]),)
    if path[1] != "segments":
        return (str(path[1]),)
    if len(path) == 2:
        return ("segments",)
    i = path[2]
    if len(path) >= 4 and path[3] == "condition":
        return (f"segments[{i}].condition",)
    # a start or a whole segment: its own message, the order of the starts, or the transition it now breaks
    return (f"segments[{i}]", "segments", "transition", "segment")


def get_at(doc, path):
    for p in path:
        doc = doc[p]
    return doc


def set_at(doc, path, value):
    get_at(doc, path[:-1])[path[-1]] = value


def check_scenario_bounds(s: Scenario) -> None:
    assert isinstance(s, Scenario)
    assert 0.0 < s.duration <= MAX_DURATION and 0.0 <= s.initial_speed <= MAX_SPEED
    assert 1 <= len(s.schedule.segments) <= MAX_SEGMENTS and 1 <= len(s.demand) <= MAX_DEMAND_POINTS
    bound = MAX_DURATION if s.schedule.axis == "time" else MAX_POSITION
    for seg in s.schedule.segments:
        assert type(seg.start) is float and abs(seg.start) <= bound
        assert all(math.isfinite(v) for v in seg.condition.pack())
    for t, f in s.demand:
        assert type(t) is float and type(f) is float and 0.0 <= t <= MAX_DURATION and 0.0 <= f <= 1.0
    for v in (s.duration, s.initial_speed, s.wheel_load_factor, s.sensor_noise_scale, s.schedule.transition):
        assert type(v) is float and math.isfinite(v)
    assert isinstance(s.name, str) and isinstance(s.description, str)


def accepted_value_is_of_the_right_kind(path: tuple, value) -> bool:
    """A mutated value that was accepted must be one the schema allows at that place."""
    leaf = path[-1]
    if leaf in ("name", "description"):
        return isinstance(value, str)
    if leaf == "vehicle_mode":
        return value is None or value in ("constant", "dynamic") and isinstance(value, str)
    if leaf == "axis":
        return isinstance(value, str) and value in ("time", "position")
    if leaf == "condition":
        return (isinstance(value, str) and value in CONDITIONS) or isinstance(value, dict)
    if leaf in ("rail", "segments", "demand") or (len(path) >= 2 and path[-2] in ("segments", "demand")):
        return isinstance(value, (dict, list))
    return is_real(value) and math.isfinite(float(value))


# ----------------------------------------------------------------------------------------------------
# Dicts.
# ----------------------------------------------------------------------------------------------------

@fuzz_settings(150)
@given(valid_docs())
def test_valid_documents_give_bounded_scenarios(doc):
    s = scenario_from_dict(copy.deepcopy(doc), WHERE)
    check_scenario_bounds(s)
    assert len(s.schedule.segments) == len(doc["rail"]["segments"])
    assert [seg.start for seg in s.schedule.segments] == [float(x["start"]) for x in doc["rail"]["segments"]]
    if "duration" in doc:
        assert s.duration == doc["duration"]


@fuzz_settings(300)
@given(valid_docs(), st.data())
def test_one_bad_field_is_named_in_the_error(doc, data):
    with watchdog():
        path = data.draw(st.sampled_from(leaf_paths(doc)), label="path")
        kind = data.draw(st.sampled_from(["scalar", "scalar", "nested", "number", "delete", "unknown key"]),
                         label="kind")
        mutated = copy.deepcopy(doc)
        if kind in ("scalar", "nested"):
            value = data.draw(hostile_scalars if kind == "scalar" else hostile_values, label="value")
            set_at(mutated, path, value)
        elif kind == "number":
            value = data.draw(st.one_of(st.floats(), st.integers(-10**6, 10**6)), label="value")
            set_at(mutated, path, value)
        elif kind == "delete":
            parent = get_at(mutated, path[:-1])
            if isinstance(parent, list):
                parent.pop(path[-1])
            else:
                del parent[path[-1]]
        else:
            parent = get_at(mutated, path)
            if not isinstance(parent, dict):
                parent = get_at(mutated, path[:-1])
            if not isinstance(parent, dict):
                return
            parent[data.draw(unicode_text.filter(lambda k: k not in parent), label="key")] = 1.0
        try:
            s = scenario_from_dict(mutated, WHERE)
        except ValueError as exc:
            msg = str(exc)
            assert msg.startswith(WHERE) and len(msg) < 2000, msg
            if kind == "unknown key":
                assert "unknown field" in msg, msg
            else:
                # a deleted required field is named as missing; anything else by where it is
                words = (path[-1],) if kind == "delete" and isinstance(path[-1], str) else label_words(path)
                assert any(w in msg for w in words), (path, kind, msg)
            return
        check_scenario_bounds(s)
        if kind in ("scalar", "nested", "number"):
            assert accepted_value_is_of_the_right_kind(path, value), (path, value)


top_level_docs = st.one_of(
    hostile_values,
    st.dictionaries(st.sampled_from(["name", "duration", "initial_speed", "vehicle_mode", "demand", "rail",
                                     "wheel_load_factor", "sensor_noise_scale", "description", "extra"]),
                    hostile_values, max_size=6),
    st.fixed_dictionaries({"rail": st.fixed_dictionaries(
        {"segments": st.lists(st.fixed_dictionaries({"start": hostile_scalars, "condition": hostile_values}),
                              max_size=4)},
        optional={"axis": hostile_scalars, "transition": hostile_scalars})},
        optional={"demand": hostile_values, "duration": hostile_scalars}),
)


@fuzz_settings(200)
@given(top_level_docs)
def test_arbitrary_documents_raise_only_value_errors_naming_a_field(doc):
    with watchdog():
        try:
            s = get_scenario(doc) if isinstance(doc, dict) else scenario_from_dict(doc, WHERE)
        except ValueError as exc:
            msg = str(exc)
            assert len(msg) < 2000
            assert msg.startswith(("scenario", WHERE)), msg
            assert any(w in msg for w in SCHEMA_WORDS) or "expected a mapping" in msg, msg
            return
        check_scenario_bounds(s)


# ----------------------------------------------------------------------------------------------------
# Text: YAML and JSON agree with the dict they encode; hostile files are refused cheaply.
# ----------------------------------------------------------------------------------------------------

class _Yaml12Dumper(yaml.SafeDumper):
    """Quotes every string that the YAML 1.2 reader would take for a number, bool or null."""

    yaml_implicit_resolvers = _Loader.yaml_implicit_resolvers


plain_scalars = st.one_of(st.none(), st.booleans(), st.integers(-10**30, 10**30), st.floats(), unicode_text)
plain_values = st.recursive(plain_scalars, lambda inner: st.one_of(
    st.lists(inner, max_size=3), st.dictionaries(unicode_text, inner, max_size=3)), max_leaves=6)


@st.composite
def plain_docs(draw):
    """A valid document, possibly with one field replaced by a plain (JSON/YAML-encodable) value."""
    doc = draw(valid_docs())
    if draw(st.booleans()):
        set_at(doc, draw(st.sampled_from(leaf_paths(doc))), draw(plain_values))
    return doc


def _outcome(fn):
    try:
        return fn()
    except ValueError as exc:
        msg = str(exc)
        return ("error", msg.split(": ", 1)[1] if ": " in msg else msg)


@fuzz_settings(150)
@given(plain_docs(), st.sampled_from(["yaml", "json"]))
def test_files_load_as_the_dict_they_encode(tmp_path_factory, doc, fmt):
    path = tmp_path_factory.getbasetemp() / f"fuzz_doc.{fmt}"
    text = json.dumps(doc) if fmt == "json" else yaml.dump(doc, Dumper=_Yaml12Dumper, allow_unicode=True)
    path.write_text(text, encoding="utf-8")
    from_file = _outcome(lambda: get_scenario(str(path)))
    from_dict = _outcome(lambda: scenario_from_dict(copy.deepcopy(doc), WHERE))
    if isinstance(from_file, tuple) and "refused" in from_file[1]:
        return  # beyond the file's size or nesting limits (a dict has none)
    assert from_file == from_dict


def alias_bomb(width: int, levels: int, tail: str) -> str:
    """``levels`` anchors, each a list of ``width`` aliases of the one before: width**levels values expanded."""
    lines = ["a0: &a0 [" + ", ".join(["x"] * width) + "]"]
    lines += [f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * width) + "]" for i in range(1, levels + 1)]
    return "\n".join(lines) + "\n" + tail


hostile_texts = st.one_of(
    st.text(max_size=300),
    st.text(alphabet="[]{}:,-&*!|>'\"\n #?ab01.e", max_size=300),
    st.builds(alias_bomb, st.integers(1, 12), st.integers(0, 12),
              st.sampled_from(["", "rail: {segments: [{start: 0, condition: dry}]}"])),
    st.builds(lambda d, c: "x: " + c[0] * d + c[1] * d + "\n", st.integers(1, 300),
              st.sampled_from(["[]", "{}"]).map(lambda s: (s[0], s[1]))),
    st.builds(lambda d: "".join("  " * i + f"k{i}:\n" for i in range(d)) + "  " * d + "v\n", st.integers(1, 500)),
    st.builds(lambda n: "duration: " + "9" * n + "\nrail: {segments: [{start: 0, condition: dry}]}\n",
              st.integers(1, 3000)),
    st.builds(lambda k: "\n".join(f"k{i}: {i}" for i in range(k)) + "\n", st.integers(1, 3000)),
    st.sampled_from(["a: !!python/object/apply:os.system ['true']", "a: !!binary AAAA", "!!set {a, b}",
                     "a: &x 1\n*x : 2", "--- a\n--- b", "? [a]\n: 1", "a: b: c", "\ufeffa: 1", "%YAML 1.1\n---\na: 1",
                     "a: &a [*a]\nrail: *a", "[" * 100_000]),
)


@fuzz_settings(150)
@given(st.one_of(hostile_texts.map(lambda t: t.encode("utf-8", "surrogatepass")), st.binary(max_size=300)),
       st.sampled_from(["doc.yaml", "doc.YML", "doc.json"]))
def test_hostile_files_are_refused_with_the_file_name(tmp_path_factory, raw, name):
    path = tmp_path_factory.getbasetemp() / name
    path.write_bytes(raw)
    with watchdog():
        tracemalloc.start()
        try:
            try:
                s = get_scenario(str(path))
            except ValueError as exc:
                msg = str(exc)
                assert msg.startswith(f"scenario file {path}") and len(msg) < 2000 and "\n" not in msg, msg
            else:
                check_scenario_bounds(s)
            _, peak = tracemalloc.get_traced_memory()
        finally:
            tracemalloc.stop()
    assert peak < PEAK_BYTES, f"{peak / 1e6:.1f} MB"


@pytest.mark.parametrize("value", [np.float64(3.0), np.int64(3), np.float32(3.0), 3, 3.0])
def test_numpy_and_python_numbers_are_one_kind_in_dicts(value):
    doc = {"duration": value, "initial_speed": value, "rail": {"segments": [{"start": value * 0, "condition": "dry"}],
                                                              "transition": value}}
    s = scenario_from_dict(doc, WHERE)
    assert s.duration == 3.0 and s.initial_speed == 3.0 and s.schedule.transition == 3.0


scenario_specs = st.one_of(
    st.text(max_size=40), st.text(max_size=20).map(lambda t: t + st_suffix_cycle(t)),
    st.sampled_from(["a\nb.yaml", "tab\t.json", "\x1b[2J.yml", "nul\x00.yaml"]),
    st.text(max_size=12).map(lambda t: "random:" + t), st.integers(-5, 10**20).map(lambda n: f"random:{n}"),
    st.sampled_from([".", "/", "~", "..", "/dev/null", "/proc/self/status", ".yaml", "/.json", "~/.yml"]),
    hostile_values,
)


def st_suffix_cycle(text: str) -> str:
    return (".yaml", ".YML", ".json", ".Json", "")[len(text) % 5]


@fuzz_settings(150)
@given(scenario_specs)
def test_any_scenario_spec_gives_a_scenario_or_names_the_scenario(spec):
    with watchdog():
        try:
            s = get_scenario(spec)
        except ValueError as exc:
            msg = str(exc)
            assert msg.startswith("scenario") and len(msg) < 2000 and "\n" not in msg, msg
            return
    check_scenario_bounds(s)
