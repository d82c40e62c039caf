"""Atomic file writes and bounded reads of YAML/JSON documents.

Writes (``write_json``, ``write_text``, ``write_csv_*``, ``save_figure``) go to a temporary file in the
target's folder and are renamed into place: a long run never leaves a half-written result behind.

:func:`read_document` reads a user's YAML or JSON file so that no file can exhaust the machine or produce an
unreadable error: the file must be a regular UTF-8 file of at most ``max_bytes``, its nesting at most
``max_depth`` levels, and its node count *after* expanding YAML aliases (``*name`` references to an
``&name`` anchor) at most ``max_nodes`` (a few aliases for reuse are fine; a "billion laughs" document is
refused before anything is expanded). YAML is read with the YAML 1.2 core schema: only ``true``/``false``
are booleans (``yes``, ``on`` stay strings), ``1e3`` is a number, dates stay strings, duplicate keys are
errors. Every error is a ``ValueError`` naming the file (and, for syntax errors, the line).
"""

from __future__ import annotations

import csv
import json
import os
import re
import stat
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import yaml

from railgym._validation import short_path, short_repr, short_text


def _default_mode() -> int:
    """The mode a plain ``open(..., "w")`` would give (mkstemp's own is 0600)."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


def _atomic_write(path: Path, write) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", newline="") as fh:
            write(fh)
        os.chmod(tmp, _default_mode())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if np.isfinite(v) else None
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


def write_json(path, data) -> Path:
    return _atomic_write(Path(path), lambda fh: json.dump(_jsonable(data), fh, indent=2))


def write_text(path, text: str) -> Path:
    return _atomic_write(Path(path), lambda fh: fh.write(text))


def write_csv_columns(path, columns: Mapping[str, Sequence]) -> Path:
    """Write equal-length columns as CSV (header = the keys)."""
    names = list(columns)
    arrays = [np.asarray(columns[n]) for n in names]
    n = {a.shape[0] for a in arrays}
    if len(n) > 1:
        raise ValueError(f"write_csv_columns: columns have different lengths {sorted(n)}")

    def write(fh):
        w = csv.writer(fh)
        w.writerow(names)
        for row in zip(*arrays, strict=True):
            w.writerow([f"{float(v):.9g}" if np.issubdtype(type(v), np.number) else v for v in row])

    return _atomic_write(Path(path), write)


def write_csv_records(path, records: Sequence[Mapping]) -> Path:
    keys: list[str] = []
    for r in records:
        for k in r:
            if k not in keys:
                keys.append(k)

    def write(fh):
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        for r in records:
            w.writerow({k: r.get(k, "") for k in keys})

    return _atomic_write(Path(path), write)


def save_figure(fig, path) -> Path:
    """Save a matplotlib figure atomically (PNG)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".png", dir=path.parent)
    os.close(fd)
    try:
        fig.savefig(tmp, dpi=110, bbox_inches="tight")
        os.chmod(tmp, _default_mode())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


# ----------------------------------------------------------------------------------------------------
# Bounded reads.
# ----------------------------------------------------------------------------------------------------

MAX_DOCUMENT_BYTES = 1 << 20  # 1 MiB
MAX_DOCUMENT_DEPTH = 32
MAX_DOCUMENT_NODES = 100_000  # after alias expansion
MAX_NUMBER_CHARS = 400  # a longer numeric literal is refused (any float beyond ~309 digits is infinite)
YAML_SUFFIXES = (".yaml", ".yml")
JSON_SUFFIXES = (".json",)


try:  # libyaml's parser when available (fast); same schema and checks either way
    from yaml import CParser as _Parser

    def _init_parser(loader, text):
        _Parser.__init__(loader, text)
