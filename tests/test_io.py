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


# ----------------------------------------------------------------------------------------------------
# Bounded reads of YAML / JSON.
# ----------------------------------------------------------------------------------------------------


def test_yaml_is_read_with_the_yaml_12_core_schema():
    from railgym.io import parse_document

    text = ("a: 1e3\nb: yes\nc: 010\nd: 0x1f\ne: .inf\nf: -.Inf\ng: .nan\nh: 2001-01-01\ni: ~\nj:\nk: True\n"
            "l: 1_000\nm: -1.5\nn: .5\no: off\np: '12'\n")
    d = parse_document(text, "yaml")
    assert d["a"] == 1000.0 and d["b"] == "yes" and d["c"] == 10 and d["d"] == 31
    assert d["e"] == float("inf") and d["f"] == float("-inf") and d["g"] != d["g"]
    assert d["h"] == "2001-01-01" and d["i"] is None and d["j"] is None and d["k"] is True
    assert d["l"] == "1_000" and d["m"] == -1.5 and d["n"] == 0.5 and d["o"] == "off" and d["p"] == "12"
    assert type(d["c"]) is int and type(d["a"]) is float


@pytest.mark.parametrize("fmt, text, match", [
    ("yaml", "a: 1\na: 2\n", "line 2, column 1: duplicate key 'a'"),
    ("json", '{"a": 1, "a": 2}', "duplicate key 'a'"),
    ("yaml", "? [1]\n: 2\n", "a key must be a plain value"),
    ("yaml", "a: &a [*a]\n", "after expanding aliases"),
    ("yaml", "[" * 40 + "]" * 40, "nested deeper than 32 levels"),
    ("json", "[" * 40 + "]" * 40, "nested deeper than 32 levels"),
    ("json", "[" * 100_000 + "]" * 100_000, "nested deeper than 32 levels"),
    ("yaml", "--- 1\n--- 2\n", "expected a single document"),
    ("yaml", "a: \x07\n", "invalid YAML"),
    ("json", '{"a": 1,}', "invalid JSON at line 1"),
    ("yaml", "a: !!binary 'x'\n", "invalid YAML"),
])
def test_parse_errors_are_value_errors_naming_the_document(fmt, text, match):
    from railgym.io import parse_document

    with pytest.raises(ValueError, match="my doc") as err:
        parse_document(text, fmt, where="my doc")
    assert err.match(match) and "\n" not in str(err.value)


def test_alias_expansion_is_bounded_before_anything_is_built():
    import tracemalloc

    from railgym.io import parse_document

    laughs = "a: &a [" + ", ".join(["lol"] * 10) + "]\n" + "".join(
        f"{chr(98 + i)}: &{chr(98 + i)} [" + ", ".join([f"*{chr(97 + i)}"] * 10) + "]\n" for i in range(9))
    tracemalloc.start()
    try:
        with pytest.raises(ValueError, match="expands to more than 100000 values"):
            parse_document(laughs, "yaml")
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 20e6
    assert parse_document("a: &x [1, 2]\nb: *x\n", "yaml") == {"a": [1, 2], "b": [1, 2]}


def test_read_document_refuses_what_is_not_a_small_utf8_file(tmp_path):
    from railgym.io import read_document

    (tmp_path / "a.Yml").write_text("x: 1\n")
    assert read_document(tmp_path / "a.Yml") == {"x": 1}
    (tmp_path / "b.json").write_text('{"x": [1, 2]}')
    assert read_document(str(tmp_path / "b.json"), what="config") == {"x": [1, 2]}
    (tmp_path / "c.yaml").write_text("x: " + "1" * 200 + "\n")
    with pytest.raises(ValueError, match=r"config .*c\.yaml is 204 bytes; at most 100 are read"):
        read_document(tmp_path / "c.yaml", what="config", max_bytes=100)
    (tmp_path / "x.toml").write_text("a = 1\n")
    with pytest.raises(ValueError, match=r"\.toml: the name must end in"):
        read_document(tmp_path / "x.toml")
    with pytest.raises(ValueError, match="must be a path"):
        read_document(3)


def test_read_document_checks_the_file_before_its_name_and_never_blocks(tmp_path):
    import os

    from railgym.io import read_document

    (tmp_path / "folder").mkdir()
    with pytest.raises(ValueError, match=r"folder is a directory, not a file"):
        read_document(tmp_path / "folder")
    with pytest.raises(ValueError, match=r"nothing\.txt does not exist"):
        read_document(tmp_path / "nothing.txt")
    if hasattr(os, "mkfifo"):  # nobody writes to it: a blocking open or read would hang here
        os.mkfifo(tmp_path / "pipe.yaml")
        with pytest.raises(ValueError, match=r"pipe\.yaml is not a regular file"):
            read_document(tmp_path / "pipe.yaml")
    if os.path.exists("/dev/zero"):
        with pytest.raises(ValueError, match=r"the name must end in|not a regular file"):
            read_document("/dev/zero")
    target = tmp_path / "real.yaml"
    target.write_text("a: 1\n")
    (tmp_path / "link.yaml").symlink_to(target)
    assert read_document(tmp_path / "link.yaml") == {"a": 1}
    with pytest.raises(ValueError, match=r"a file name cannot hold a NUL"):
        read_document("a\x00b.yaml")
