"""Controllers by name, each with the env options it needs, for evaluate.py and the tests.

| name | controller | env options it needs |
|---|---|---|
| no_control | the driver's demand passed through (lower bound) | - |
| creep_pi | PI on the creepage, fixed creep target | ``ground_speed_sensor=True`` |
| sensorless_pi | re-adhesion PI on the estimator's outputs only | - |
| pattern | torque cut and re-application on slip detection | - |
| rl | the shipped PPO policy (agents/policies/) | ``history=4`` |
"""

from __future__ import annotations

import importlib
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
    "pattern": ControllerSpec("pattern", "agents.pattern", "PatternControl", {},
                              "torque cut and re-application on slip detection"),
    "rl": ControllerSpec("rl", "agents.rl", "SB3Policy", {"history": 4}, "the shipped PPO policy"),
}

SHIPPED_POLICY = ("ppo", POLICY_DIR / "ppo_readhesion.zip", POLICY_DIR / "ppo_readhesion_vecnormalize.pkl")


def controller_names() -> tuple[str, ...]:
    return tuple(CONTROLLERS)


def env_kwargs_for(name: str) -> dict:
    return dict(_spec(name).env_kwargs)


def _spec(name: str) -> ControllerSpec:
    if name not in CONTROLLERS:
        raise ValueError(f"controller must be one of {tuple(CONTROLLERS)}, got {name!r}")
    return CONTROLLERS[name]


def make_controller(name: str, env, policy: tuple | None = None):
    """Build controller ``name`` for ``env`` (its constants are read at construction)."""
    spec = _spec(name)
    if name == "rl":
        from agents.rl import SB3Policy

        algo, model, vn = policy or SHIPPED_POLICY
        if not Path(model).is_file():
            raise ValueError(f"controller 'rl': no policy at {model}; train one with train.py (see README)")
        return SB3Policy.load(model, vn if vn and Path(vn).is_file() else None, algo=algo, name="rl")
    cls = getattr(importlib.import_module(spec.module), spec.cls)
    return cls.from_env(env) if hasattr(cls, "from_env") else cls()