except ImportError:  # pragma: no cover - PyYAML built without libyaml
    from yaml.composer import Composer
    from yaml.parser import Parser
    from yaml.reader import Reader
    from yaml.scanner import Scanner

    class _Parser(Reader, Scanner, Parser, Composer):  # type: ignore[no-redef]
        pass

    def _init_parser(loader, text):
        Reader.__init__(loader, text)
        Scanner.__init__(loader)
        Parser.__init__(loader)
        Composer.__init__(loader)


class _Loader(_Parser, yaml.constructor.SafeConstructor, yaml.resolver.BaseResolver):
    """PyYAML's safe loader restricted to the YAML 1.2 core schema, refusing duplicate keys."""

    yaml_implicit_resolvers: dict = {}
    yaml_constructors = dict(yaml.constructor.SafeConstructor.yaml_constructors)

    def __init__(self, text: str):
        _init_parser(self, text)
        yaml.constructor.SafeConstructor.__init__(self)
        yaml.resolver.BaseResolver.__init__(self)

    def construct_mapping(self, node, deep=False):
        if not isinstance(node, yaml.MappingNode):
            raise yaml.constructor.ConstructorError(None, None, f"expected a mapping, found {node.id}",
                                                    node.start_mark)
        out = {}
        for key_node, value_node in node.value:
            key = self.construct_object(key_node, deep=deep)
            try:
                hash(key)
            except TypeError:
                raise yaml.constructor.ConstructorError("while reading a mapping", node.start_mark,
                                                        "a key must be a plain value, not a list or mapping",
                                                        key_node.start_mark) from None
            if key in out:
                raise yaml.constructor.ConstructorError("while reading a mapping", node.start_mark,
                                                        f"duplicate key {short_repr(key)}", key_node.start_mark)
            out[key] = self.construct_object(value_node, deep=deep)
        return out

    def _number_literal(self, node) -> str:
        value = self.construct_scalar(node)
        if len(value) > MAX_NUMBER_CHARS:
            raise yaml.constructor.ConstructorError(None, None, f"a number of more than {MAX_NUMBER_CHARS} "
                                                    "characters", node.start_mark)
        return value

    def construct_yaml_int(self, node):
        value = self._number_literal(node).replace("_", "")
        if value[:2] in ("0o", "0x"):
            return int(value[2:], 8 if value[1] == "o" else 16)
        return int(value)

    def construct_yaml_float(self, node):
        value = self._number_literal(node).lower().replace("_", "")
        if value.endswith(".inf"):
            return float("-inf") if value[0] == "-" else float("inf")
        if value.endswith(".nan"):
            return float("nan")
        return float(value)

    def construct_yaml_bool(self, node):
        return self.construct_scalar(node).lower() == "true"


_Loader.add_constructor("tag:yaml.org,2002:int", _Loader.construct_yaml_int)
_Loader.add_constructor("tag:yaml.org,2002:float", _Loader.construct_yaml_float)
_Loader.add_constructor("tag:yaml.org,2002:bool", _Loader.construct_yaml_bool)
# The YAML 1.2 core schema (https://yaml.org/spec/1.2.2/#1032-tag-resolution); int before float.
_Loader.add_implicit_resolver("tag:yaml.org,2002:null", re.compile(r"^(?:~|null|Null|NULL|)$"),
                              ["~", "n", "N", ""])
_Loader.add_implicit_resolver("tag:yaml.org,2002:bool", re.compile(r"^(?:true|True|TRUE|false|False|FALSE)$"),
                              list("tTfF"))
_Loader.add_implicit_resolver("tag:yaml.org,2002:int", re.compile(r"^(?:[-+]?[0-9]+|0o[0-7]+|0x[0-9a-fA-F]+)$"),
                              list("-+0123456789"))
_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^(?:[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?"
               r"|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$"),
    list("-+0123456789."))


