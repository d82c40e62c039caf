"""Scripted rules in a from-scratch policy's action space: what the dither probe's signals allow, and what
the training reward makes of it.

A from-scratch policy on the dither probe (:mod:`agents.dither_probe`, recipe ``scratch_probe``) acts on the
probe's level through the residual composition's climb action and sees the probe's features. ``ProbeRule``
is a hand-written policy of the same shape: it climbs by ``climb`` (a fraction of ``climb_range``) where
the slope estimate reads above ``threshold`` x the PI's nominal set-point and backs off by as much below
it; with ``slip_cut`` it also cuts the torque (the correction at -1 and the climb at -1) while the
probe's slip flag is up; with ``threshold=None`` it climbs by ``climb`` always. ``climb=0`` holds the start
torque, the first basin of the from-scratch seeds. ``--climb-guard G`` runs the rules through the residual
composition's shield (:mod:`agents.residual`'s ``climb_guard``, with ``--guard-torque`` its
``guard_torque``) and adds the rules that always climb: what the shield does with no policy behind it.
``--recovery`` runs instead ``RecoveryRule`` on the probe with the recovery features
(:class:`agents.dither_probe.DitherProbeRecovery`): it climbs and backs off as ``ProbeRule`` with the slip
cut, and keeps cutting (the correction and the climb at -1) for up to ``window`` seconds after the slip
flag rose, until the force estimate reads the wheel back over the peak (``force_rise`` above ``rise`` and
``force_fall`` above ``fall``), then holds the level for the rest of that window: what those features
let a memoryless rule do.
The rules are not controllers to ship: they locate the intermediate behaviours between holding the start
torque and the sensorless PI on the training reward, which a policy-gradient learner passes through.

    python -m agents.probe_rules                       # random:100000 .. 100007, the scratch_probe reward
    python -m agents.probe_rules --n-scenarios 24 --decision-period 1 --climb-range 20
    python -m agents.probe_rules --n-scenarios 24 --decision-period 1 --climb-range 20 --climb-guard 0.5
    python -m agents.probe_rules --n-scenarios 24 --decision-period 1 --climb-range 20 --climb-guard 0.5 --recovery
"""

from __future__ import annotations

import argparse

import numpy as np

from agents.dither_probe import FEATURES, RECOVERY_FEATURES

#: the training env of the from-scratch recipes (agents/hyperparams/ppo.yml, scratch_probe)
SCRATCH_ENV = {"preset": "traction", "scenario": "random", "history": 4,
               "reward": {"past_peak": 5.0, "creep": 3.0}, "max_creepage": None}
#: (climb, threshold, slip_cut) of the rules the table compares
RULES = ((0.0, 2.0, False), (0.02, 2.0, False), (0.05, 2.0, False), (0.05, 1.0, False),
         (0.02, 2.0, True), (0.05, 2.0, True), (0.05, 1.0, True))
#: the rules that always climb, added with a shield (``--climb-guard``)
ALWAYS_CLIMB = ((0.1, None, False), (0.3, None, False), (1.0, None, False))
#: (climb, threshold) of the recovery rules (``--recovery``)
RECOVERY_RULES = ((0.05, 2.0), (0.1, 1.5), (0.2, 2.0))


