"""Where a controller loses traction: the traction lost of one episode split by phase.

The traction lost at a step is ``2 max(F_target - F_mean, 0) dt`` (both wheels; :mod:`railgym.evaluation`'s
``traction_lost_ns``). Every step belongs to exactly one phase, so the phases sum to the episode's traction
lost. In order of precedence:

* ``startup``: from the start until the force first reaches 90 % of the target;
* ``after_drop``: from an adhesion drop (the peak force falls by >= 20 % within 0.5 s) until recovery (the
  creepage left of the peak and F_mean >= 0.9 F_target for 0.2 s, the evaluator's rule);
* ``after_rise``: from an adhesion rise (the peak force rises by >= 25 % within 0.5 s) until the new
  adhesion is used (F_mean >= 0.9 F_target for 0.2 s);
* ``steady``: every other step.

A window that is not closed before the episode ends lasts to the end. A high share ``after_rise`` means a
controller is slow to climb to a newly higher peak; ``after_drop`` that it recovers slowly from a slip;
``steady`` that its operating point sits too far left of the peak (or past it). The time past the peak is
split the same way: past the peak ``after_drop`` is a slip that follows a fall of adhesion, ``steady`` an
operating point that wanders over the peak on unchanged rail (an overshoot at the very start counts as
``steady`` once the force has reached 90 % of the target: on the flat top of the curve it does so past the
peak).
"""

from __future__ import annotations

import numpy as np

from railgym.evaluation import (
    DROP_FRACTION,
    DROP_WINDOW_S,
    RECOVERED_FORCE_FRACTION,
    RECOVERED_HOLD_S,
    adhesion_events,
)

PHASES = ("startup", "steady", "after_drop", "after_rise")
RISE_FRACTION = 0.25
STARTUP_FORCE_FRACTION = 0.9
STARTUP, STEADY, AFTER_DROP, AFTER_RISE = range(4)


def _close(start: int, ok: np.ndarray, hold: int) -> int:
    """Index (exclusive) where a window opened at ``start`` closes: the end of the first run of ``hold``
    consecutive ``ok`` steps (the run's steps belong to the window), or the episode's end."""
    run = 0
    for j in range(start, ok.size):
        run = run + 1 if ok[j] else 0
        if run >= hold:
            return j + 1
    return ok.size


def phase_labels(tr: dict[str, np.ndarray], dt: float) -> np.ndarray:
    """The phase (an index into :data:`PHASES`) of every step of a trace."""
    f_mean = tr["adhesion_force_mean_n"]
    f_target = tr["target_force_n"]
    n = f_mean.size
    labels = np.full(n, STEADY, dtype=np.int64)
    if n == 0:
        return labels
    hold = max(1, int(round(RECOVERED_HOLD_S / dt)))
    used = f_mean >= RECOVERED_FORCE_FRACTION * f_target
    recovered = used & (np.abs(tr["creepage"]) <= tr["peak_creepage"])
    t = tr["time_s"]
    # Lowest precedence first: later assignments overwrite.
    for k in adhesion_events(t, tr["peak_force_n"], rise=RISE_FRACTION, window_s=DROP_WINDOW_S):
        labels[k:_close(k, used, hold)] = AFTER_RISE
    for k in adhesion_events(t, tr["peak_force_n"], drop=DROP_FRACTION, window_s=DROP_WINDOW_S):
        labels[k:_close(k, recovered, hold)] = AFTER_DROP
    reached = np.flatnonzero(f_mean >= STARTUP_FORCE_FRACTION * f_target)
    labels[:reached[0] if reached.size else n] = STARTUP
    return labels


def traction_lost_by_phase(tr: dict[str, np.ndarray], dt: float) -> dict[str, float]:
    """``traction_lost_<phase>_ns`` [N s], ``time_<phase>_s`` [s] and ``past_peak_<phase>_s`` [s] (the time
    with the creepage past the peak, within that phase) for every phase of :data:`PHASES`. Each of the three
    sums over the phases to the episode's total (traction lost, duration, time past the peak)."""
    lost = 2.0 * np.maximum(tr["target_force_n"] - tr["adhesion_force_mean_n"], 0.0) * dt
    past = tr["time_past_peak_s"]
    labels = phase_labels(tr, dt)
    out = {}
    for k, name in enumerate(PHASES):
        m = labels == k
        out[f"traction_lost_{name}_ns"] = float(np.sum(lost[m]))
        out[f"time_{name}_s"] = float(np.count_nonzero(m) * dt)
        out[f"past_peak_{name}_s"] = float(np.sum(past[m]))
    return out
