"""Training checkpoints as atomic units: complete or absent, never half-written.

A checkpoint ``<run>/checkpoints/step_<N>/`` holds everything a run needs to continue exactly where it
stood after ``N`` environment steps:

| file | content |
|---|---|
| ``model.zip`` | the SB3 model (parameters, optimiser, last observation, episode-info buffer, counters) |
| ``vecnormalize.pkl`` | the VecNormalize statistics (if the run normalises) |
| ``replay_buffer.pkl`` | the replay buffer (off-policy algorithms) |
| ``state.pkl`` | the envs (see below), the callbacks' state and the python / numpy / torch generators |
| ``evaluations.npz`` | the evaluations up to ``N`` |
| ``manifest.json`` | written last: every file's size and SHA-256 |

The envs' state is the railgym VecEnv pickled whole (its per-env generators, pending seeds and the
episodes in progress), the wrappers' own state (the residual base controller's, the episode-metric sums,
VecMonitor's running returns and lengths) and VecNormalize's running discounted returns; the callbacks'
state is the evaluations so far, the best score and the last evaluation and checkpoint steps.

The unit is written into a hidden temporary folder, flushed, and renamed into place with ``os.replace``:
a reader sees either no ``step_<N>`` or a complete one. :func:`list_checkpoints` verifies the manifest
(so a unit damaged after the fact is skipped too) and :func:`clean_partial` removes what a killed writer
left behind.
"""

from __future__ import annotations

import hashlib
import json
import os
import pickle
import random
import re
import shutil
from pathlib import Path

import numpy as np

CKPT_DIR = "checkpoints"
_NAME = re.compile(r"step_(\d+)")
_TMP_PREFIX = ".tmp-step_"
MANIFEST = "manifest.json"


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:  # pragma: no cover - platforms without directory descriptors
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover
        pass
    finally:
        os.close(fd)


def checkpoint_path(run_dir: Path, steps: int) -> Path:
    return Path(run_dir) / CKPT_DIR / f"step_{int(steps)}"


def is_complete(unit: Path) -> bool:
    """True when ``unit`` has a manifest and every file it lists with the listed size and hash."""
    man = Path(unit) / MANIFEST
    try:
        files = json.loads(man.read_text())["files"]
    except (OSError, ValueError, KeyError, TypeError):
        return False
    for name, entry in files.items():
        p = Path(unit) / name
        try:
            if p.stat().st_size != entry["size"] or _sha256(p) != entry["sha256"]:
                return False
        except (OSError, KeyError, TypeError):
            return False
    return True


def list_checkpoints(run_dir: Path) -> list[tuple[int, Path]]:
    """The complete checkpoints of a run as ``(steps, folder)``, oldest first."""
    root = Path(run_dir) / CKPT_DIR
    if not root.is_dir():
        return []
    out = []
    for p in root.iterdir():
        m = _NAME.fullmatch(p.name)
        if m and p.is_dir() and is_complete(p):
            out.append((int(m.group(1)), p))
    return sorted(out)


def clean_partial(run_dir: Path) -> list[Path]:
    """Remove temporary folders and incomplete units left by a killed writer; returns what was removed."""
    root = Path(run_dir) / CKPT_DIR
    removed = []
    if not root.is_dir():
        return removed
    for p in root.iterdir():
        partial = p.name.startswith(_TMP_PREFIX) or (_NAME.fullmatch(p.name) and not is_complete(p))
        if partial and p.is_dir():
            shutil.rmtree(p, ignore_errors=True)
            removed.append(p)
    return removed


def write_unit(run_dir: Path, steps: int, writers: dict) -> Path:
    """Write one checkpoint atomically. ``writers`` maps a file name to ``fn(path)`` that writes it."""
    root = Path(run_dir) / CKPT_DIR
    root.mkdir(parents=True, exist_ok=True)
    final = checkpoint_path(run_dir, steps)
    if final.exists():
        if is_complete(final):
            return final
        shutil.rmtree(final)
    tmp = root / f"{_TMP_PREFIX}{int(steps)}-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    files = {}
    for name, write in writers.items():
        path = tmp / name
        write(path)
        with open(path, "rb") as fh:
            os.fsync(fh.fileno())
        files[name] = {"size": path.stat().st_size, "sha256": _sha256(path)}
    with open(tmp / MANIFEST, "w") as fh:
        json.dump({"steps": int(steps), "files": files}, fh, indent=1)
        fh.flush()
        os.fsync(fh.fileno())
    _fsync_dir(tmp)
    os.replace(tmp, final)
    _fsync_dir(root)
    return final


def atomic_copy(src: Path, dst: Path) -> None:
    """Copy ``src`` to ``dst`` through a temporary file and ``os.replace``."""
    dst = Path(dst)
    tmp = dst.with_name(f".{dst.name}.{os.getpid()}.tmp")
    shutil.copyfile(src, tmp)
    with open(tmp, "rb") as fh:
        os.fsync(fh.fileno())
    os.replace(tmp, dst)


def atomic_save(dst: Path, write) -> None:
    """``write(tmp_path)`` then ``os.replace`` onto ``dst`` (``write`` must write exactly that path)."""
    dst = Path(dst)
    tmp = dst.with_name(f".{dst.name}.{os.getpid()}.tmp{dst.suffix}")
    write(tmp)
    with open(tmp, "rb") as fh:
        os.fsync(fh.fileno())
    os.replace(tmp, dst)


# --- generators ---------------------------------------------------------------------------------------
def rng_state() -> dict:
    """The python, numpy (legacy global) and torch generator states."""
    import torch

    # SB3 draws from numpy's legacy global generator (minibatch permutations): it is part of the state.
    return {"python": random.getstate(), "numpy": np.random.get_state(),  # noqa: NPY002
            "torch": torch.get_rng_state()}


def set_rng_state(state: dict) -> None:
    import torch

    random.setstate(state["python"])
    np.random.set_state(state["numpy"])  # noqa: NPY002
    torch.set_rng_state(state["torch"])


def dump_pickle(obj):
    def write(path: Path) -> None:
        with open(path, "wb") as fh:
            pickle.dump(obj, fh, protocol=pickle.HIGHEST_PROTOCOL)

    return write


def load_pickle(path: Path):
    with open(path, "rb") as fh:
        return pickle.load(fh)
