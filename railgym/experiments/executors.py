"""Where the benchmark's episodes run: one after another, over local processes, or on a Ray cluster.

An episode job is (controller label, scenario, seed). Every backend runs the same function
(:func:`run_job`): it builds (once per worker process and controller) the env from the benchmark's base
options plus the controller's own, builds the controller from its factory, and runs one episode from
``reset(seed=seed)``. An episode depends only on its job, so every backend gives the records of a serial
run bit for bit, whatever the order in which the jobs complete.

* ``serial``: in this process.
* ``process``: a local pool of ``jobs`` worker processes (forked from a parent that has compiled the
  kernels, so that no worker compiles).
* ``ray``: the same jobs as Ray tasks (``pip install "railgym[distributed]"``), on a local instance or on a
  cluster (``address="auto"`` after ``ray start --head``). Controller factories travel through Ray's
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


@dataclass(frozen=True)
class EpisodeJob:
    """One episode: ``controller`` (a factory's label), ``scenario`` (a Scenario object), ``seed``, and whether
    its per-step trace is returned (for figures)."""

    index: int
    controller: str
    scenario: object
    seed: int
    keep_trace: bool = False


_WORKER: dict = {"factories": None, "base_env": None, "built": {}}


def _init_worker(factories: dict, base_env: dict) -> None:
    _WORKER["factories"] = factories
    _WORKER["base_env"] = base_env
    _WORKER["built"] = {}
    try:  # one thread per worker: the workers are the parallelism
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover - torch is only needed for SB3 policies
        pass


def _built(label: str):
    built = _WORKER["built"]
    if label not in built:
        from railgym.envs.readhesion import ReAdhesionEnv

        factory = _WORKER["factories"][label]
        env = ReAdhesionEnv(**{**_WORKER["base_env"], **dict(factory.env_kwargs)})
        built[label] = (env, factory(env))
    return built[label]


def run_job(job: EpisodeJob) -> tuple[int, dict, dict | None]:
    """Run one job in this process (after :func:`_init_worker`): (index, record, trace or None)."""
    from railgym.evaluation import run_episode
    from railgym.experiments.phases import traction_lost_by_phase

    env, controller = _built(job.controller)
    ep = run_episode(controller, env, seed=job.seed, scenario=job.scenario)
    record = {"controller": job.controller, **ep.record}
    record.update(traction_lost_by_phase(ep.trace, env.unwrapped.core.dt))
    return job.index, record, (ep.trace if job.keep_trace else None)


def _serial(jobs, factories, base_env, n_jobs, **_) -> Iterator[tuple[int, dict, dict | None]]:
    _init_worker(factories, base_env)
    for job in jobs:
        yield run_job(job)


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


def _process(jobs, factories, base_env, n_jobs, **_) -> Iterator[tuple[int, dict, dict | None]]:
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    warm_up(base_env)
    methods = mp.get_all_start_methods()
    ctx = mp.get_context("fork" if "fork" in methods else "spawn")
    with ProcessPoolExecutor(max_workers=n_jobs, mp_context=ctx, initializer=_init_worker,
                             initargs=(factories, base_env)) as pool:
        futures = [pool.submit(run_job, job) for job in jobs]
        for fut in as_completed(futures):
            yield fut.result()


def _ray_chunk(run_id, factories, base_env, chunk):
    if _WORKER.get("run") != run_id:  # a worker's first chunk of this run: set up once, keep its envs
        warm_up(base_env)
        _init_worker(factories, base_env)
        _WORKER["run"] = run_id
    return [run_job(job) for job in chunk]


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


def _ray(jobs, factories, base_env, n_jobs, ray_address=None, runtime_env=None, chunk_size=4,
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
        remote = ray.remote(num_cpus=1)(_ray_chunk)
        fact_ref = ray.put(factories)
        chunks = [list(jobs[i:i + chunk_size]) for i in range(0, len(jobs), chunk_size)]
        run_id = f"{os.getpid()}-{time.time_ns()}"
        pending = [remote.remote(run_id, fact_ref, base_env, c) for c in chunks]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield from ray.get(done[0])
    finally:
        if started:
            ray.shutdown()


_RUNNERS: dict[str, Callable] = {"serial": _serial, "process": _process, "ray": _ray}


def execute(jobs: Sequence[EpisodeJob], factories: dict, base_env: dict, backend: str = "process",
            n_jobs: int = 1, **options) -> Iterator[tuple[int, dict, dict | None]]:
    """Run ``jobs`` on ``backend``; yields (index, record, trace or None) as the episodes finish.

    ``factories``: label -> controller factory (picklable for ``process`` and ``ray``). ``process`` with
    ``n_jobs == 1`` runs serially. ``options`` for ``ray``: ``ray_address``, ``runtime_env``, ``chunk_size``.
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if isinstance(n_jobs, bool) or not isinstance(n_jobs, int) or n_jobs < 1:
        raise ValueError(f"n_jobs must be an integer >= 1, got {n_jobs!r}")
    if backend == "process" and (n_jobs == 1 or len(jobs) <= 1):
        backend = "serial"
    return _RUNNERS[backend](list(jobs), factories, base_env, n_jobs, **options)
