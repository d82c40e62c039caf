"""Controllers by name, each with the env options it needs, for evaluate.py and the tests.

| name | controller | env options it needs |
|---|---|---|
| no_control | the driver's demand passed through (lower bound) | - |
| creep_pi | PI on the creepage, fixed creep target | ``ground_speed_sensor=True`` |
| sensorless_pi | re-adhesion PI on the estimator's outputs only | - |
| pattern | torque cut and re-application on slip detection | - |
| rl | the shipped policy (agents/policies/readhesion.*) | those in its .json |
"""

from __future__ import annotations

import importlib
import json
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
    "rl": ControllerSpec("rl", "agents.rl", "SB3Policy", {}, "the shipped RL policy (agents/policies/)"),
}

SHIPPED_POLICY = POLICY_DIR / "readhesion"  # readhesion.zip, readhesion_vecnormalize.pkl, readhesion.json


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
        raise ValueError(f"controller 'rl': no policy description at {meta}; train one with train.py (README)")
    return json.loads(meta.read_text())


def controller_names() -> tuple[str, ...]:
    return tuple(CONTROLLERS)


def env_kwargs_for(name: str, policy: Path | None = None) -> dict:
    """The env options controller ``name`` needs (for ``rl``: those it was trained with)."""
    if name == "rl":
        kw = dict(policy_meta(policy).get("env_kwargs", {}))
        return {k: v for k, v in kw.items() if k not in ("scenario", "preset")}
    return dict(_spec(name).env_kwargs)


def _spec(name: str) -> ControllerSpec:
    if name not in CONTROLLERS:
        raise ValueError(f"controller must be one of {tuple(CONTROLLERS)}, got {name!r}")
    return CONTROLLERS[name]


def make_controller(name: str, env, policy: Path | None = None):
    """Build controller ``name`` for ``env`` (its constants are read at construction).

    ``policy``: for ``rl``, the prefix of a saved policy (default: the shipped one, agents/policies/).
    """
    spec = _spec(name)
    if name == "rl":
        from agents.rl import SB3Policy

        model, vn, _ = policy_files(policy or SHIPPED_POLICY)
        meta = policy_meta(policy)
        if not model.is_file():
            raise ValueError(f"controller 'rl': no policy at {model}; train one with train.py (see README)")
        pol = SB3Policy.load(model, vn if vn.is_file() else None, algo=meta["algo"], name="rl")
        if meta.get("residual"):
            from agents.residual import ResidualPolicy, ResidualSpec

            spec = ResidualSpec.from_dict(meta["residual"])
            return ResidualPolicy(make_controller(spec.base, env), pol, spec, name="rl")
        return pol
    cls = getattr(importlib.import_module(spec.module), spec.cls)
    return cls.from_env(env) if hasattr(cls, "from_env") else cls()
