"""Where the benchmark's episodes run: one after another, over local processes, or on a Ray cluster.

An episode job is (controller label, scenario, seed). Jobs travel in batches (:func:`make_batches`): up to
``batch_size`` jobs of one controller, which a worker runs in lockstep on one
:class:`railgym.envs.vector.ReAdhesionVectorEnv` (:func:`railgym.evaluation.run_episodes`: one batched
``predict`` and one compiled step per control step for the whole batch), or one after another on a single
env for a controller that is not batch invariant (:func:`railgym.evaluation.batch_invariant`). Every
backend runs the same function (:func:`run_batch`): it builds (once per worker process and controller) the
env from the benchmark's base options plus the controller's own and the controller from its factory. An
episode depends only on its job, not on its batch, its worker or its backend, so every backend gives the
records of a serial run bit for bit, whatever the order in which the batches complete.

* ``serial``: in this process.
* ``process``: a local pool of ``jobs`` worker processes (forked from a parent that has compiled the
  kernels, so that no worker compiles).
* ``ray``: the same batches as Ray tasks (``pip install "railgym[distributed]"``), on a local instance or
  on a cluster (``address="auto"`` after ``ray start --head``). Controller factories travel through Ray's
  object store (a policy's files are carried inside its factory); each worker process sets up numba's
  kernels once under a file lock, so that the workers of one node do not compile them side by side.
"""

from __future__ import annotations

import os
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

BACKENDS = ("serial", "process", "ray")
BATCH_SIZE = 32  # episodes per batch: 0.40 s per episode against 1.79 s alone (sensorless PI; bench_evaluate.py)


@dataclass(frozen=True)
class EpisodeJob:
    """One episode: ``controller`` (a factory's label), ``scenario`` (a Scenario object), ``seed``, and whether
    its per-step trace is returned (for figures)."""

    index: int
    controller: str
    scenario: object
    seed: int
    keep_trace: bool = False


_WORKER: dict = {"factories": None, "base_env": None, "built": {}, "vectors": {}}


def _init_worker(factories: dict, base_env: dict) -> None:
    _WORKER["factories"] = factories
    _WORKER["base_env"] = base_env
    _WORKER["built"] = {}
    _WORKER["vectors"] = {}
    try:  # one thread per worker: the workers are the parallelism
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover - torch is only needed for SB3 policies
        pass


def _options(label: str) -> dict:
    return {**_WORKER["base_env"], **dict(_WORKER["factories"][label].env_kwargs)}


def _built(label: str):
    built = _WORKER["built"]
    if label not in built:
        from railgym.envs.readhesion import ReAdhesionEnv

        env = ReAdhesionEnv(**_options(label))
        built[label] = (env, _WORKER["factories"][label](env))
    return built[label]


def _vector(label: str, n: int):
    vectors = _WORKER["vectors"]
    if (label, n) not in vectors:
        from railgym.envs.vector import ReAdhesionVectorEnv

        vectors[(label, n)] = ReAdhesionVectorEnv(num_envs=n, **_options(label))
    return vectors[(label, n)]


def make_batches(jobs: Sequence[EpisodeJob], batch_size: int = BATCH_SIZE) -> list[list[EpisodeJob]]:
    """The jobs in batches of at most ``batch_size`` jobs of one controller. Within a controller the jobs are
    ordered by scenario duration (stable), so that a batch's episodes end about together (a batch runs until
    its longest episode ends)."""
    if isinstance(batch_size, bool) or not isinstance(batch_size, int) or batch_size < 1:
        raise ValueError(f"batch_size must be an integer >= 1, got {batch_size!r}")
    by_label: dict[str, list[EpisodeJob]] = {}
    for job in jobs:
        by_label.setdefault(job.controller, []).append(job)
    batches = []
    for group in by_label.values():
        group = sorted(group, key=lambda j: getattr(j.scenario, "duration", 0.0))
        batches += [group[i:i + batch_size] for i in range(0, len(group), batch_size)]
    return batches


def run_batch(batch: Sequence[EpisodeJob]) -> list[tuple[int, dict, dict | None]]:
    """Run one batch (jobs of one controller) in this process (after :func:`_init_worker`): a list of
    (index, record, trace or None)."""
    from railgym.evaluation import batch_invariant, run_episode, run_episodes
    from railgym.experiments.phases import traction_lost_by_phase

    label = batch[0].controller
    if any(job.controller != label for job in batch):
        raise ValueError(f"a batch holds the jobs of one controller, got {sorted({j.controller for j in batch})}")
    env, controller = _built(label)
    if len(batch) > 1 and batch_invariant(controller):
        episodes = run_episodes(controller, _vector(label, len(batch)), [j.seed for j in batch],
                                [j.scenario for j in batch])
    else:
        episodes = [run_episode(controller, env, seed=j.seed, scenario=j.scenario) for j in batch]
    out = []
    for job, ep in zip(batch, episodes, strict=True):
        record = {"controller": label, **ep.record}
        record.update(traction_lost_by_phase(ep.trace, env.unwrapped.core.dt))
        out.append((job.index, record, ep.trace if job.keep_trace else None))
    return out


def _serial(batches, factories, base_env, n_jobs, **_) -> Iterator[tuple[int, dict, dict | None]]:
    _init_worker(factories, base_env)
    for batch in batches:
        yield from run_batch(batch)


