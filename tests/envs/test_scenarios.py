"""Scenarios: named ones, seeded random ones, and user files with clear errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from railgym.scenarios import HELD_OUT_SEEDS, ScenarioSource, get_scenario, list_scenarios, random_scenario

GOOD_YAML = """
name: my_line
duration: 12
initial_speed: 8
vehicle_mode: dynamic
demand: [[0, 0.5], [2, 1.0]]
rail:
  axis: position
  transition: 2.0
  segments:
    - {start: 0, condition: dry}
    - {start: 40, condition: {mu_0: 0.1, k_a: 1.0, k_s: 0.4, d: 0.2, b: 0.4}}
"""


def test_named_scenarios_build():
    names = list_scenarios()
    for name in names:
        if name != "random":
            s = get_scenario(name)
            assert s.duration > 0 and s.schedule.segments
    assert get_scenario("paper").duration == 35.0


def test_paper_scenario_is_the_papers_schedule():
    s = get_scenario("paper")
    assert [seg.start for seg in s.schedule.segments] == [0.0, 10.0, 20.0, 30.0]
    assert [seg.condition.mu_0 for seg in s.schedule.segments] == [0.55, 0.3, 0.06, 0.03]
    assert s.initial_speed == 15.0 and s.vehicle_mode == "constant"


def test_random_scenarios_are_seeded_and_held_out():
    a, b, c = random_scenario(5), random_scenario(5), random_scenario(6)
    assert a == b and a != c
    src = ScenarioSource("random")
    rng = np.random.default_rng(0)
    seeds = [src.draw(rng).seed for _ in range(200)]
    assert min(seeds) >= HELD_OUT_SEEDS  # training never sees random:0 .. random:99999
    s = get_scenario("random:42")
    assert s.seed == 42 and s.name == "random:42"


def test_yaml_and_json_files_parse(tmp_path):
    p = tmp_path / "line.yaml"
    p.write_text(GOOD_YAML)
    s = get_scenario(str(p))
    assert s.name == "my_line" and s.schedule.axis == "position" and s.schedule.transition == 2.0
    assert s.schedule.segments[1].condition.mu_0 == 0.1
    assert s.demand_at(1.0) == pytest.approx(0.75)
    import yaml

    q = tmp_path / "line.json"
    q.write_text(json.dumps(yaml.safe_load(GOOD_YAML)))
    assert get_scenario(str(q)) == s


@pytest.mark.parametrize("bad, match", [
    (GOOD_YAML.replace("condition: dry", "condition: dryy"), r"segments\[0\].*dryy"),
    (GOOD_YAML.replace("k_s: 0.4", "k_s: 1.4"), r"segments\[1\].*k_s"),
    (GOOD_YAML.replace("duration: 12", "duratoin: 12"), r"unknown field.*duratoin"),
    (GOOD_YAML.replace("[2, 1.0]", "[2, 1.5]"), r"demand\[1\]"),
    (GOOD_YAML.replace("start: 40", "start: -1"), r"rail.*increasing"),
    (GOOD_YAML.replace("axis: position", "axis: distance"), r"axis"),
    (GOOD_YAML.replace("initial_speed: 8", "initial_speed: fast"), r"initial_speed"),
])
def test_malformed_files_name_the_field(tmp_path, bad, match):
    p = tmp_path / "bad.yaml"
    p.write_text(bad)
    with pytest.raises(ValueError, match=match):
        get_scenario(str(p))


def test_yaml_syntax_error_names_the_line(tmp_path):
    p = tmp_path / "broken.yaml"
    p.write_text("name: x\nrail:\n  segments: [ {start: 0, condition: dry\n")
    with pytest.raises(ValueError, match=r"line \d+"):
        get_scenario(str(p))
    q = tmp_path / "broken.json"
    q.write_text('{"name": "x",\n "rail": }')
    with pytest.raises(ValueError, match=r"line 2"):
        get_scenario(str(q))


def test_unknown_scenario_lists_the_allowed():
    with pytest.raises(ValueError, match="paper"):
        get_scenario("sunny")
    with pytest.raises(ValueError, match="random:N"):
        get_scenario("random:x")


# ----------------------------------------------------------------------------------------------------
# Bad input: every error a ValueError naming the file and the field, nothing coerced, everything bounded.
# ----------------------------------------------------------------------------------------------------

BASE = "rail:\n  segments:\n    - {start: 0, condition: dry}\n"


def _write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_the_shipped_example_file_loads_and_runs():
    from railgym.envs.readhesion import ReAdhesionEnv
    from railgym.scenarios import EXAMPLE_FILE

    s = get_scenario(EXAMPLE_FILE)
    assert s.name == "example_line" and s.duration == 30.0 and s.initial_speed == 5.0
    assert s.schedule.axis == "position" and s.schedule.transition == 5.0
    assert [seg.name for seg in s.schedule.segments] == ["dry", "wet", "custom", "dry"]
    assert s.schedule.segments[2].condition.mu_0 == 0.04
    assert s.demand_at(1.5) == pytest.approx(0.8)  # halfway between (0, 0.6) and (3, 1.0)
    assert get_scenario(str(EXAMPLE_FILE)) == s
    env = ReAdhesionEnv(scenario=str(EXAMPLE_FILE))
    _, info = env.reset(seed=0)
    assert info["scenario"] == "example_line"


@pytest.mark.parametrize("field, value", [("duration", "12"), ("duration", "true"), ("initial_speed", "'8'"),
                                          ("wheel_load_factor", "yes"), ("sensor_noise_scale", "'1'"),
                                          ("duration", "[12]"), ("duration", "{a: 1}")])
def test_strings_bools_and_containers_are_never_read_as_numbers(tmp_path, field, value):
    text = f"{field}: {value}\n{BASE}" if value != "12" else f"{field}: '12'\n{BASE}"
    with pytest.raises(ValueError, match=rf"bad\.yaml: field {field} must be a finite number"):
        get_scenario(_write(tmp_path, "bad.yaml", text))


@pytest.mark.parametrize("where, text", [
    ("rail.segments[0].start", "rail:\n  segments:\n    - {start: '0', condition: dry}\n"),
    ("rail.segments[0].condition.mu_0",
     "rail:\n  segments:\n    - {start: 0, condition: {mu_0: '0.1', k_a: 1, k_s: 0.4, d: 0.2, b: 0.4}}\n"),
    ("demand[0] time", "demand: [['0', 1]]\n" + BASE),
    ("demand[0] fraction", "demand: [[0, true]]\n" + BASE),
    ("rail.transition", "rail:\n  transition: '0.5'\n  segments:\n    - {start: 0, condition: dry}\n"),
])
def test_nested_numbers_are_typed_the_same_way(tmp_path, where, text):
    with pytest.raises(ValueError, match=r"bad\.yaml: field " + where.replace("[", r"\[").replace("]", r"\]")):
        get_scenario(_write(tmp_path, "bad.yaml", text))


def test_yaml_12_schema_keeps_yes_a_string_and_reads_exponents_as_numbers(tmp_path):
    s = get_scenario(_write(tmp_path, "a.yaml", "duration: 1.5e1\ndescription: no\n" + BASE))
    assert s.duration == 15.0 and s.description == "no"
    with pytest.raises(ValueError, match=r"vehicle_mode must be one of .*got 'yes'"):
        get_scenario(_write(tmp_path, "b.yaml", "vehicle_mode: yes\n" + BASE))
    with pytest.raises(ValueError, match=r"duration must be in \(0.0, 600.0\], got 1e\+300"):
        get_scenario(_write(tmp_path, "c.yaml", "duration: 1e300\n" + BASE))
    with pytest.raises(ValueError, match=r"field duration must be a finite number, got inf"):
        get_scenario(_write(tmp_path, "d.yaml", "duration: .inf\n" + BASE))


@pytest.mark.parametrize("text, match", [
    ("rail:\n  transition:\n  segments:\n    - {start: 0, condition: dry}\n", r"field rail.transition is empty"),
    ("rail:\n  transition: [0.5]\n  segments:\n    - {start: 0, condition: dry}\n",
     r"field rail.transition must be a finite number, got \[0.5\] \(list\)"),
    ("demand:\n" + BASE, r"field demand must be a list of \[time, fraction\] pairs, got None"),
    ("demand: [1, 2]\n" + BASE, r"field demand\[0\] must be a \[time, fraction\] pair, got 1"),
    ("demand: {0: 1}\n" + BASE, r"field demand must be a list"),
    ("demand: []\n" + BASE, r"field demand must hold 1 to 64"),
    ("rail: null\n", r"field rail must be a mapping"),
    ("rail:\n  segments: dry\n", r"field rail.segments must be a list"),
    ("rail:\n  segments:\n    - {start: 0, condition: [dry]}\n",
     r"field rail.segments\[0\].condition must be a mapping"),
    ("rail:\n  segments:\n    - {start: 0, condition: {mu_0: 0.1}}\n", r"condition is missing field\(s\) \['k_a'"),
    ("rail:\n  segments:\n    - {start: 0, condition: Dry}\n", r"unknown rail condition 'Dry'; allowed names"),
    ("rail:\n  segments:\n    - {start: 0, condition: dry}\n  - 3\n", r"invalid YAML.*line"),
    ("1: 2\n" + BASE, r"unknown field\(s\) \[1\]"),
    ("name: [x]\n" + BASE, r"field name must be a string"),
    ("duration: 5\nduration: 6\n" + BASE, r"line 2, column 1: duplicate key 'duration'"),
    ("- 1\n- 2\n", r"expected a mapping"),
    ("", r"expected a mapping .* got NoneType"),
])
def test_null_list_and_malformed_values_get_clear_messages(tmp_path, text, match):
    with pytest.raises(ValueError, match=r"bad\.yaml") as err:
        get_scenario(_write(tmp_path, "bad.yaml", text))
    assert err.match(match)


def test_segment_count_duration_and_positions_are_bounded_at_load_time(tmp_path):
    from railgym.physics.rail import RailSchedule
    from railgym.scenarios import MAX_DURATION, MAX_SEGMENTS, Scenario

    many = "rail:\n  segments:\n" + "".join(f"    - {{start: {i}, condition: dry}}\n" for i in range(MAX_SEGMENTS + 1))
    with pytest.raises(ValueError, match=rf"rail.segments must hold 1 to {MAX_SEGMENTS} segments, got 17"):
        get_scenario(_write(tmp_path, "many.yaml", many))
    sched = RailSchedule.from_segments([(float(i), "dry") for i in range(MAX_SEGMENTS + 1)])
    with pytest.raises(ValueError, match=r"17 rail segments; at most 16"):
        Scenario("x", sched)
    with pytest.raises(ValueError, match=r"duration must be in"):
        Scenario("x", RailSchedule.constant(), duration=MAX_DURATION * 2)
    with pytest.raises(ValueError, match=r"rail.segments\[1\].start must be in \[-600.0, 600.0\]"):
        get_scenario(_write(tmp_path, "far.yaml", "rail:\n  segments:\n    - {start: 0, condition: dry}\n"
                                                  "    - {start: 1e9, condition: wet}\n"))
    with pytest.raises(ValueError, match=r"demand\[0\] time must be in"):
        Scenario("x", RailSchedule.constant(), demand=((1e9, 1.0),))
    with pytest.raises(ValueError, match=r"demand must hold 1 to 64"):
        Scenario("x", RailSchedule.constant(), demand=tuple((float(t), 1.0) for t in range(65)))
    # A dict goes through the same checks as a file.
    with pytest.raises(ValueError, match=r"scenario: field duration"):
        get_scenario({"duration": "5", "rail": {"segments": [{"start": 0, "condition": "dry"}]}})


def test_numpy_scalars_are_accepted_where_python_numbers_are_and_stored_as_float():
    from railgym.physics.rail import RailSchedule, Segment
    from railgym.scenarios import Scenario

    sched = RailSchedule((Segment(np.int64(0), "dry"), Segment(np.float32(4.0), "wet")), transition=np.float64(0.5))
    s = Scenario("np", sched, demand=np.array([[0.0, 0.5], [1.0, 1.0]]), duration=np.int64(10),
                 initial_speed=np.float32(3.0), vehicle_mode=np.str_("dynamic"), seed=np.int64(3))
    assert s == Scenario("np", RailSchedule.from_segments([(0, "dry"), (4, "wet")], transition=0.5),
                         demand=((0, 0.5), (1, 1)), duration=10, initial_speed=3, vehicle_mode="dynamic")
    assert type(s.duration) is float and type(s.seed) is int and type(sched.segments[1].start) is float
    for bad in (True, np.bool_(True), "10", b"10", 10 + 0j, None):
        with pytest.raises(ValueError, match="duration must be a finite number"):
            Scenario("x", sched, duration=bad)


def test_file_system_errors_name_the_file(tmp_path):
    import os

    base = BASE
    (tmp_path / "dir.yaml").mkdir()
    (tmp_path / "u16.yaml").write_text(base, encoding="utf-16")
    (tmp_path / "u16le.yaml").write_bytes(base.encode("utf-16-le"))
    (tmp_path / "bin.yaml").write_bytes(bytes(range(256)))
    (tmp_path / "latin.yaml").write_bytes("name: caf\xe9\n".encode("latin-1") + base.encode())
    cases = {"dir.yaml": "is a directory", "missing.yaml": "does not exist", "u16.yaml": "is UTF-16 text",
             "u16le.yaml": "holds NUL bytes", "bin.yaml": "holds NUL bytes",
             "latin.yaml": r"is not UTF-8 text \(byte 0xe9"}
    if hasattr(os, "mkfifo"):  # reading a FIFO would block for ever: refused before opening
        os.mkfifo(tmp_path / "fifo.yaml")
        cases["fifo.yaml"] = "is not a regular file"
    for name, match in cases.items():
        with pytest.raises(ValueError, match=rf"scenario file .*{name.replace('.', '[.]')} {match}"):
            get_scenario(str(tmp_path / name))
    (tmp_path / "big.yaml").write_text(base + "#" * 70_000 + "\n")
    with pytest.raises(ValueError, match=r"big\.yaml is \d+ bytes; at most 65536"):
        get_scenario(tmp_path / "big.yaml")
    (tmp_path / "bom.yaml").write_bytes(b"\xef\xbb\xbf" + base.encode())
    assert get_scenario(tmp_path / "bom.yaml").name == "custom"  # a UTF-8 byte-order mark is fine


def test_suffixes_are_matched_in_any_case(tmp_path):
    for name in ("UP.YAML", "Mixed.Yml", "upper.JSON"):
        text = BASE if not name.lower().endswith(".json") else json.dumps(
            {"rail": {"segments": [{"start": 0, "condition": "dry"}]}})
        assert get_scenario(str(_write(tmp_path, name, text))).schedule.segments[0].name == "dry"
    txt = _write(tmp_path, "line.txt", BASE)
    with pytest.raises(ValueError, match=r"line\.txt: the name must end in \.yaml, \.yml or \.json"):
        get_scenario(str(txt))
    with pytest.raises(ValueError, match=r"line\.txt: the name must end in"):
        get_scenario(txt)


def test_hostile_documents_are_refused_before_expansion(tmp_path):
    import tracemalloc

    laughs = "a: &a [lol, lol, lol, lol, lol, lol, lol, lol, lol]\n" + "".join(
        f"{chr(98 + i)}: &{chr(98 + i)} [" + ", ".join([f"*{chr(97 + i)}"] * 9) + "]\n" for i in range(8)) + BASE
    assert len(laughs) < 600  # 9**9 = 387 million strings once expanded
    cases = {
        "laughs.yaml": (laughs, r"expands to more than \d+ values"),
        "cycle.yaml": ("a: &a [*a]\n" + BASE, "nested deeper than 12 levels after expanding aliases"),
        "deep.yaml": ("x: " + "[" * 5000 + "]" * 5000 + "\n" + BASE, "nested deeper than 12 levels"),
        "deep.json": ("[" * 100_000 + "]" * 100_000, r"\d+ bytes; at most"),
        "deep2.json": ('{"x": ' + "[" * 3000 + "]" * 3000 + "}", "nested deeper than 12 levels"),
        "wide.yaml": ("x: [" + "1, " * 20_000 + "1]\n", r"bytes; at most|more than \d+ values"),
        "wide2.yaml": ("x: [" + "1," * 6_000 + "1]\n", r"more than \d+ values"),
        "long_int.yaml": ("duration: " + "9" * 5000 + "\n" + BASE, "a number of more than 400 characters"),
        "long_int.json": ('{"duration": ' + "9" * 5000 + "}", "a number of more than 400 characters"),
        "tag.yaml": ("duration: !!python/object/apply:os.system ['true']\n" + BASE,
                     "could not determine a constructor"),
    }
    tracemalloc.start()
    try:
        for name, (text, match) in cases.items():
            with pytest.raises(ValueError, match=rf"{name.replace('.', '[.]')}.*({match})") as err:
                get_scenario(_write(tmp_path, name, text))
            assert len(str(err.value)) < 2000
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 50e6, f"parsing the hostile corpus allocated {peak / 1e6:.0f} MB at its peak"


def test_a_few_aliases_for_reuse_are_fine(tmp_path):
    text = ("rail:\n  segments:\n    - {start: 0, condition: &leaves {mu_0: 0.04, k_a: 1, k_s: 0.4, d: 0.15, b: 0.4}}\n"
            "    - {start: 5, condition: dry}\n    - {start: 9, condition: *leaves}\n")
    s = get_scenario(_write(tmp_path, "alias.yaml", text))
    assert s.schedule.segments[0].condition == s.schedule.segments[2].condition
    assert s.schedule.segments[2].condition.mu_0 == 0.04


def test_messages_stay_short_for_huge_values():
    huge = {"name": "n" * 10**6, "description": ["d"] * 10**5, "rail": {"segments": [{"start": 0, "condition": "dry"}]}}
    for key in ("name", "description"):
        with pytest.raises(ValueError) as err:
            get_scenario({k: v for k, v in huge.items() if k in (key, "rail")})
        assert key in str(err.value) and len(str(err.value)) < 500
    with pytest.raises(ValueError) as err:
        get_scenario("x" * 10**6)
    assert len(str(err.value)) < 500
    with pytest.raises(ValueError) as err:
        get_scenario({"duration": 10**5000, "rail": {"segments": [{"start": 0, "condition": "dry"}]}})
    assert "duration" in str(err.value) and len(str(err.value)) < 500


def test_random_is_accepted_wherever_it_is_listed():
    from railgym.envs.readhesion import ReAdhesionEnv

    assert "random" in list_scenarios()
    a, b = get_scenario("random"), get_scenario("random", rng=0)
    assert a == b and a.seed >= HELD_OUT_SEEDS  # one draw of the training stream, seeded
    c = get_scenario("random", rng=np.random.default_rng(7))
    assert c == get_scenario("random", rng=np.random.default_rng(7)) and c.seed >= HELD_OUT_SEEDS
    assert ScenarioSource("random").random and ReAdhesionEnv(scenario="random").core.source.random
    with pytest.raises(ValueError, match="rng"):
        get_scenario("random", rng="seven")
    for bad in ("random:-1", "random:1.5", "random:" + "9" * 30, "random:\u0661"):
        with pytest.raises(ValueError, match=r"random:N"):
            get_scenario(bad)


def test_env_options_accept_numpy_scalars_and_refuse_look_alikes():
    from railgym.envs.core import EnvConfig

    cfg = EnvConfig(history=np.int64(3), ground_speed_sensor=np.bool_(True), privileged=np.bool_(False),
                    control_period=np.float64(0.01), max_creepage=np.float32(0.5), ukf_kappa=np.int32(2))
    assert cfg.history == 3 and type(cfg.history) is int and cfg.ground_speed_sensor is True
    assert cfg.obs_names == EnvConfig(history=3, ground_speed_sensor=True).obs_names
    for name, bad in [("history", 3.0), ("history", True), ("history", "3"), ("ground_speed_sensor", "yes"),
                      ("ground_speed_sensor", 1), ("privileged", None), ("control_period", "0.01"),
                      ("control_period", np.bool_(True)), ("estimator", np.array(["ekf"])), ("preset", b"paper"),
                      ("max_creepage", 10**400), ("reward", {"traction": "1"}), ("reward", {1: 2, "x": 3})]:
        with pytest.raises(ValueError, match=name):
            EnvConfig(**{name: bad})


def test_misspelt_fields_get_a_suggestion(tmp_path):
    with pytest.raises(ValueError, match=r"bad\.yaml: the document has unknown field\(s\) \['duratoin'\] "
                                         r"\(did you mean 'duration' for 'duratoin'\?\)"):
        get_scenario(_write(tmp_path, "bad.yaml", "duratoin: 5\n" + BASE))
    with pytest.raises(ValueError, match=r"condition has unknown field\(s\) \['mu0'\] \(did you mean 'mu_0'"):
        get_scenario({"rail": {"segments": [{"start": 0, "condition": {"mu0": 0.1}}]}})
    with pytest.raises(ValueError, match=r"the document is missing field\(s\) \['rail'\]"):
        get_scenario({"name": "x"})
