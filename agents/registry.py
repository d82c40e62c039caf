"""Controllers by name, each with the env options it needs, for evaluate.py and the tests.

| name | controller | env options it needs |
|---|---|---|
| no_control | the driver's demand passed through (lower bound) | - |
| creep_pi | PI on the creepage, fixed creep target | ``ground_speed_sensor=True`` |
| sensorless_pi | re-adhesion PI on the estimator's outputs only | - |
| pattern | torque cut and re-application on slip detection | - |
| rl_residual | shipped policy: PPO supervising the sensorless PI (agents/policies/rl_residual.*) | its .json |
| rl_residual_shielded | shipped policy: the same, its climb shielded near the peak (rl_residual_shielded.*) | json |
| rl_scratch | shipped policy: PPO from scratch on the dither probe's level (agents/policies/rl_scratch.*) | its .json |
| adaptive_creep | creep PI whose target seeks the adhesion peak (ground-speed sensor) | ``ground_speed_sensor=True`` |
| oracle_ceiling | privileged: creep PI on the true creepage, target a fraction of the true peak | ``privileged=True`` |

The benchmark (:mod:`railgym.experiments.benchmark`) takes *controller factories*:
:func:`factory` (a registry name), :func:`policy_factory` (a saved SB3 model) and :func:`module_factory`
(any class with the predictor protocol, by ``package.module:Class`` or ``path/to/file.py:Class``).
A factory is a small picklable object with ``label``, ``env_kwargs``, ``information`` (``sensorless``,
``ground_speed`` or ``privileged``: what the controller observes) and ``__call__(env) -> controller``.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import json
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

POLICY_DIR = Path(__file__).parent / "policies"


@dataclass(frozen=True)
class ControllerSpec:
    name: str
    module: str
    cls: str
    env_kwargs: dict = field(default_factory=dict)
    description: str = ""


CONTROLLERS: dict[str, ControllerSpec] = {
    "no_control": ControllerSpec("no_control", "agents.no_control", "NoControl", {},
                                 "the driver's demand passed through"),
    "creep_pi": ControllerSpec("creep_pi", "agents.creep_pi", "CreepPI", {"ground_speed_sensor": True},
                               "PI on the creepage (ground-speed sensor), fixed creep target"),
    "sensorless_pi": ControllerSpec("sensorless_pi", "agents.sensorless_pi", "SensorlessPI", {},
                                    "re-adhesion PI on the EKF's outputs only"),
    "pattern": ControllerSpec("pattern", "agents.pattern", "PatternReadhesion", {},
                              "torque cut and re-application on slip detection"),
    "rl_residual": ControllerSpec("rl_residual", "agents.rl", "SB3Policy", {},
                                  "the shipped residual RL policy: PPO supervising the sensorless PI"),
    "rl_residual_shielded": ControllerSpec("rl_residual_shielded", "agents.rl", "SB3Policy", {},
                                           "the residual RL policy (3M steps) with its integrator climb shielded "
                                           "near the peak: its gain over the PI at the PI's time past the peak"),
    "rl_scratch": ControllerSpec("rl_scratch", "agents.rl", "SB3Policy", {},
                                 "the shipped from-scratch RL policy: PPO driving the dither probe's torque level"),
    "adaptive_creep": ControllerSpec("adaptive_creep", "agents.adaptive_creep", "AdaptiveCreep",
                                     {"ground_speed_sensor": True},
                                     "creep PI whose target seeks the adhesion peak (ground-speed sensor)"),
    "oracle_ceiling": ControllerSpec("oracle_ceiling", "agents.oracle_ceiling", "OracleCeiling", {"privileged": True},
                                     "privileged ceiling: creep PI on the true creepage and peak"),
}
# Bases that a policy composes with (agents/residual.py) but that are no controllers of their own: the
# benchmark does not list them; make_controller builds them by name.
BASES: dict[str, ControllerSpec] = {
    "dither_probe": ControllerSpec("dither_probe", "agents.dither_probe", "DitherProbe", {},
                                   "the torque dither and slope measurement, no control law (a from-scratch "
                                   "policy's base)"),
    "dither_probe_memory": ControllerSpec("dither_probe_memory", "agents.dither_probe", "DitherProbeMemory", {},
                                          "the dither probe with memory features: the time since the last slip "
                                          "and the level against the level at the slip"),
    "dither_probe_excess": ControllerSpec("dither_probe_excess", "agents.dither_probe", "DitherProbeExcess", {},
                                          "the dither probe with memory features and the excess torque over the "
                                          "torque (the PI's start-ramp signal)"),
    "dither_probe_recovery": ControllerSpec("dither_probe_recovery", "agents.dither_probe", "DitherProbeRecovery",
                                            {}, "the dither probe with memory features and the force's rise and "
                                            "fall since the last slip (the PI's recovery signals)"),
}
INFORMATION = ("sensorless", "ground_speed", "privileged")
# Env options of a policy's training that the benchmark sets itself (its scenarios, preset and no early
# termination): a policy is evaluated without them.
TRAINING_ONLY = ("scenario", "preset", "max_creepage")

# The shipped policies: <name>.zip, <name>_vecnormalize.pkl, <name>.json in agents/policies/.
SHIPPED_POLICIES = {name: POLICY_DIR / name for name in ("rl_residual", "rl_residual_shielded", "rl_scratch")}
SHIPPED_POLICY = SHIPPED_POLICIES["rl_residual"]  # the default policy of make_controller(..., policy=...)


def is_policy(name: str) -> bool:
    """Whether registry controller ``name`` is a shipped SB3 policy."""
    return name in SHIPPED_POLICIES


def policy_files(prefix: Path) -> tuple[Path, Path, Path]:
    """(model zip, VecNormalize statistics, description json) of a policy saved as ``prefix.zip``,
    ``prefix_vecnormalize.pkl``, ``prefix.json`` -- or of a train.py run folder (its final model, whose
    VecNormalize statistics are the ones saved with it)."""
    prefix = Path(prefix)
    if prefix.is_dir():
        return prefix / "final_model.zip", prefix / "vecnormalize.pkl", prefix / "policy.json"
    return (prefix.with_suffix(".zip"), prefix.parent / (prefix.name + "_vecnormalize.pkl"),
            prefix.with_suffix(".json"))


def policy_meta(prefix: Path | None = None) -> dict:
    _, _, meta = policy_files(prefix or SHIPPED_POLICY)
    if not meta.is_file():
        raise ValueError(f"policy: no policy description at {meta}; train one with train.py (README)")
    return json.loads(meta.read_text())


def controller_names() -> tuple[str, ...]:
    return tuple(CONTROLLERS)


def env_kwargs_for(name: str, policy: Path | None = None) -> dict:
    """The env options controller ``name`` needs (for a policy: those it was trained with; ``policy``
    overrides the shipped policy's files)."""
    if is_policy(name):
        kw = dict(policy_meta(policy or SHIPPED_POLICIES[name]).get("env_kwargs", {}))
        return {k: v for k, v in kw.items() if k not in TRAINING_ONLY}
    return dict(_spec(name).env_kwargs)


def _spec(name: str, bases: bool = False) -> ControllerSpec:
    """The registry entry ``name``; with ``bases``, a residual base (:data:`BASES`) too."""
    if bases and name in BASES:
        return BASES[name]
    if name not in CONTROLLERS:
        extra = f" (or a residual base, one of {tuple(BASES)})" if bases else ""
        raise ValueError(f"controller must be one of {tuple(CONTROLLERS)}{extra}, got {name!r}")
    return CONTROLLERS[name]


def make_controller(name: str, env, policy: Path | None = None):
    """Build controller ``name`` for ``env`` (its constants are read at construction).

    ``policy``: for a policy entry (``rl_residual``, ``rl_residual_shielded``, ``rl_scratch``), the prefix or
    run folder of a saved policy to load instead of the shipped one (agents/policies/). ``name`` may also be a
    residual base (:data:`BASES`), which the benchmark never lists.
    """
    spec = _spec(name, bases=True)
    if is_policy(name):
        from agents.rl import SB3Policy

        prefix = policy or SHIPPED_POLICIES[name]
        model, vn, _ = policy_files(prefix)
        meta = policy_meta(prefix)
        if not model.is_file():
            raise ValueError(f"controller {name!r}: no policy at {model}; train one with train.py (see README)")
        pol = SB3Policy.load(model, vn if vn.is_file() else None, algo=meta["algo"], name=name)
        if meta.get("residual"):
            from agents.residual import ResidualPolicy, ResidualSpec

            spec = ResidualSpec.from_dict(meta["residual"])
            return ResidualPolicy(make_controller(spec.base, env), pol, spec, name=name)
        return pol
    cls = getattr(importlib.import_module(spec.module), spec.cls)
    return cls.from_env(env) if hasattr(cls, "from_env") else cls()


# ---------------------------------------------------------------------------------------------------------
# Controller factories for the benchmark


def information_of(env_kwargs: dict) -> str:
    """What a controller made for an env with ``env_kwargs`` observes: ``privileged`` (the truth),
    ``ground_speed`` (a ground-speed sensor) or ``sensorless`` (the estimator's outputs only)."""
    if env_kwargs.get("privileged") or env_kwargs.get("estimator") == "oracle":
        return "privileged"
    if env_kwargs.get("ground_speed_sensor"):
        return "ground_speed"
    return "sensorless"


@dataclass(frozen=True)
class PolicyBundle:
    """A saved SB3 policy carried in memory (so that it reaches remote workers): the model zip's bytes,
    the VecNormalize statistics' bytes (or None), the algorithm and the residual composition (or None)."""

    algo: str
    model: bytes
    vecnormalize: bytes | None = None
    residual: dict | None = None
    source: str = ""

    def files(self) -> tuple[Path, Path | None]:
        """The bundle written to a per-content temporary folder (once per process): (model, vecnormalize)."""
        digest = hashlib.sha256(self.model + (self.vecnormalize or b"")).hexdigest()[:16]
        folder = Path(tempfile.gettempdir()) / f"railgym-policy-{digest}"
        folder.mkdir(exist_ok=True)
        model = folder / "model.zip"
        if not model.is_file() or model.stat().st_size != len(self.model):
            model.write_bytes(self.model)
        vn = None
        if self.vecnormalize is not None:
            vn = folder / "vecnormalize.pkl"
            if not vn.is_file() or vn.stat().st_size != len(self.vecnormalize):
                vn.write_bytes(self.vecnormalize)
        return model, vn


@dataclass(frozen=True)
class ControllerFactory:
    """Builds one benchmark controller for an env: a registry entry, a saved policy or a user class."""

    label: str
    env_kwargs: dict = field(default_factory=dict)
    information: str = "sensorless"
    name: str | None = None  # registry name
    policy: PolicyBundle | None = None
    target: str | None = None  # "package.module:Class" or "path/file.py:Class"

    def __call__(self, env):
        if self.policy is not None:
            from agents.rl import SB3Policy

            model, vn = self.policy.files()
            pol = SB3Policy.load(model, vn, algo=self.policy.algo, name=self.label)
            if self.policy.residual:
                from agents.residual import ResidualPolicy, ResidualSpec

                spec = ResidualSpec.from_dict(self.policy.residual)
                return ResidualPolicy(make_controller(spec.base, env), pol, spec, name=self.label)
            return pol
        if self.target is not None:
            cls = load_class(self.target)
            return cls.from_env(env) if hasattr(cls, "from_env") else cls()
        return make_controller(self.name, env)


def factory(name: str, label: str | None = None) -> ControllerFactory:
    """The factory of registry controller ``name`` (a policy entry: the shipped policy's files)."""
    _spec(name)
    if is_policy(name):
        return policy_factory(SHIPPED_POLICIES[name], label=label or name)
    kw = env_kwargs_for(name)
    return ControllerFactory(label or name, kw, information_of(kw), name=name)


def resolve_policy(path) -> tuple[Path, Path | None, Path | None]:
    """(model zip, VecNormalize statistics or None, description json or None) of ``path``: a model zip, a
    prefix (``PREFIX.zip``, ``PREFIX_vecnormalize.pkl``, ``PREFIX.json``) or a train.py run folder."""
    path = Path(path)
    if path.is_dir():
        model, vn, meta = path / "final_model.zip", path / "vecnormalize.pkl", path / "policy.json"
    else:
        prefix = path.with_suffix("") if path.suffix == ".zip" else path
        model, vn, meta = policy_files(prefix)
        if not vn.is_file() and (prefix.parent / "vecnormalize.pkl").is_file():
            vn = prefix.parent / "vecnormalize.pkl"
    if not model.is_file():
        raise ValueError(f"policy {str(path)!r}: no model file {str(model)!r} (give a model .zip, a prefix of "
                         "PREFIX.zip [PREFIX_vecnormalize.pkl, PREFIX.json] or a train.py run folder)")
    return model, (vn if vn.is_file() else None), (meta if meta.is_file() else None)


def policy_factory(path, algo: str | None = None, label: str = "rl") -> ControllerFactory:
    """The factory of a saved SB3 policy (see :func:`resolve_policy` for ``path``). Its json (optional)
    gives the algorithm, the env options it was trained with and its residual composition; without one,
    ``algo`` is required and the policy runs on the default benchmark env."""
    from agents.rl import ALGO_NAMES

    model, vn, meta_path = resolve_policy(path)
    meta = {}
    if meta_path is not None:
        try:
            meta = json.loads(meta_path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise ValueError(f"policy description {str(meta_path)!r} is not valid JSON: {exc}") from None
        if not isinstance(meta, dict):
            raise ValueError(f"policy description {str(meta_path)!r} must be a JSON object")
    if algo is not None and meta.get("algo") not in (None, algo):
        raise ValueError(f"policy {str(path)!r}: algo {algo!r} contradicts {str(meta_path)!r}'s {meta['algo']!r}")
    algo = algo or meta.get("algo")
    if algo is None:
        raise ValueError(f"policy {str(path)!r} has no description json: give its algorithm (one of {ALGO_NAMES})")
    if algo not in ALGO_NAMES:
        raise ValueError(f"policy {str(path)!r}: algo must be one of {ALGO_NAMES}, got {algo!r}")
    kw = {k: v for k, v in dict(meta.get("env_kwargs", {})).items() if k not in TRAINING_ONLY}
    bundle = PolicyBundle(algo, model.read_bytes(), vn.read_bytes() if vn is not None else None,
                          meta.get("residual"), str(model))
    return ControllerFactory(label, kw, information_of(kw), policy=bundle)


def load_class(target: str):
    """The class named by ``package.module:Class`` or ``path/to/file.py:Class`` (the current directory is
    searched for modules that are not installed)."""
    if not isinstance(target, str) or target.count(":") != 1 or not all(target.split(":")):
        raise ValueError(f"controller module must be 'package.module:Class' or 'file.py:Class', got {target!r}")
    mod_name, cls_name = target.split(":")
    if mod_name.endswith(".py"):
        path = Path(mod_name)
        if not path.is_file():
            raise ValueError(f"controller module file {mod_name!r} does not exist")
        key = "railgym_user_" + hashlib.sha256(str(path.resolve()).encode()).hexdigest()[:12]
        if key not in sys.modules:
            spec = importlib.util.spec_from_file_location(key, path)
            module = importlib.util.module_from_spec(spec)
            sys.modules[key] = module
            spec.loader.exec_module(module)
        module = sys.modules[key]
    else:
        try:
            module = importlib.import_module(mod_name)
        except ModuleNotFoundError:
            cwd = str(Path.cwd())
            if cwd in sys.path:
                raise ValueError(f"controller module {mod_name!r} cannot be imported") from None
            sys.path.insert(0, cwd)
            try:
                module = importlib.import_module(mod_name)
            except ModuleNotFoundError:
                raise ValueError(f"controller module {mod_name!r} cannot be imported") from None
    cls = getattr(module, cls_name, None)
    if cls is None:
        raise ValueError(f"controller module {mod_name!r} has no {cls_name!r}")
    if not callable(getattr(cls, "predict", None)):
        raise ValueError(f"{target}: {cls_name} has no predict(obs, state, episode_start, deterministic) method")
    return cls


def module_factory(target: str, label: str | None = None) -> ControllerFactory:
    """The factory of a user controller class: ``from_env(env)`` (or a no-argument constructor) builds it;
    its optional class attributes ``env_kwargs`` (the env options it needs), ``name`` (the default label)
    and ``information`` say how it is benchmarked."""
    cls = load_class(target)
    kw = dict(getattr(cls, "env_kwargs", {}) or {})
    info = getattr(cls, "information", None) or information_of(kw)
    if info not in INFORMATION:
        raise ValueError(f"{target}: information must be one of {INFORMATION}, got {info!r}")
    name = label or getattr(cls, "name", None)
    if not isinstance(name, str) or not name:
        name = target.split(":")[1]
    return ControllerFactory(name, kw, info, target=target)
