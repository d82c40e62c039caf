"""Atomic writers: complete files, the usual permissions, nothing left behind on failure."""

import os
import stat

import pytest

from railgym.io import write_csv_columns, write_json, write_text


def test_written_files_have_the_default_mode(tmp_path):
    umask = os.umask(0o022)
    try:
        p = write_text(tmp_path / "a.txt", "hello")
        q = write_json(tmp_path / "b.json", {"x": 1.0, "nan": float("nan")})
    finally:
        os.umask(umask)
    assert p.read_text() == "hello"
    assert q.read_text().replace(" ", "").replace("\n", "") == '{"x":1.0,"nan":null}'
    assert stat.S_IMODE(p.stat().st_mode) == 0o644 and stat.S_IMODE(q.stat().st_mode) == 0o644


def test_failed_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path):
    from railgym.io import _atomic_write

    target = write_text(tmp_path / "c.txt", "old")

    def crash(fh):
        fh.write("half of the new conte")
        raise RuntimeError("disk gone")

    with pytest.raises(RuntimeError, match="disk gone"):
        _atomic_write(target, crash)
    assert target.read_text() == "old" and [p.name for p in tmp_path.iterdir()] == ["c.txt"]
    with pytest.raises(ValueError, match="lengths"):
        write_csv_columns(tmp_path / "d.csv", {"a": [1, 2], "b": [1]})
    assert not (tmp_path / "d.csv").exists()