class ProbeRule:
    """The residual action ``[correction, climb]`` of a scripted rule on the probe's features (the last
    ``len(FEATURES)`` columns of the residual policy's observation). Stateless and row-wise."""

    batch_invariant = True

    def __init__(self, climb: float, threshold: float | None = 2.0, slip_cut: bool = False):
        if not 0.0 <= climb <= 1.0:
            raise ValueError(f"ProbeRule climb must be in [0, 1] (a fraction of climb_range), got {climb}")
        if threshold is not None and not -5.0 <= threshold <= 20.0:
            raise ValueError(f"ProbeRule threshold must be in [-5, 20] (x the PI's set-point) or None (climb "
                             f"always), got {threshold}")
        self.climb, self.slip_cut = float(climb), bool(slip_cut)
        self.threshold = None if threshold is None else float(threshold)

    @property
    def label(self) -> str:
        if self.climb == 0.0:
            return "hold the start torque"
        cut = ", cut on the slip flag" if self.slip_cut else ""
        if self.threshold is None:
            return f"climb {self.climb:g} always{cut}"
        return f"climb {self.climb:g} where the slope > {self.threshold:g} s*{cut}"

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        obs = np.atleast_2d(np.asarray(obs, dtype=np.float64))
        feats = obs[:, -len(FEATURES):]
        slope, slip = feats[:, FEATURES.index("slope_over_target")], feats[:, FEATURES.index("slipping")] > 0.5
        climb = (np.full(len(obs), self.climb) if self.threshold is None
                 else np.where(slope > self.threshold, self.climb, -self.climb))
        correction = np.zeros(len(obs))
        if self.slip_cut:
            climb = np.where(slip, -1.0, climb)
            correction = np.where(slip, -1.0, correction)
        return np.stack([correction, climb], axis=1).astype(np.float32), state


class RecoveryRule(ProbeRule):
    """:class:`ProbeRule` with the slip cut, on the recovery probe's features (the last
    ``len(RECOVERY_FEATURES)`` columns): within ``window`` seconds of the slip flag's rise it cuts until the
    force reads the wheel back over the peak, then holds the level (see the module docstring)."""

    def __init__(self, climb: float, threshold: float = 2.0, rise: float = 0.3, fall: float = 0.05,
                 window: float = 1.0):
        super().__init__(climb, threshold, slip_cut=True)
        for name, v, lo, hi in (("rise", rise, 0.0, 1.0), ("fall", fall, 0.0, 1.0), ("window", window, 0.0, 60.0)):
            if not lo < v <= hi:
                raise ValueError(f"RecoveryRule {name} must be in ({lo:g}, {hi:g}], got {v}")
        self.rise, self.fall, self.memory = float(rise), float(fall), float(np.exp(-window))  # memory_s = 1 s

    @property
    def label(self) -> str:
        return f"climb {self.climb:g} where the slope > {self.threshold:g} s*, cut until back over the peak"

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        obs = np.atleast_2d(np.asarray(obs, dtype=np.float64))
        c = {name: obs[:, i - len(RECOVERY_FEATURES)] for i, name in enumerate(RECOVERY_FEATURES)}
        crossed = (c["force_rise"] > self.rise) & (c["force_fall"] > self.fall)
        recent = c["slip_memory"] > self.memory
        cutting = (recent & ~crossed) | (c["slipping"] > 0.5)
        climb = np.where(c["slope_over_target"] > self.threshold, self.climb, -self.climb)
        climb = np.where(cutting, -1.0, np.where(recent & crossed, 0.0, climb))
        return np.stack([np.where(cutting, -1.0, 0.0), climb], axis=1).astype(np.float32), state


def score(controller, env, scenarios) -> dict:
    """Mean episode return (the env's reward), utilisation and fraction of time past the peak."""
    from railgym.evaluation import run_episode

    eps = [run_episode(controller, env, seed=0, scenario=sc) for sc in scenarios]
    return {"return": float(np.mean([e.episode_return for e in eps])),
            "utilisation": float(np.mean([e.record["utilisation"] for e in eps])),
            "time_past_peak_frac": float(np.mean([e.record["time_past_peak_frac"] for e in eps]))}


