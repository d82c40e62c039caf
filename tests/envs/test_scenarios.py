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
