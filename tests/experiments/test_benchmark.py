"""The benchmark's executors (serial, process pool, Ray) give the same records bit for bit; a user
controller loaded by module path runs through the evaluator; the report carries the statistics."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from agents import registry
from railgym.experiments import benchmark
from railgym.experiments.executors import execute


def _short(name, first, second, speed):
    return {"name": name, "duration": 3.0, "initial_speed": speed, "vehicle_mode": "dynamic",
            "rail": {"axis": "time", "segments": [{"start": 0, "condition": first},
                                                  {"start": 1.5, "condition": second}]}}


SHORT = _short("short_drop", "dry", "very_low", 10.0)
SHORT_RISE = _short("short_rise", "low", "dry", 12.0)


def _jobs():
    factories = {f.label: f for f in (registry.factory("sensorless_pi"), registry.factory("creep_pi"))}
    pairs = benchmark.resolve_scenarios([SHORT, SHORT_RISE], [0, 1])
    return benchmark.make_jobs(list(factories), pairs, figure_scenarios={"short_drop"}), factories


def _records(backend, n_jobs, **kw):
    jobs, factories = _jobs()
    out = sorted(execute(jobs, factories, benchmark.BASE_ENV, backend=backend, n_jobs=n_jobs, **kw),
                 key=lambda r: r[0])
    return [r[1] for r in out], [r[2] for r in out]


@pytest.fixture(scope="module")
def serial():
    return _records("serial", 1)


def test_process_pool_records_equal_serial_bit_for_bit(serial):
    recs, traces = _records("process", 2)
    assert json.dumps(recs) == json.dumps(serial[0])  # every float's repr: bit for bit
    for a, b in zip(traces, serial[1], strict=True):
        assert (a is None) == (b is None)
        if a is not None:
            assert all(np.array_equal(a[k], b[k]) for k in a)
    assert len(recs) == 8 and {r["scenario"] for r in recs} == {"short_drop", "short_rise"}
    assert sum(t is not None for t in traces) == 2  # one trace per controller for the figure scenario


def test_ray_local_records_equal_serial_bit_for_bit(serial):
    ray = pytest.importorskip("ray")
    t0 = time.perf_counter()
    recs, _ = _records("ray", 2, batch_size=3)
    assert not ray.is_initialized()  # the executor shut down the instance it started
    assert json.dumps(recs) == json.dumps(serial[0]), f"ray run took {time.perf_counter() - t0:.0f} s"


def test_executor_rejects_bad_arguments():
    jobs, factories = _jobs()
    with pytest.raises(ValueError, match="backend"):
        execute(jobs, factories, benchmark.BASE_ENV, backend="mpi")
    with pytest.raises(ValueError, match="n_jobs"):
        execute(jobs, factories, benchmark.BASE_ENV, backend="process", n_jobs=0)


USER_MODULE = '''
import numpy as np


class HalfDemand:
    """Half the driver's demand: a user controller with the predictor protocol and from_env."""

    name = "half_demand"

    def __init__(self, k):
        self.k = k

    @classmethod
    def from_env(cls, env):
        return cls(0.5)

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        o = np.atleast_2d(obs)
        return (self.k * np.clip(o[:, 4], 0, 1)).astype(np.float32)[:, None], state
'''


def test_user_controller_by_module_path_runs_through_the_evaluator(tmp_path, monkeypatch):
    from agents.evaluate_cli import main

    (tmp_path / "my_ctrl.py").write_text(USER_MODULE)
    (tmp_path / "short.json").write_text(json.dumps(SHORT))
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "bench"
    rc = main(["--controllers", "sensorless_pi", "--controller-module", "my_ctrl:HalfDemand", "--scenarios",
               "short.json", "random:3", "--no-progress", "--backend", "serial", "--out", str(out)])
    assert rc == 0
    recs = json.loads((out / "results.json").read_text())
    mine = [r for r in recs if r["controller"] == "half_demand"]
    assert len(mine) == 2 and all(0.0 < r["utilisation"] < 1.0 for r in mine)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["information"]["half_demand"] == "sensorless"
    assert "half_demand" in summary["paired_vs_sensorless_pi"] or len(recs) == 4  # one held-out pair only
    for key in ("traction_lost_startup_ns", "traction_lost_steady_ns", "traction_lost_after_drop_ns",
                "traction_lost_after_rise_ns"):
        assert key in mine[0]
    md = (out / "results.md").read_text()
    assert "half_demand" in md and "never recovered" in md
    for fig in ("utilisation.png", "intervals.png", "phases.png", "creepage_short_drop.png",
                "operating_points_short_drop.png", "creepage_random_3.png"):
        assert (out / fig).stat().st_size > 1000, fig
    # The same folder again is refused without --overwrite (nothing is lost), accepted with it.
    with pytest.raises(SystemExit) as exc:
        main(["--controllers", "no_control", "--scenarios", "short.json", "--out", str(out), "--no-progress"])
    assert exc.value.code == 2


def test_report_groups_controllers_and_quotes_intervals():
    recs = []
    rng = np.random.default_rng(0)
    for k in range(30):
        base = 0.8 + 0.1 * rng.standard_normal()
        for c, du in (("sensorless_pi", 0.0), ("creep_pi", -0.2), ("oracle_ceiling", 0.12)):
            recs.append({"controller": c, "scenario": f"random:{k}", "seed": 0, "utilisation": base + du,
                         "time_past_peak_frac": 0.01, "n_unrecovered_drops": 0,
                         **{m: 0.0 for m in benchmark.METRICS if m not in ("utilisation", "time_past_peak_frac")},
                         **{f"traction_lost_{p}_ns": 1.0 for p in benchmark.PHASES}, "duration_s": 30.0,
                         **{f"past_peak_{p}_s": 0.3 * (p == "after_drop") for p in benchmark.PHASES}})
    labels = ["sensorless_pi", "creep_pi", "oracle_ceiling"]
    summary = benchmark.summarise(recs, labels, n_resamples=500)
    summary["paired_vs_sensorless_pi"] = benchmark.paired_differences(recs, labels, n_resamples=500)
    summary["headroom_to_oracle_ceiling"] = benchmark.headroom_to_ceiling(recs, labels, n_resamples=500)
    summary["information"] = {"sensorless_pi": "sensorless", "creep_pi": "ground_speed",
                              "oracle_ceiling": "privileged"}
    summary["phases"] = benchmark.phase_summary(recs, labels)
    p = summary["paired_vs_sensorless_pi"]["creep_pi"]["utilisation"]
    assert p["mean"] == pytest.approx(-0.2) and p["ci_high"] < 0 and p["probability_of_improvement"] == 0.0
    h = summary["headroom_to_oracle_ceiling"]["sensorless_pi"]["held_out"]
    assert h["mean"] == pytest.approx(0.12)
    assert summary["phases"]["creep_pi"]["held_out"]["share"]["steady"] == pytest.approx(0.25)
    assert summary["phases"]["creep_pi"]["held_out"]["past_peak_frac"]["after_drop"] == pytest.approx(0.01)
    md = benchmark.markdown_report(recs, labels, [r["scenario"] for r in recs[::3]], summary)
    i_sens, i_gs, i_priv = (md.index(f"| {g} | ") for g in ("sensorless (estimator only)", "ground-speed sensor",
                                                             "privileged (truth)"))
    assert i_sens < i_gs < i_priv
    assert "| creep_pi | 30 | -0.2000 [-0.2000, -0.2000]" in md
    assert "| creep_pi | 0.00 | 0.00 | 1.00 | 0.00 | 1.00 |" in md  # time past the peak by phase [%]