def warm_up(base_env: dict) -> None:
    """Compile (or load from numba's cache) the env's kernels in this process: one reset and one step.
    Under a file lock, so that processes of one machine set up the cache one after another."""
    import numpy as np

    from railgym.envs.readhesion import ReAdhesionEnv

    def _go():
        env = ReAdhesionEnv(**base_env)
        env.reset(seed=0)
        env.step(np.zeros(env.action_space.shape, dtype=np.float32))

    lock_path = os.path.join(tempfile.gettempdir(), "railgym-numba-cache.lock")
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX: no lock
        _go()
        return
    with open(lock_path, "a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            _go()
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def _process(batches, factories, base_env, n_jobs, **_) -> Iterator[tuple[int, dict, dict | None]]:
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    warm_up(base_env)
    methods = mp.get_all_start_methods()
    ctx = mp.get_context("fork" if "fork" in methods else "spawn")
    with ProcessPoolExecutor(max_workers=n_jobs, mp_context=ctx, initializer=_init_worker,
                             initargs=(factories, base_env)) as pool:
        futures = [pool.submit(run_batch, batch) for batch in batches]
        for fut in as_completed(futures):
            yield from fut.result()


def _ray_batch(run_id, factories, base_env, batch):
    if _WORKER.get("run") != run_id:  # a worker's first batch of this run: set up once, keep its envs
        warm_up(base_env)
        _init_worker(factories, base_env)
        _WORKER["run"] = run_id
    return run_batch(batch)


def ray_runtime_env(factories: dict, local: bool) -> dict:
    """The runtime environment of the Ray workers. Local: this process's ``PYTHONPATH`` (with the folders
    that hold the factories' packages) and numba cache folder, so that the workers import the same code
    and load the kernels this process compiled. On a cluster: the packages themselves (railgym, the
    factories' top-level packages and any controller file) shipped as ``py_modules``."""
    import importlib
    import sys

    tops = {"railgym"} | {type(f).__module__.split(".")[0] for f in factories.values()}
    modules = [importlib.import_module(t) for t in sorted(tops)]
    env_vars = {}
    if os.environ.get("NUMBA_CACHE_DIR"):
        env_vars["NUMBA_CACHE_DIR"] = os.environ["NUMBA_CACHE_DIR"]
    if local:
        roots = [str(Path(m.__file__).resolve().parents[1]) for m in modules if getattr(m, "__file__", None)]
        extra = [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]
        env_vars["PYTHONPATH"] = os.pathsep.join(dict.fromkeys(roots + extra + [p for p in sys.path if p]))
        return {"env_vars": env_vars}
    files = [getattr(f, "target", None) for f in factories.values()]
    files = [t.split(":")[0] for t in files if isinstance(t, str) and t.split(":")[0].endswith(".py")]
    return {"env_vars": env_vars, "py_modules": modules + [str(Path(p).resolve()) for p in files]}


def _ray(batches, factories, base_env, n_jobs, ray_address=None, runtime_env=None,
         **_) -> Iterator[tuple[int, dict, dict | None]]:
    try:
        import ray
    except ImportError as exc:
        raise ValueError('backend "ray" needs Ray: pip install "railgym[distributed]"') from exc
    started = False
    if not ray.is_initialized():
        warm_up(base_env)  # a local instance's workers then load the compiled kernels from the cache
        kw = {"address": ray_address, "log_to_driver": False, "include_dashboard": False,
              "runtime_env": runtime_env or ray_runtime_env(factories, local=ray_address is None)}
        if ray_address is None:
            kw["num_cpus"] = n_jobs
        ray.init(**kw)
        started = True
    try:
        remote = ray.remote(num_cpus=1)(_ray_batch)
        fact_ref = ray.put(factories)
        run_id = f"{os.getpid()}-{time.time_ns()}"
        pending = [remote.remote(run_id, fact_ref, base_env, b) for b in batches]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield from ray.get(done[0])
    finally:
        if started:
            ray.shutdown()


_RUNNERS: dict[str, Callable] = {"serial": _serial, "process": _process, "ray": _ray}


def auto_batch_size(n_episodes: int, n_jobs: int) -> int:
    """:data:`BATCH_SIZE`, or fewer so that every worker gets at least two batches."""
    return max(1, min(BATCH_SIZE, -(-n_episodes // (2 * n_jobs))))


def execute(jobs: Sequence[EpisodeJob], factories: dict, base_env: dict, backend: str = "process",
            n_jobs: int = 1, batch_size: int | None = None, **options) -> Iterator[tuple[int, dict, dict | None]]:
    """Run ``jobs`` on ``backend`` in batches of at most ``batch_size`` episodes (:func:`make_batches`;
    default :func:`auto_batch_size`); yields (index, record, trace or None) as the batches finish.

    ``factories``: label -> controller factory (picklable for ``process`` and ``ray``). ``process`` with
    ``n_jobs == 1`` (or a single batch) runs serially. ``options`` for ``ray``: ``ray_address``,
    ``runtime_env``. The records do not depend on ``backend``, ``n_jobs`` or ``batch_size``.
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if isinstance(n_jobs, bool) or not isinstance(n_jobs, int) or n_jobs < 1:
        raise ValueError(f"n_jobs must be an integer >= 1, got {n_jobs!r}")
    jobs = list(jobs)
    batches = make_batches(jobs, auto_batch_size(len(jobs), n_jobs) if batch_size is None else batch_size)
    if backend == "process" and (n_jobs == 1 or len(batches) <= 1):
        backend = "serial"
    return _RUNNERS[backend](batches, factories, base_env, n_jobs, **options)
