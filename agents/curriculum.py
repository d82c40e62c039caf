"""A curriculum on the training scenarios: high-adhesion rails first, the whole training distribution later.

Almost every training scenario (``scenario="random"``) holds a low or very-low rail segment (93 % of
``random:100000 ..`` have one with ``mu_0`` <= 0.1): from its first episode, a policy that climbs meets an
adhesion peak below the demanded torque and slides, and one that holds the start torque does not. A
recipe entry ``scenario_curriculum: {easy_mu: m, until: u}`` makes training episodes *easy* at first,
every rail segment's ``mu_0`` at least ``m``, where the demand or a high peak bounds the torque, and
mixes in the full distribution: each reset draws an unrestricted scenario with probability ``p``,
rising linearly from 0 at the first step to 1 at the fraction ``u`` of the run (``n_timesteps``), set at
each rollout's start. An easy scenario is the first draw of the training stream that qualifies (by
rejection, from the sub-env's own seeded generator: reproducible). The validation and benchmark
episodes are never affected. A function of the step count: a resumed run continues the same schedule.
TensorBoard logs ``train/unrestricted_frac``.
"""

from __future__ import annotations

from stable_baselines3.common.callbacks import BaseCallback

from agents.exploration import check_numbers
from agents.lagrangian import rail_core

MAX_DRAWS = 10_000  # rejection-sampling bound of one easy draw


def check_spec(spec) -> tuple[float, float]:
    """``(easy_mu, until)`` of a ``scenario_curriculum`` entry (exactly those keys), validated."""
    return check_numbers(spec, "scenario_curriculum", {
        "easy_mu": (0.0, 0.55, True, "least mu_0 of every rail segment in an easy scenario"),
        "until": (0.0, 1.0, True, "fraction of the run after which every scenario is unrestricted")})


def least_mu(scenario) -> float:
    """The lowest adhesion coefficient ``mu_0`` of the scenario's rail segments."""
    return min(seg.condition.mu_0 for seg in scenario.schedule.segments)


def unrestricted_frac(until: float, step: int, n_total: int) -> float:
    """The probability that a reset at ``step`` of ``n_total`` draws from the whole distribution."""
    return min(max(step / max(until * n_total, 1.0), 0.0), 1.0)


class EasyFirstSource:
    """A scenario source over the env's own (``base``, a ``railgym.scenarios.ScenarioSource``): with
    probability ``p_unrestricted`` its draw, otherwise its first draw whose every segment has ``mu_0 >=
    easy_mu`` (all from the reset's generator)."""

    def __init__(self, base, easy_mu: float):
        if not getattr(base, "random", False):
            raise SystemExit("scenario_curriculum needs the random training scenarios (env option scenario: random)")
        self.base, self.easy_mu, self.p_unrestricted = base, float(easy_mu), 0.0

    def draw(self, rng):
        if rng.random() < self.p_unrestricted:
            return self.base.draw(rng)
        for _ in range(MAX_DRAWS):
            scen = self.base.draw(rng)
            if least_mu(scen) >= self.easy_mu:
                return scen
        raise RuntimeError(f"scenario_curriculum: no training scenario with every mu_0 >= {self.easy_mu} in "
                           f"{MAX_DRAWS} draws; lower easy_mu")


class ScenarioCurriculum(BaseCallback):
    """Sets the :class:`EasyFirstSource` mix of the training env ``venv`` at each rollout's start (see the
    module doc). The source is installed at construction, before training resets the envs, so that the
    first episodes are easy too (a resumed env keeps the source it was saved with)."""

    def __init__(self, venv, easy_mu: float, until: float, n_total: int):
        super().__init__(0)
        self.easy_mu, self.until, self.n_total = float(easy_mu), float(until), int(n_total)
        core = rail_core(venv, "scenario_curriculum")
        if not isinstance(core.source, EasyFirstSource):
            core.source = EasyFirstSource(core.source, self.easy_mu)
        self._source = core.source

    def _on_rollout_start(self) -> None:
        p = unrestricted_frac(self.until, self.model.num_timesteps, self.n_total)
        self._source.p_unrestricted = p
        self.logger.record("train/unrestricted_frac", p)

    def _on_step(self) -> bool:
        return True
