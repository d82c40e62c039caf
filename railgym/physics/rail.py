"""Rail conditions over time or over track position.

A :class:`RailSchedule` is an ordered list of segments, each starting at a time [s] or a position [m]
(``axis``) with a :class:`~railgym.physics.contact.PolachCondition`. The change at a segment start is
abrupt (``transition = 0``) or a linear blend of all five Polach parameters over ``transition`` seconds
(or metres) starting at the segment start. The compiled lookup ``rail_lookup_kernel`` is what the plant
evaluates at every integrator stage, so a change mid control step is seen where it happens.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numba as nb
import numpy as np

from railgym._validation import check_choice, check_finite, check_nonnegative, check_positive, short_repr
from railgym.physics.contact import CONDITION_SIZE, CONDITIONS, PolachCondition, resolve_condition

AXES = ("time", "position")


def condition_name(condition: PolachCondition) -> str:
    for name, c in CONDITIONS.items():
        if c == condition:
            return name
    return "custom"


@dataclass(frozen=True)
class Segment:
    """A rail condition from ``start`` (s or m) on."""

    start: float
    condition: PolachCondition
    name: str = ""

    def __post_init__(self) -> None:
        check_finite("Segment", "start", self.start)
        object.__setattr__(self, "start", float(self.start))
        object.__setattr__(self, "condition", resolve_condition(self.condition))
        if not isinstance(self.name, str):
            raise ValueError(f"Segment.name must be a string, got {short_repr(self.name)}")
        if not self.name:
            object.__setattr__(self, "name", condition_name(self.condition))


@dataclass(frozen=True)
class RailSchedule:
    """Piecewise rail conditions; the first segment must start at or before 0."""

    segments: tuple[Segment, ...]
    axis: str = "time"
    transition: float = 0.0
    _packed: tuple = field(default=(), init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        check_choice("RailSchedule", "axis", self.axis, AXES)
        check_nonnegative("RailSchedule", "transition", self.transition)
        object.__setattr__(self, "transition", float(self.transition))
        if not isinstance(self.segments, (tuple, list)):
            raise ValueError(f"RailSchedule.segments must be a tuple or list of Segments, got "
                             f"{type(self.segments).__name__}")
        segs = []
        for i, s in enumerate(self.segments):
            if isinstance(s, Segment):
                segs.append(s)
            elif isinstance(s, (tuple, list)) and len(s) in (2, 3):
                segs.append(Segment(*s))
            else:
                raise ValueError(f"RailSchedule.segments[{i}] must be a Segment or a (start, condition) pair, "
                                 f"got {short_repr(s)}")
        segs = tuple(segs)
        if not segs:
            raise ValueError("RailSchedule.segments must hold at least one segment")
        starts = [s.start for s in segs]
        if any(b <= a for a, b in zip(starts, starts[1:], strict=False)):
            raise ValueError(f"RailSchedule.segments must have strictly increasing starts, got {short_repr(starts)}")
        if starts[0] > 0.0:
            raise ValueError(f"RailSchedule: the first segment must start at <= 0, got {starts[0]}")
        gaps = np.diff(starts)
        if self.transition > 0.0 and gaps.size and self.transition > gaps.min():
            raise ValueError(
                f"RailSchedule.transition = {self.transition} must not exceed the shortest segment "
                f"({gaps.min()})"
            )
        object.__setattr__(self, "segments", segs)
        starts_arr = np.array(starts, dtype=float)
        table = np.stack([s.condition.pack() for s in segs])
        object.__setattr__(self, "_packed", (starts_arr, table))

    # --- constructors -------------------------------------------------------------------------------
    @classmethod
    def constant(cls, condition="dry") -> RailSchedule:
        return cls((Segment(0.0, resolve_condition(condition)),))

    @classmethod
    def paper(cls) -> RailSchedule:
        """The paper's mu_0 schedule: dry / wet / low / very low on 0-10 / 10-20 / 20-30 / 30-35 s."""
        names = ("dry", "wet", "low", "very_low")
        return cls(tuple(Segment(10.0 * k, CONDITIONS[n], n) for k, n in enumerate(names)))

    @classmethod
    def patch(cls, base="dry", patch="very_low", start: float = 100.0, length: float = 50.0,
              transition: float = 0.0, axis: str = "position") -> RailSchedule:
        """A ``length`` long patch of ``patch`` (e.g. leaves or oil) on ``base`` rail, starting at ``start``."""
        check_positive("RailSchedule.patch", "start", start)
        check_positive("RailSchedule.patch", "length", length)
        b, p = resolve_condition(base), resolve_condition(patch)
        return cls((Segment(0.0, b), Segment(start, p), Segment(start + length, b)), axis=axis,
                   transition=transition)

    @classmethod
    def from_segments(cls, segments: Sequence, axis: str = "time", transition: float = 0.0) -> RailSchedule:
        """From ``[(start, condition), ...]`` with names, PolachConditions or dicts of Polach fields."""
        if not isinstance(segments, (tuple, list)):
            raise ValueError(f"RailSchedule.from_segments: segments must be a list of (start, condition) pairs, got "
                             f"{type(segments).__name__}")
        return cls(tuple(Segment(s, resolve_condition(c)) for s, c in segments), axis=axis, transition=transition)

    # --- evaluation ---------------------------------------------------------------------------------
    @property
    def axis_code(self) -> int:
        return 0 if self.axis == "time" else 1

    def packed(self) -> tuple[np.ndarray, np.ndarray]:
        """(starts ``(n,)``, conditions ``(n, 5)``) for the kernels."""
        return self._packed

    def condition_at(self, key: float) -> np.ndarray:
        """The blended Polach parameters ``[mu_0, k_a, k_s, d, b]`` at time/position ``key``."""
        out = np.empty(CONDITION_SIZE)
        starts, table = self._packed
        rail_lookup_kernel(starts, table, self.transition, float(key), out)
        return out

    def segment_index(self, key: float) -> int:
        starts, _ = self._packed
        return int(max(np.searchsorted(starts, key, side="right") - 1, 0))

    def segment_name(self, key: float) -> str:
        return self.segments[self.segment_index(key)].name


@nb.njit(cache=True, inline="always")
def rail_lookup_kernel(starts, table, transition, key, out):
    """Write the Polach parameters at ``key`` into ``out`` (5,); returns the segment index."""
    n = starts.shape[0]
    k = 0
    for j in range(1, n):
        if key >= starts[j]:
            k = j
        else:
            break
    if transition > 0.0 and k > 0 and key < starts[k] + transition:
        a = (key - starts[k]) / transition
        for i in range(5):
            out[i] = (1.0 - a) * table[k - 1, i] + a * table[k, i]
    else:
        for i in range(5):
            out[i] = table[k, i]
    return k
