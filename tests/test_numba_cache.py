"""numba's cache folder keyed on railgym's source, and the one-line notice before the first compile."""

from __future__ import annotations

import io
import os
import subprocess
import sys
from pathlib import Path

import numba
import pytest

from railgym import _numba_cache as nc


@pytest.fixture
def fresh_notice(monkeypatch, tmp_path):
    """An empty cache folder and a process that has not printed the notice yet."""
    monkeypatch.setattr(numba.config, "CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr(nc, "_notified", False)
    return tmp_path / "cache"


def test_notice_is_one_line_on_an_empty_cache_and_only_once(fresh_notice):
    out = io.StringIO()
    assert nc.first_run_notice(out) is True
    assert out.getvalue() == "railgym: compiling kernels (about 30 s, once per install)\n"
    assert nc.first_run_notice(out) is False  # once per process
    assert out.getvalue().count("\n") == 1


def test_no_notice_once_a_kernel_is_cached(fresh_notice):
    kernel = fresh_notice / "physics_0123" / "plant.kernel-10.py311.1.nbc"
    kernel.parent.mkdir(parents=True)
    (fresh_notice / "physics_0123" / "plant.kernel-10.py311.nbi").write_bytes(b"")
    out = io.StringIO()
    assert nc.first_run_notice(out) is True  # an index without compiled code is not a compiled kernel
    nc._notified = False
    kernel.write_bytes(b"\0")
    assert nc.has_compiled_kernels() and nc.first_run_notice(out) is False


def test_default_stream_is_stderr(fresh_notice, capsys):
    assert nc.first_run_notice()
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err == nc.NOTICE + "\n"


def test_source_key_changes_with_any_source_file_and_only_with_source(tmp_path):
    pkg = tmp_path / "pkg"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "a.py").write_text("x = 1\n")
    (pkg / "sub" / "b.py").write_text("y = 2\n")
    key = nc.source_key(pkg)
    assert len(key) == 16 and int(key, 16) >= 0
    (pkg / "notes.txt").write_text("not source")
    assert nc.source_key(pkg) == key
    (pkg / "sub" / "b.py").write_text("y = 3\n")
    assert nc.source_key(pkg) != key
    (pkg / "sub" / "b.py").write_text("y = 2\n")
    assert nc.source_key(pkg) == key
    (pkg / "sub" / "b.py").rename(pkg / "b.py")  # same content, another module: another key
    assert nc.source_key(pkg) != key


def test_import_points_numba_at_the_keyed_folder_unless_the_user_set_one(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env.update(XDG_CACHE_HOME=str(tmp_path), PYTHONPATH=str(Path(nc.__file__).parents[1]))
    code = "import numba, railgym; print(numba.config.CACHE_DIR)"
    got = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert Path(got.stdout.strip()) == tmp_path / "railgym" / "numba" / nc.source_key()
    env["NUMBA_CACHE_DIR"] = str(tmp_path / "mine")
    got = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert Path(got.stdout.strip()) == tmp_path / "mine"