def _yaml_prescan(text: str, max_depth: int, max_nodes: int) -> None:
    """Walk the event stream (no recursion, nothing built) and refuse deep or oversized documents."""
    loader = _Loader(text)
    try:
        depth = events = 0
        while loader.check_event():
            event = loader.get_event()
            events += 1
            if isinstance(event, (yaml.MappingStartEvent, yaml.SequenceStartEvent)):
                depth += 1
                if depth > max_depth:
                    raise _Refused(f"nested deeper than {max_depth} levels (line {event.start_mark.line + 1})")
            elif isinstance(event, (yaml.MappingEndEvent, yaml.SequenceEndEvent)):
                depth -= 1
            if events > 2 * max_nodes + 8:
                raise _Refused(f"more than {max_nodes} values")
    finally:
        loader.dispose()


def _check_tree(root, children, max_depth: int, max_nodes: int, too_many: str, too_deep: str) -> None:
    """Walk a tree (without recursion) from ``root``, ``children(node)`` giving a node's children, and refuse it
    with ``too_many`` past ``max_nodes`` nodes or ``too_deep`` past ``max_depth`` levels."""
    stack = [(root, 1)]
    count = 0
    while stack:
        node, depth = stack.pop()
        count += 1
        if count > max_nodes:
            raise _Refused(too_many)
        if depth > max_depth:
            raise _Refused(too_deep)
        stack.extend((child, depth + 1) for child in children(node))


def _yaml_children(node):
    if isinstance(node, yaml.SequenceNode):
        return node.value
    if isinstance(node, yaml.MappingNode):
        return [item for pair in node.value for item in pair]
    return ()


def _json_children(value):
    if isinstance(value, list):
        return value
    if isinstance(value, dict):
        return value.values()
    return ()


def _yaml_check_graph(root, max_depth: int, max_nodes: int) -> None:
    """Count the nodes of the composed graph as construction would expand them (aliases included)."""
    _check_tree(root, _yaml_children, max_depth, max_nodes,
                f"expands to more than {max_nodes} values (aliases: *name references to &name anchors)",
                f"nested deeper than {max_depth} levels after expanding aliases")


def _json_check(data, max_depth: int, max_nodes: int) -> None:
    _check_tree(data, _json_children, max_depth, max_nodes, f"more than {max_nodes} values",
                f"nested deeper than {max_depth} levels")


class _Refused(Exception):
    pass


def _json_pairs(pairs):
    out = {}
    for k, v in pairs:
        if k in out:
            raise _Refused(f"duplicate key {short_repr(k)}")
        out[k] = v
    return out


def _json_int(text: str) -> int:
    if len(text) > MAX_NUMBER_CHARS:
        raise _Refused(f"a number of more than {MAX_NUMBER_CHARS} characters")
    return int(text)


def _json_float(text: str) -> float:
    if len(text) > MAX_NUMBER_CHARS:
        raise _Refused(f"a number of more than {MAX_NUMBER_CHARS} characters")
    return float(text)


def _yaml_message(exc: yaml.YAMLError) -> str:
    """`` at line L, column C: problem (context)`` on one line."""
    mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
    problem = getattr(exc, "problem", None)
    if mark is None or problem is None:  # e.g. a reader error (a special character)
        return ": " + short_text(" ".join(str(exc).split()), 400)
    context = getattr(exc, "context", None)
    return (f" at line {mark.line + 1}, column {mark.column + 1}: {short_text(problem, 200)}"
            + (f" ({short_text(context, 100)})" if context else ""))


