"""The controller protocol: what the benchmark, the evaluation and the examples call a controller.

It is stable-baselines3's predictor protocol, so an SB3 model is a controller as it is::

    action, state = controller.predict(obs, state=None, episode_start=None, deterministic=True)

``obs`` is one observation ``(obs_dim,)`` or a batch ``(n_envs, obs_dim)``; ``action`` has the matching
shape ``(1,)`` or ``(n_envs, 1)``; ``state`` is the controller's memory (``None`` for a memoryless one), fed
back on the next call; ``episode_start`` (bool, per env) tells it which envs have just been reset. Optional:
``reset()`` (forget all memory) and a ``from_env(env)`` classmethod that builds the controller from an env's
public constants (``env.unwrapped.nameplate``, :class:`railgym.envs.core.Nameplate`), and a
``batch_invariant = True`` attribute that says each row of a batch is computed as it would be alone, so
that the benchmark may run its episodes in batches (:func:`railgym.evaluation.run_episodes`).

>>> import numpy as np
>>> class Constant:
...     def predict(self, obs, state=None, episode_start=None, deterministic=True):
...         return np.full((len(np.atleast_2d(obs)), 1), 0.3, dtype=np.float32), state
>>> isinstance(Constant(), Controller)
True
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Controller(Protocol):
    """Anything with SB3's ``predict``; see the module doc for the shapes."""

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """The action(s) for ``observation`` and the controller's next ``state``."""
        ...


@runtime_checkable
class ResettableController(Controller, Protocol):
    """A :class:`Controller` that can forget its memory between episodes."""

    def reset(self) -> None:
        """Forget all memory (as at construction)."""
        ...


class ControllerFactory(Protocol):
    """What builds a controller for an env (e.g. a controller class's ``from_env``)."""

    def __call__(self, env: Any) -> Controller:
        ...


__all__ = ["Controller", "ControllerFactory", "ResettableController"]
