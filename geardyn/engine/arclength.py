"""The one pseudo-arclength tracer: every branch geardyn follows is traced by :func:`trace`.

A branch of solutions of R(z) = 0, R: R^(n+1) -> R^n, in scaled unknowns
z = [x / s, lam / lam_scale], is followed point by point:

    predictor   z_p = z_i + ds t_i,         J(z_i) t_i = 0,  |t_i| = 1,  t_i . t_(i-1) > 0
    corrector   R(z) = 0,   t_i . (z - z_p) = 0

Users of the loop: HBM branches in the frequency or a model parameter, the forcing
homotopy and the period-2T branches switched onto at a doubling
(:mod:`geardyn.engine.continuation`, :mod:`geardyn.engine.switching`); shooting orbits and
the period-doubling cascade (:mod:`geardyn.engine.orbits`).

What every branch shares lives here:

- step control: after a point ds <- ds x clip(sqrt(target_iter / iterations), 1/2, 2); a
  refused step is halved, down to ``ds_min``;
- the rescue: when even ds_min is refused, the problem's ``rescue`` (HBM: the corner
  rescue at a grazing fold) is tried once;
- the adaptive rewind. A step that fails at ds_min often means that the steps leading
  there were too long for the branch's curvature, not that the branch ends. The last
  4 x 2^level points are then dropped and tracing goes on with ``ds_max`` x 4^-level and
  ``max_angle`` x 0.6^level, for at most ``max_rewinds`` levels. After ``rewind_points``
  accepted points the level drops back by one. The rewinds are returned, as (index of the
  point that failed, its lam, the new level);
- the order of the stops: the points cap ``max_points``; a step that fails even after the
  rescue and the rewinds; and the problem's own stops, checked after every accepted point
  (the end of the range reached, the branch closing onto itself, ...);
- the refusals every step makes (:func:`oriented_away`, :func:`turn`,
  :func:`orientation_flipped`): a hairpin is met by orienting the new tangent away from the
  last point; a turn of the tangent beyond ``max_angle``, or a flip of the orientation
  sign det [J; t^T] (a step across a fold tighter than itself), makes the step be retried
  shorter. Only at the smallest steps (ds <= 2 ds_min) are they accepted.

What differs between branches belongs to the problem (:class:`Problem`): its corrector (the
compiled HBM Newton, the chord-Broyden shooting Newton), what a point records (harmonics
with a stability verdict computed in a worker thread; multipliers and test functions), the
refusals only it can make (shooting: the multipliers changing too much in one step, a
corrector far from its predictor), the events it locates between two points, and its
stops. The options shared by every tracer are :class:`StepOptions`;
:class:`~geardyn.engine.continuation.TraceOptions` and
:class:`~geardyn.engine.orbits.OrbitOptions` extend it with their own fields and defaults.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Protocol

import numpy as np

from .._checks import check_integer, check_number


@dataclasses.dataclass(frozen=True)
class StepOptions:
    """The settings of :func:`trace`, validated when built (module docstring).

    ``ds`` first step (None: min(0.05, ds_max)), ``ds_min`` / ``ds_max`` its bounds, all in
    the scaled unknowns z; ``lam_scale`` the scale of lam in z; ``max_points`` per branch
    (located points included); ``max_iter`` the corrector's iterations per step;
    ``target_iter`` the iteration count the step control aims at; ``max_angle`` (rad) the
    largest accepted turn of the tangent per step; ``max_rewinds`` the levels of the
    adaptive rewind (0: stop at the first step that fails at ds_min); ``rewind_points``
    the accepted points after which a level is relaxed again; ``progress`` a callback
    ``progress(branch)`` after every accepted point.
    """
    ds: float | None = None
    ds_min: float = 1e-6
    ds_max: float = 0.5
    lam_scale: float = 0.01
    max_points: int = 3000
    max_iter: int = 20
    target_iter: int = 4
    max_angle: float = 0.35
    max_rewinds: int = 3
    rewind_points: int = 40
    progress: object = None

    DEFAULT_DS = 0.05

    def __post_init__(self):
        for name in ("ds_min", "ds_max", "lam_scale", "max_angle"):
            check_number(name, getattr(self, name), positive=True)
        if self.ds is not None:
            check_number("ds", self.ds, positive=True)
        if not self.ds_min <= self.ds_max:
            raise ValueError(f"ds_min, ds_max: need ds_min <= ds_max, got ds_min="
                             f"{self.ds_min!r} > ds_max={self.ds_max!r}")
        if self.ds is not None and not self.ds_min <= self.ds <= self.ds_max:
            raise ValueError(f"ds: the first step must lie in [ds_min, ds_max] = "
                             f"[{self.ds_min!r}, {self.ds_max!r}], got {self.ds!r}")
        if self.max_angle > math.pi:
            raise ValueError(f"max_angle: a turn in rad within (0, pi], got {self.max_angle!r}")
        for name, low in (("max_points", 1), ("max_iter", 1), ("target_iter", 1),
                          ("max_rewinds", 0), ("rewind_points", 1)):
            check_integer(name, getattr(self, name), low)
        if self.progress is not None and not callable(self.progress):
            raise ValueError(f"progress: must be a callable progress(branch) or None, got "
                             f"{self.progress!r}")

    @property
    def first_step(self) -> float:
        return min(self.DEFAULT_DS, self.ds_max) if self.ds is None else float(self.ds)

    @classmethod
    def from_options(cls, options: dict, what: str = "tracer option"):
        """Build from keyword options; an unknown name is refused by name."""
        known = [f.name for f in dataclasses.fields(cls)]
        for name in options:
            if name not in known:
                raise ValueError(f"{name}: unknown {what} (known: {', '.join(known)})")
        return cls(**options)

    def replace(self, **changes):
        return dataclasses.replace(self, **changes)


class Problem(Protocol):
    """What :func:`trace` asks of a branch's problem. Its points are its own: the tracer
    only counts them and asks for the last one's lam."""

    branch: object                      # handed to the progress callback

    def __len__(self) -> int: ...

    def last_lam(self) -> float: ...

    def step(self, ds: float, max_angle: float) -> tuple:
        """One predictor-corrector step of length ds from the last point: (new point, "")
        or (None, why it was refused)."""

    def rescue(self):
        """A point found where every step failed (None: no rescue)."""

    def accept(self, point, ds: float, last: str, rescued: bool) -> None:
        """Append the point (and any events located since the last one); ``last`` is the
        reason the longer steps before it were refused."""

    def iterations(self, point) -> int: ...

    def drop(self, keep: int) -> None:
        """Forget every point from index ``keep`` on (a rewind)."""

    def stop(self, ds: float):
        """After an accepted point: None to go on, or (completed, reason)."""

    def stop_message(self, kind: str, last: str = "", rewinds=(), ds_max=None) -> str:
        """The reason of the tracer's own stops: kind "max_points" or "stuck"."""


