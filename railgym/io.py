"""Atomic file writes: a long run never leaves a half-written result behind."""

from __future__ import annotations

import csv
import json
import os
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np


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
