"""Error metrics of the estimator experiments: RMSE, converged RMSE, convergence time, running RMSE.

The seven scored quantities (``STATES``) are the filter's six states and the adhesion force per wheel
from the T_L estimate, eq. (18). Truth for the currents, fluxes and speed is the plant's state at each
sample's end (where the filter's posterior refers to). Truth for T_L and F_a is the **sample average**
of the plant's load torque and adhesion force (``t_l_mean``, ``f_a_mean`` of ``railgym.physics.simulation``,
from the integrator's work integral): the filters hold T_L constant over a sample (random walk,
dT_L/dt = 0), while the contact force ripples within a sample (the voltage is held, the currents and the
creepage are not), so the end-of-sample value differs from what any such filter estimates by a bias
(0.21 N m on experiment A) that is not an estimation error.

Definitions (``state_metrics``):

* ``rmse``: over the whole run; ``rmse_converged``: over ``t > t_skip`` (0.5 s);
* ``convergence_time_s``: the end time of the last sample, within the convergence window
  ``[0, t_window]``, whose absolute error exceeds 2 % of the state's scale (max |truth| over the run);
  0.0 if none does, ``None`` if the error is outside the band at the window's end. The window ends at the
  first scheduled disturbance (a rail-condition change, a torque step or a speed reversal), so the figure
  is the time to the initial convergence, not to the recovery from a later transient;
* ``scale``, ``band`` (2 % of it), ``mean_error_converged`` (bias), ``max_abs_error_converged``;
* ``rmse_steady`` (only where a ``steady`` mask is given, e.g. experiment B without the 1.5 s after each
  reversal): the RMSE over the steady parts of a run with transients.
"""

from __future__ import annotations

import numpy as np

STATES = ("i_sa", "i_sb", "psi_ra", "psi_rb", "omega_m", "T_L", "F_a")
UNITS = ("A", "A", "Wb", "Wb", "rad/s", "N m", "N")
T_SKIP = 0.5
BAND = 0.02


def truth_matrix(traj: dict) -> np.ndarray:
    """(n, 7) truth from a plant log: states at the sample's end, T_L and F_a averaged over the sample."""
    return np.column_stack([traj["i_sa"], traj["i_sb"], traj["psi_ra"], traj["psi_rb"], traj["omega_m"],
                            traj["t_l_mean"], traj["f_a_mean"]])


def estimate_matrix(x_hat: np.ndarray, drivetrain) -> np.ndarray:
    """(n, 7) estimates: the six filter states and F_a = n_i T_L / (2 r), eq. (18)."""
    return np.column_stack([x_hat, drivetrain.adhesion_force(x_hat[:, 5])])


def convergence_time(t: np.ndarray, err: np.ndarray, band: float, t_window: float) -> float | None:
    w = t <= t_window + 1e-12
    bad = np.flatnonzero(np.abs(err[w]) > band)
    if bad.size == 0:
        return 0.0
    if bad[-1] == np.count_nonzero(w) - 1:
        return None
    return float(t[w][bad[-1]])


def state_metrics(t: np.ndarray, truth: np.ndarray, est: np.ndarray, *, t_window: float,
                  t_skip: float = T_SKIP, band: float = BAND, steady: np.ndarray | None = None) -> dict:
    """Per-state metrics (module doc) of ``est`` against ``truth`` (both (n, 7))."""
    err = est - truth
    keep = t > t_skip
    out = {}
    for j, name in enumerate(STATES):
        e = err[:, j]
        scale = float(np.max(np.abs(truth[:, j])))
        ek = e[keep]
        out[name] = {
            "rmse": float(np.sqrt(np.mean(e**2))),
            "rmse_converged": float(np.sqrt(np.mean(ek**2))),
            "convergence_time_s": convergence_time(t, e, band * scale, t_window),
            "mean_error_converged": float(np.mean(ek)),
            "max_abs_error_converged": float(np.max(np.abs(ek))),
            "scale": scale,
            "band": band * scale,
        }
        if steady is not None:
            out[name]["rmse_steady"] = float(np.sqrt(np.mean(e[steady] ** 2)))
    return out


def running_rmse(err: np.ndarray) -> np.ndarray:
    """RMSE from the start up to each sample, along axis 0 (paper Figs 27-30)."""
    k = np.arange(1, err.shape[0] + 1, dtype=float)
    k = k.reshape((-1,) + (1,) * (err.ndim - 1))
    return np.sqrt(np.cumsum(err**2, axis=0) / k)


def settling_time(t: np.ndarray, err: np.ndarray, t_event: float, t_next: float, threshold: float) -> float | None:
    """Time from ``t_event`` to the end of the last sample in ``(t_event, t_next]`` with ``|err| >= threshold``
    (0.0 if none; ``None`` if the error is still outside at ``t_next``)."""
    w = (t > t_event + 1e-12) & (t <= t_next + 1e-12)
    bad = np.flatnonzero(np.abs(err[w]) >= threshold)
    if bad.size == 0:
        return 0.0
    if bad[-1] == np.count_nonzero(w) - 1:
        return None
    return float(t[w][bad[-1]] - t_event)