def parse_document(text: str, fmt: str, *, max_depth: int = MAX_DOCUMENT_DEPTH,
                   max_nodes: int = MAX_DOCUMENT_NODES, where: str = "document"):
    """Parse YAML (``fmt="yaml"``) or JSON (``fmt="json"``) text within the limits of :func:`read_document`."""
    if fmt not in ("yaml", "json"):
        raise ValueError(f"parse_document: fmt must be 'yaml' or 'json', got {short_repr(fmt)}")
    if not isinstance(text, str):
        raise ValueError(f"{where}: expected text (str), got {type(text).__name__}")
    try:
        if fmt == "json":
            try:
                data = json.loads(text, object_pairs_hook=_json_pairs, parse_int=_json_int, parse_float=_json_float)
            except RecursionError:
                raise _Refused(f"nested deeper than {max_depth} levels") from None
            _json_check(data, max_depth, max_nodes)
            return data
        _yaml_prescan(text, max_depth, max_nodes)
        loader = _Loader(text)
        try:
            node = loader.get_single_node()
            if node is None:
                return None
            _yaml_check_graph(node, max_depth, max_nodes)
            return loader.construct_document(node)
        finally:
            loader.dispose()
    except _Refused as exc:
        raise ValueError(f"{where}: refused: {exc}") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"{where}: invalid JSON at line {exc.lineno}, column {exc.colno}: {exc.msg}") from None
    except yaml.YAMLError as exc:
        raise ValueError(f"{where}: invalid YAML{_yaml_message(exc)}") from None
    except (ValueError, OverflowError) as exc:  # a number the parser could not convert
        raise ValueError(f"{where}: invalid value: {short_text(str(exc), 600)}") from None


_BOMS = ((b"\x00\x00\xfe\xff", "UTF-32"), (b"\xff\xfe\x00\x00", "UTF-32"), (b"\xfe\xff", "UTF-16"),
         (b"\xff\xfe", "UTF-16"))


def read_document(path, *, what: str = "file", max_bytes: int = MAX_DOCUMENT_BYTES,
                  max_depth: int = MAX_DOCUMENT_DEPTH, max_nodes: int = MAX_DOCUMENT_NODES):
    """Read a YAML (``.yaml``, ``.yml``) or JSON (``.json``) file, any letter case of the suffix.

    Returns the parsed value (dicts, lists, str, int, float, bool, None). Raises ``ValueError`` naming
    ``what`` and the file if it is missing, a directory or not a regular file, unreadable, larger than
    ``max_bytes``, not UTF-8 text (binary, UTF-16/32), syntactically invalid, or beyond the depth and
    node limits (see the module doc).
    """
    if not isinstance(path, (str, os.PathLike)):
        raise ValueError(f"{what} must be a path (str or os.PathLike), got {type(path).__name__}")
    path = Path(path).expanduser()
    where = f"{what} {short_path(path)}"
    if "\x00" in str(path):
        raise ValueError(f"{where}: a file name cannot hold a NUL character")
    try:
        if not path.exists():
            raise ValueError(f"{where} does not exist")
        if path.is_dir():
            raise ValueError(f"{where} is a directory, not a file")
        suffix = path.suffix.lower()
        if suffix not in YAML_SUFFIXES + JSON_SUFFIXES:
            raise ValueError(f"{where}: the name must end in .yaml, .yml or .json (any case), got "
                             f"{short_repr(path.suffix or 'no suffix')}")
        # Opened without blocking and checked on the open file: a FIFO or device is refused, never read.
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
        with os.fdopen(fd, "rb") as fh:
            info = os.fstat(fh.fileno())
            if not stat.S_ISREG(info.st_mode):
                raise ValueError(f"{where} is not a regular file")
            if info.st_size > max_bytes:
                raise ValueError(f"{where} is {info.st_size} bytes; at most {max_bytes} are read")
            raw = fh.read(max_bytes + 1)
    except OSError as exc:
        raise ValueError(f"{where} cannot be read: {exc.strerror or exc}") from None
    if len(raw) > max_bytes:
        raise ValueError(f"{where} is larger than {max_bytes} bytes")
    for bom, name in _BOMS:
        if raw.startswith(bom):
            raise ValueError(f"{where} is {name} text; save it as UTF-8")
    if b"\x00" in raw:
        raise ValueError(f"{where} holds NUL bytes: a binary file or UTF-16/32 text, not UTF-8 text")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{where} is not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset {exc.start})") from None
    fmt = "json" if path.suffix.lower() in JSON_SUFFIXES else "yaml"
    return parse_document(text, fmt, max_depth=max_depth, max_nodes=max_nodes, where=where)
