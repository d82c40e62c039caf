"""Every ```python block of README.md runs on its own (a fresh interpreter, nothing from other blocks), the
quick example prints what the README says it prints, and each documentation page's examples run."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FENCE = re.compile(r"^```(\w*)[^\n]*\n(.*?)^```\s*$", re.S | re.M)


def blocks(lang: str) -> list[str]:
    return [body for tag, body in FENCE.findall((ROOT / "README.md").read_text()) if tag == lang]


def run_block(code: str, tmp_path: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT), MPLBACKEND="Agg")
    return subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=600)


def test_readme_has_its_snippets():
    assert len(blocks("python")) >= 3  # quick example, physics API, estimators
    assert blocks("text"), "the quick example's printed output"


@pytest.mark.parametrize("index", range(len(blocks("python"))))
def test_python_block_runs_on_its_own(index, tmp_path):
    proc = run_block(blocks("python")[index], tmp_path)
    assert proc.returncode == 0, f"README python block {index} failed:\n{proc.stderr[-3000:]}"
    assert proc.stdout.strip(), f"README python block {index} prints nothing"


def test_quick_example_prints_what_the_readme_shows(tmp_path):
    """Seeded env and controller: the output is the README's to the last digit, and it is meaningful (the EKF's
    force estimate agrees with the truth, the creepage is left of the adhesion peak)."""
    quick = blocks("python")[0]
    assert "reset(seed=0)" in quick
    proc = run_block(quick, tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.strip() == blocks("text")[0].strip()
    est, truth, peak = map(float, re.search(r"EKF estimate (\S+) N, truth (\S+) N, peak (\S+) N", proc.stdout).groups())
    assert abs(est - truth) < 0.02 * truth and 0.9 * peak < truth <= peak
    xi, xi_peak = map(float, re.search(r"creepage (\S+) \(adhesion peak at (\S+)\)", proc.stdout).groups())
    assert 0.0 < xi < xi_peak


def page_scripts() -> dict[str, str]:
    """Each documentation page's ```python blocks joined in order (a page is read top to bottom)."""
    pages = {}
    for page in sorted((ROOT / "docs").glob("*.md")):
        code = [body for tag, body in FENCE.findall(page.read_text()) if tag == "python"]
        if code:
            pages[page.name] = "\n".join(code)
    return pages


@pytest.mark.parametrize("page", list(page_scripts()))
def test_documentation_page_examples_run(page, tmp_path):
    proc = run_block(page_scripts()[page], tmp_path)
    assert proc.returncode == 0, f"docs/{page} examples failed:\n{proc.stderr[-3000:]}"
