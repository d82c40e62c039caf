"""The seeds runner: seeds in parallel train the same models as the same seeds one by one (locally and,
where Ray is installed, on Ray Tune); the Optuna search (where optuna is installed) keeps its study."""

import importlib
import io
import json
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pytest
import torch

from agents.sweep import strip_options

ROOT = Path(__file__).resolve().parents[2]
TINY = ["--recipe", "plain", "--n-envs", "1", "--n-timesteps", "128", "--hyperparams", "n_steps:64", "batch_size:32",
        "n_epochs:1", "--env-kwargs", "scenario:dry", "--eval-freq", "0", "--save-freq", "64", "--no-progress"]


def _has(module: str) -> bool:
    try:
        importlib.import_module(module)
    except ImportError:
        return False
    return True


def run(args, cwd):
    return subprocess.run([sys.executable, str(ROOT / "train.py"), *args], cwd=cwd, capture_output=True, text=True,
                          timeout=900)


def _params(path: Path) -> dict:
    with zipfile.ZipFile(path) as z:
        return torch.load(io.BytesIO(z.read("policy.pth")), weights_only=True)


def _final(sweep: Path, seed: int) -> Path:
    return sweep / f"seed_{seed}" / "final_model.zip"


def _same(a: Path, b: Path) -> bool:
    pa, pb = _params(a), _params(b)
    return pa.keys() == pb.keys() and all(torch.equal(pa[k], pb[k]) for k in pa)


def test_strip_options_removes_the_sweeps_own():
    argv = ["--seeds", "0", "1", "2", "--jobs=2", "--algo", "ppo", "--run-dir", "x", "--hyperparams", "a:1"]
    assert strip_options(argv) == ["--algo", "ppo", "--hyperparams", "a:1"]


@pytest.mark.slow
def test_parallel_seeds_equal_sequential_seeds(tmp_path):
    p = run(["--seeds", "1", "2", "--jobs", "2", "--run-dir", str(tmp_path / "par"), *TINY], tmp_path)
    assert p.returncode == 0, p.stderr[-3000:]
    assert "seed 1: ok" in p.stdout and "seed 2: ok" in p.stdout
    p = run(["--seeds", "1", "2", "--jobs", "1", "--run-dir", str(tmp_path / "seq"), *TINY], tmp_path)
    assert p.returncode == 0, p.stderr[-3000:]
    for s in (1, 2):
        assert _same(_final(tmp_path / "par", s), _final(tmp_path / "seq", s))
    assert not _same(_final(tmp_path / "par", 1), _final(tmp_path / "par", 2))
    summary = json.loads((tmp_path / "par" / "sweep.json").read_text())
    assert {k: v["returncode"] for k, v in summary["seeds"].items()} == {"1": 0, "2": 0}
    # The same sweep again: every seed is complete, nothing is retrained.
    before = (tmp_path / "seq" / "seed_1" / "final_model.zip").read_bytes()
    p = run(["--seeds", "1", "2", "--run-dir", str(tmp_path / "seq"), *TINY], tmp_path)
    assert p.returncode == 0 and p.stdout.count("already complete") == 2, p.stdout + p.stderr[-2000:]
    assert (tmp_path / "seq" / "seed_1" / "final_model.zip").read_bytes() == before



@pytest.mark.slow
def test_a_crashing_seed_fails_alone(tmp_path):
    """A seed whose run raises (here: its folder's config.yml is not YAML) reports exit code 1 with its
    traceback; the other seed trains to the end, and the sweep's own exit code says one failed."""
    (tmp_path / "sweep" / "seed_2").mkdir(parents=True)
    (tmp_path / "sweep" / "seed_2" / "config.yml").write_text("algo: [unclosed\n")
    p = run(["--seeds", "1", "2", "--jobs", "2", "--run-dir", str(tmp_path / "sweep"), *TINY], tmp_path)
    assert p.returncode == 1, p.stdout + p.stderr[-2000:]
    assert "seed 1: ok" in p.stdout and "seed 2: failed (exit code 1)" in p.stdout
    assert "Traceback" in p.stderr
    assert _final(tmp_path / "sweep", 1).is_file() and not _final(tmp_path / "sweep", 2).exists()

@pytest.mark.slow
@pytest.mark.skipif(not _has("ray.tune"), reason="Ray Tune is not installed (railgym[distributed])")
def test_ray_seeds_equal_local_seeds(tmp_path):
    p = run(["--seeds", "1", "2", "--backend", "ray", "--jobs", "2", "--run-dir", str(tmp_path / "ray"), *TINY],
            tmp_path)
    assert p.returncode == 0, p.stderr[-3000:]
    p = run(["--seeds", "1", "2", "--run-dir", str(tmp_path / "loc"), *TINY], tmp_path)
    assert p.returncode == 0, p.stderr[-3000:]
    for s in (1, 2):
        assert _same(_final(tmp_path / "ray", s), _final(tmp_path / "loc", s))


@pytest.mark.slow
@pytest.mark.skipif(not _has("optuna"), reason="optuna is not installed (railgym[optimize])")
def test_optuna_search_keeps_its_study(tmp_path):
    import optuna

    storage = f"sqlite:///{tmp_path / 'study.db'}"
    tiny = [a if a != "0" else "64" for a in TINY]  # evaluate once (the trials' score)
    p = run(["--optimize", "2", "--storage", storage, "--run-dir", str(tmp_path / "opt"), "--eval-episodes", "1",
             *tiny], tmp_path)
    assert p.returncode == 0, p.stderr[-3000:]
    study = optuna.load_study(study_name="opt", storage=storage)
    done = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    assert len(done) == 2 and all("utilisation" in t.user_attrs for t in done)
    assert {"learning_rate", "n_epochs", "gae_lambda", "clip_range"} <= set(done[0].params)
    assert "best trial" in p.stdout


def _stat(stat: Path) -> list[str] | None:
    """A /proc/<pid>/stat's fields after the command name (state, parent pid, ...); None once it is gone."""
    try:
        return stat.read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None


def _children(pid: int) -> list[int]:
    """The live processes whose parent is ``pid`` (Linux /proc)."""
    return [int(s.parent.name) for s in Path("/proc").glob("[0-9]*/stat")
            if (f := _stat(s)) is not None and int(f[1]) == pid and f[0] != "Z"]


def _alive(pid: int) -> bool:
    f = _stat(Path(f"/proc/{pid}/stat"))
    return f is not None and f[0] != "Z"


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/stat").is_file(), reason="needs Linux /proc to find the workers")
def test_a_killed_sweep_stops_its_seeds(tmp_path):
    long = [a if a != "128" else "1000000" for a in TINY]
    sweep = tmp_path / "sweep"
    p = subprocess.Popen([sys.executable, str(ROOT / "train.py"), "--seeds", "1", "2", "--jobs", "2", "--run-dir",
                          str(sweep), *long], cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 300
        while not all((sweep / f"seed_{s}" / "checkpoints").is_dir() for s in (1, 2)):
            assert p.poll() is None and time.monotonic() < deadline, "the seeds did not start"
            time.sleep(0.5)
        workers = _children(p.pid)
        assert len(workers) >= 2
        p.send_signal(signal.SIGTERM)
        assert p.wait(timeout=60) != 0
        deadline = time.monotonic() + 60
        while any(_alive(w) for w in workers) and time.monotonic() < deadline:
            time.sleep(0.5)
        assert not any(_alive(w) for w in workers), "a seed kept training after its sweep was killed"
    finally:
        if p.poll() is None:
            p.kill()