@dataclasses.dataclass
class Outcome:
    completed: bool
    stop_reason: str
    rewinds: list


def trace(problem: Problem, opt: StepOptions) -> Outcome:
    """Trace from the problem's last point until a stop (module docstring)."""
    level, since, rewinds = 0, 0, []

    def limits():
        return max(opt.ds_max * 0.25 ** level, opt.ds_min), opt.max_angle * 0.6 ** level

    ds = opt.first_step
    while True:
        if len(problem) >= opt.max_points:
            return Outcome(False, problem.stop_message("max_points"), rewinds)
        ds_max, max_angle = limits()
        ds = min(ds, ds_max)
        new, last = None, ""
        while ds >= opt.ds_min:
            new, why = problem.step(ds, max_angle)
            if new is not None:
                break
            last = why
            ds *= 0.5
        rescued = False
        if new is None:
            new = problem.rescue()
            rescued = new is not None
        if new is None:
            if level < opt.max_rewinds and len(problem) >= 2:
                keep = max(1, len(problem) - 4 * 2 ** level)
                rewinds.append((len(problem) - 1, float(problem.last_lam()), level + 1))
                problem.drop(keep)
                level, since = level + 1, 0
                ds = 0.5 * limits()[0]
                continue
            return Outcome(False, problem.stop_message("stuck", last, rewinds, limits()[0]),
                           rewinds)
        problem.accept(new, ds, last, rescued)
        since += 1
        if level and since >= opt.rewind_points:
            level, since = level - 1, 0
        if opt.progress is not None:
            opt.progress(problem.branch)
        stop = problem.stop(ds)
        if stop is not None:
            return Outcome(stop[0], stop[1], rewinds)
        factor = np.clip(np.sqrt(opt.target_iter / max(problem.iterations(new), 1)), 0.5, 2.0)
        ds = float(np.clip(ds * factor, opt.ds_min, limits()[0]))


# -------------------------------------------------------------- the refusals of a step
def oriented_away(t, orientation, secant):
    """(t, orientation) turned to point away from the last point along ``secant`` (the
    step just taken): at a hairpin the null vector's sign would lead back along the branch."""
    if t @ secant < 0:
        return -t, -orientation
    return t, orientation


def turn(t_new, t_old) -> float:
    """The angle (rad) between two unit tangents."""
    return float(np.arccos(np.clip(t_new @ t_old, -1.0, 1.0)))


def orientation_flipped(o_new, o_old, ds, ds_min) -> bool:
    """The orientation sign flipped on a step longer than the smallest: the step jumped
    across a fold tighter than itself onto its other leg (or crossed a branch point)."""
    return o_new != o_old and ds > 2 * ds_min
