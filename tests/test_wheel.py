"""Packaging: one version, and a wheel that works outside the repository.

The slow test builds a wheel from a copy of this tree (setuptools with warnings as errors), installs it
into a fresh virtual environment without touching the network (``--no-deps --no-index``; the installed
dependencies are made visible through ``PYTHONPATH`` by links to every entry of this environment's
site-packages except railgym's own), and runs the ``railgym-evaluate`` console script from an empty
directory. Its ``results.json`` must equal the one ``python evaluate.py`` writes in the clone for the same
job.
"""

from __future__ import annotations

import fnmatch
import json
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

import railgym

tomllib = pytest.importorskip("tomllib" if sys.version_info >= (3, 11) else "tomli")
ROOT = Path(__file__).resolve().parents[1]
JOB = ["--controllers", "no_control", "--scenarios", "paper", "--no-progress"]
OWN = ("railgym", "agents", "__editable__")  # distributions of this project in the dev environment


def _pyproject() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())


def test_the_version_has_one_source():
    project = _pyproject()["project"]
    assert "version" not in project and "version" in project["dynamic"]
    assert _pyproject()["tool"]["setuptools"]["dynamic"]["version"] == {"attr": "railgym.__version__"}
    assert re.fullmatch(r"\d+\.\d+\.\d+", railgym.__version__)
    cff = (ROOT / "CITATION.cff").read_text()
    assert re.search(rf"^version: {re.escape(railgym.__version__)}$", cff, re.M)
    assert re.search(rf"^## {re.escape(railgym.__version__)}$", (ROOT / "CHANGELOG.md").read_text(), re.M)


def test_license_is_an_spdx_expression_with_its_file():
    project = _pyproject()["project"]
    assert project["license"] == "MIT" and project["license-files"] == ["LICENSE"]
    assert (ROOT / "LICENSE").read_text().startswith("MIT License")


def _copy_tree(dst: Path) -> Path:
    skip = shutil.ignore_patterns(".git", ".venv", "out", "logs", "build", "site", "*.egg-info", "__pycache__",
                                  ".pytest_cache", ".ruff_cache")
    shutil.copytree(ROOT, dst, ignore=skip)
    return dst


def _package_data_files() -> list[str]:
    """Files of this tree that the package-data globs of pyproject.toml select (relative paths)."""
    globs = _pyproject()["tool"]["setuptools"]["package-data"]
    found = []
    for package, patterns in globs.items():
        base = ROOT / package
        for path in base.rglob("*"):
            rel = path.relative_to(base).as_posix()
            if path.is_file() and any(fnmatch.fnmatch(rel, p) for p in patterns):
                found.append(f"{package}/{rel}")
    return found


def _dependency_path(dst: Path) -> Path:
    """A folder of links to this environment's site-packages entries, without railgym's own distribution and
    without .pth files (PYTHONPATH entries are not scanned for .pth files anyway)."""
    dst.mkdir()
    for key in ("purelib", "platlib"):
        for entry in Path(sysconfig.get_paths()[key]).iterdir():
            if entry.name.startswith(OWN) or entry.suffix == ".pth" or (dst / entry.name).exists():
                continue
            (dst / entry.name).symlink_to(entry)
    return dst


@pytest.mark.slow
def test_wheel_runs_the_benchmark_outside_the_repository(tmp_path):
    src = _copy_tree(tmp_path / "src")
    dist = tmp_path / "dist"
    # The build backend in this interpreter with warnings as errors: a setuptools deprecation fails the test.
    build = subprocess.run([sys.executable, "-W", "error", "-c",
                            f"from setuptools import build_meta; build_meta.build_wheel({str(dist)!r})"],
                           cwd=src, capture_output=True, text=True)
    assert build.returncode == 0, build.stderr[-3000:]
    (wheel,) = dist.glob("railgym-*.whl")
    assert wheel.name.startswith(f"railgym-{railgym.__version__}-")
    names = set(zipfile.ZipFile(wheel).namelist())
    missing = [f for f in _package_data_files() if f not in names]
    assert not missing, f"package data left out of the wheel: {missing}"
    assert f"railgym-{railgym.__version__}.dist-info/licenses/LICENSE" in names

    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    py = venv / "bin" / "python"
    subprocess.run([str(py), "-m", "pip", "install", "-q", "--no-deps", "--no-index", str(wheel)], check=True,
                   capture_output=True, text=True)
    run = tmp_path / "run"
    run.mkdir()
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "NUMBA_"))}
    env.update(PYTHONPATH=str(_dependency_path(tmp_path / "deps")), XDG_CACHE_HOME=str(tmp_path / "cache"),
               MPLBACKEND="Agg")
    where = subprocess.run([str(py), "-c", "import railgym, agents; print(railgym.__file__, agents.__file__)"],
                           cwd=run, env=env, check=True, capture_output=True, text=True).stdout.split()
    assert all(Path(p).is_relative_to(venv) for p in where), where  # the wheel's copy, not the clone's

    proc = subprocess.run([str(venv / "bin" / "railgym-evaluate"), *JOB], cwd=run, env=env, capture_output=True,
                          text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    installed = json.loads((run / "out" / "benchmark" / "results.json").read_text())
    assert [(r["controller"], r["scenario"], r["seed"]) for r in installed] == [("no_control", "paper", 0)]

    clone = subprocess.run([sys.executable, str(ROOT / "evaluate.py"), *JOB, "--out", str(tmp_path / "clone")],
                           cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert clone.returncode == 0, clone.stderr[-3000:]
    assert installed == json.loads((tmp_path / "clone" / "results.json").read_text())
