"""Checkpoints are complete or absent; a run killed at random moments and resumed loses nothing and, where
the algorithm is deterministic, continues bit for bit."""

import io
import os
import pickle
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch

from agents import checkpoints as ck

ROOT = Path(__file__).resolve().parents[2]


def _writer(data: bytes):
    def write(path):
        Path(path).write_bytes(data)

    return write


def test_unit_is_atomic_and_damaged_units_are_skipped(tmp_path):
    ck.write_unit(tmp_path, 10, {"a.bin": _writer(b"x" * 100), "b.bin": _writer(b"y")})
    ck.write_unit(tmp_path, 20, {"a.bin": _writer(b"z" * 100), "b.bin": _writer(b"w")})
    assert [s for s, _ in ck.list_checkpoints(tmp_path)] == [10, 20]
    # A truncated file in the newest unit: it is no longer complete, the earlier one is the newest.
    newest = ck.checkpoint_path(tmp_path, 20)
    (newest / "a.bin").write_bytes(b"z" * 50)
    assert not ck.is_complete(newest)
    assert [s for s, _ in ck.list_checkpoints(tmp_path)] == [10]
    # What a writer killed mid-way leaves (a temporary folder, a unit without manifest) is never listed.
    (tmp_path / "checkpoints" / ".tmp-step_30-123").mkdir()
    (tmp_path / "checkpoints" / "step_40").mkdir()
    assert [s for s, _ in ck.list_checkpoints(tmp_path)] == [10]
    removed = {p.name for p in ck.clean_partial(tmp_path)}
    assert removed == {".tmp-step_30-123", "step_40", "step_20"}
    assert sorted(p.name for p in (tmp_path / "checkpoints").iterdir()) == ["step_10"]


def test_writer_failure_leaves_no_unit(tmp_path):
    def fail(path):
        Path(path).write_bytes(b"partial")
        raise OSError("disk full")

    with pytest.raises(OSError):
        ck.write_unit(tmp_path, 5, {"a.bin": _writer(b"a"), "b.bin": fail})
    assert ck.list_checkpoints(tmp_path) == []
    assert not ck.checkpoint_path(tmp_path, 5).exists()


def test_rng_state_round_trip():
    import random

    ck.set_rng_state(ck.rng_state())
    state = ck.rng_state()
    a = (random.random(), np.random.random(), torch.rand(3))  # noqa: NPY002 - the global streams SB3 uses
    ck.set_rng_state(state)
    b = (random.random(), np.random.random(), torch.rand(3))  # noqa: NPY002
    assert a[0] == b[0] and a[1] == b[1] and torch.equal(a[2], b[2])


# --- kill and resume ---------------------------------------------------------------------------------
N_STEPS = 32
TOTAL = N_STEPS * 64
COMMON = ["--n-envs", "1", "--seed", "5", "--recipe", "residual", "--torch-deterministic", "--no-progress",
          "--hyperparams", f"n_steps:{N_STEPS}", "batch_size:32", "n_epochs:1", "--env-kwargs", "scenario:random",
          "--eval-freq", str(16 * N_STEPS), "--eval-episodes", "1", "--save-freq", str(N_STEPS)]


def _train(args, log):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen([sys.executable, str(ROOT / "train.py"), *args], stdout=log, stderr=subprocess.STDOUT,
                            env=env)


def _policy(unit: Path) -> dict:
    with zipfile.ZipFile(unit / "model.zip" if unit.is_dir() else unit) as z:
        return torch.load(io.BytesIO(z.read("policy.pth")), weights_only=True)


def _norm(unit: Path):
    with open(unit / "vecnormalize.pkl", "rb") as fh:
        return pickle.load(fh)


def _assert_same_unit(a: Path, b: Path) -> None:
    pa, pb = _policy(a), _policy(b)
    assert pa.keys() == pb.keys()
    for k in pa:
        assert torch.equal(pa[k], pb[k]), (a, k)
    na, nb = _norm(a), _norm(b)
    for rms in ("obs_rms", "ret_rms"):
        ra, rb = getattr(na, rms), getattr(nb, rms)
        assert ra.count == rb.count, (a, rms)
        np.testing.assert_array_equal(ra.mean, rb.mean)
        np.testing.assert_array_equal(ra.var, rb.var)


@pytest.mark.slow
def test_sigkill_at_ten_random_moments_loses_nothing(tmp_path):
    ref, run = tmp_path / "ref", tmp_path / "run"
    with open(tmp_path / "ref.log", "w") as log:
        assert _train(["--n-timesteps", str(TOTAL), "--run-dir", str(ref), *COMMON], log).wait(600) == 0
    rng = np.random.default_rng(20261216)
    # Ten kill moments spread over the run: once checkpoint `target` exists, a random fraction of a rollout later.
    targets = N_STEPS * np.sort(rng.choice(np.arange(2, TOTAL // N_STEPS - 1), size=10, replace=False))
    newest, count = 0, 0.0
    args = ["--n-timesteps", str(TOTAL), "--run-dir", str(run), *COMMON]
    for k, target in enumerate(targets):
        with open(tmp_path / f"run{k}.log", "w") as log:
            p = _train(args, log)
            while p.poll() is None and not ck.checkpoint_path(run, target).is_dir():
                time.sleep(0.02)
            time.sleep(float(rng.uniform(0.0, 0.3)))
            assert p.poll() is None, "the run ended before its kill"
            p.send_signal(signal.SIGKILL)
            p.wait(600)
        args = ["--resume", str(run)]
        # Every checkpoint is complete or absent; the newest one never goes back; statistics continue.
        units = ck.list_checkpoints(run)
        complete = {u.name for _, u in units}
        names = {p.name for p in (run / "checkpoints").iterdir()}
        assert all(n in complete or n.startswith(".tmp-") for n in names), names
        assert units[-1][0] >= max(newest, target)
        newest = units[-1][0]
        c = _norm(units[-1][1]).obs_rms.count
        assert c >= count and c == pytest.approx(newest + 1, abs=1e-3)  # one observation per step (+ reset)
        count = c
    if not (run / "status.json").is_file():
        with open(tmp_path / "final.log", "w") as log:
            assert _train(["--resume", str(run)], log).wait(600) == 0
    # Nothing lost and nothing different: every checkpoint of the killed run equals the uninterrupted run's.
    ref_units, run_units = ck.list_checkpoints(ref), ck.list_checkpoints(run)
    assert [s for s, _ in run_units] == [s for s, _ in ref_units] == list(range(N_STEPS, TOTAL + 1, N_STEPS))
    for (_, a), (_, b) in zip(ref_units, run_units, strict=True):
        _assert_same_unit(a, b)
    ea, eb = np.load(ref / "evaluations.npz"), np.load(run / "evaluations.npz")
    assert list(ea["timesteps"]) == list(range(16 * N_STEPS, TOTAL + 1, 16 * N_STEPS))
    for k in ea.files:
        np.testing.assert_array_equal(ea[k], eb[k])
    pa, pb = _policy(ref / "final_model.zip"), _policy(run / "final_model.zip")
    assert all(torch.equal(pa[k], pb[k]) for k in pa)