def table(n_scenarios: int = 8, decision_period: int = 10, climb_range: float = 10.0, rules=RULES,
          climb_guard: float = 0.0, guard_torque: bool = False, brake_scale: float | None = None,
          recovery: bool = False) -> list:
    """[(label, score)] for each rule on the probe and for the sensorless PI, on ``random:100000 ..``; with
    ``climb_guard`` > 0 the rules run shielded; with ``brake_scale`` their negative torque correction (the
    slip cut's) has that scale instead of the +-25 %: above 1 it brakes; with ``recovery`` the rules are
    ``RecoveryRule(climb, threshold)`` for each pair of ``rules`` on the recovery probe."""
    from agents.registry import make_controller
    from agents.residual import ResidualPolicy, ResidualSpec
    from railgym.envs.readhesion import ReAdhesionEnv

    env = ReAdhesionEnv(**SCRATCH_ENV)
    scenarios = [f"random:{100000 + i}" for i in range(n_scenarios)]
    base = "dither_probe_recovery" if recovery else "dither_probe"
    spec = ResidualSpec(base=base, scale=0.25, climb_range=climb_range, features=True,
                        decision_period=decision_period, climb_guard=climb_guard, guard_torque=guard_torque,
                        brake_scale=brake_scale)
    rows = []
    for r in rules:
        rule = RecoveryRule(*r) if recovery else ProbeRule(*r)
        rows.append((rule.label, score(ResidualPolicy(make_controller(base, env), rule, spec), env, scenarios)))
    rows.append(("sensorless PI", score(make_controller("sensorless_pi", env), env, scenarios)))
    return rows


def main(argv=None) -> None:
    p = argparse.ArgumentParser(prog="python -m agents.probe_rules", description=__doc__.split("\n\n")[0])
    p.add_argument("--n-scenarios", type=int, default=8, help="validation scenarios random:100000.. (default 8)")
    p.add_argument("--decision-period", type=int, default=10, help="env steps per decision (default 10)")
    p.add_argument("--climb-range", type=float, default=10.0, help="the climb action's largest rate, 1/s")
    p.add_argument("--climb-guard", type=float, default=0.0, metavar="G",
                   help="run the rules shielded (agents/residual.py's climb_guard, in [0, 10]; 0: off) and add "
                        "the rules that always climb")
    p.add_argument("--guard-torque", action="store_true", help="the shield holds the torque correction too")
    p.add_argument("--brake-scale", type=float, default=None, metavar="B",
                   help="the negative torque correction's scale (agents/residual.py's brake_scale, in (0, 2]; "
                        "default: the correction's 0.25): above 1 the slip cut brakes")
    p.add_argument("--recovery", action="store_true",
                   help="run the rules that cut until the force reads the wheel back over the peak, on the probe "
                        "with the recovery features (dither_probe_recovery)")
    args = p.parse_args(argv)
    if not 1 <= args.n_scenarios <= 1000:
        p.error(f"--n-scenarios must be in [1, 1000], got {args.n_scenarios}")
    if not 0.0 <= args.climb_guard <= 10.0:
        p.error(f"--climb-guard must be in [0, 10], got {args.climb_guard}")
    if args.guard_torque and args.climb_guard <= 0.0:
        p.error("--guard-torque needs --climb-guard > 0")
    if args.brake_scale is not None and not 0.0 < args.brake_scale <= 2.0:
        p.error(f"--brake-scale must be in (0, 2], got {args.brake_scale}")
    rules = RULES + ALWAYS_CLIMB if args.climb_guard > 0.0 else RULES
    if args.recovery:
        rules = RECOVERY_RULES
    rows = table(args.n_scenarios, args.decision_period, args.climb_range, rules, args.climb_guard,
                 args.guard_torque, args.brake_scale, args.recovery)
    shield = (f", shielded at climb_guard {args.climb_guard:g}{' with guard_torque' if args.guard_torque else ''}"
              if args.climb_guard > 0.0 else "")
    if args.brake_scale is not None:
        shield += f", the negative correction's scale {args.brake_scale:g}"
    print(f"random:100000 .. random:{100000 + args.n_scenarios - 1}, the scratch_probe reward, decision period "
          f"{args.decision_period}, climb range {args.climb_range:g} /s{shield}")
    w = max(58, *(len(label) for label, _ in rows))
    print(f"| {'rule':{w}s} | return | utilisation | past the peak |")
    print(f"|{'-' * (w + 2)}|--------|-------------|---------------|")
    for label, s in rows:
        print(f"| {label:{w}s} | {s['return']:6.0f} | {s['utilisation']:11.3f} | "
              f"{100 * s['time_past_peak_frac']:11.2f} % |")


if __name__ == "__main__":
    main()
