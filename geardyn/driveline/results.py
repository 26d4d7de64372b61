"""The results of the driveline entry points (:class:`geardyn.engine.result.Result`).

Each class names what its entry point knows about the whole result beside its rows (the
columns are the entry point's docstring):

* :class:`Response` - :func:`~geardyn.hbm_response`; :class:`Sweep` - :func:`~geardyn.hbm_sweep`;
  :class:`Joined` - one response traced from both ends of its range;
* :class:`TimeSweep` - :func:`~geardyn.simulate_sweep` (numerical simulation, NS);
* :class:`Diagram` - :func:`~geardyn.bifurcation`; :class:`CrossCheck` and
  :class:`ImpactScan` - NS run against a diagram (:func:`~geardyn.driveline.diagrams.cross_check`,
  :func:`~geardyn.driveline.diagrams.ns_impact_scan`);
* :class:`Orbits` - :func:`~geardyn.orbit_response` and :func:`~geardyn.orbit_bifurcation`.

A traced result that does not cover its requested range (``completed`` False) is returned
as far as it got, and its entry point also warns: one ``UserWarning`` "<entry point>:
<where it stopped, of the requested range>: <the tracer's stop reason>"
(:func:`~geardyn.driveline.response.warn_incomplete`), at the caller's line, unless
``warn=False``.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from ..engine.result import Result

_field = dataclasses.field


@dataclasses.dataclass(eq=False, repr=False)
class Response(Result):
    """An HBM frequency response (or any branch tabulated by
    :func:`~geardyn.driveline.response.branch_table`)."""

    produced_by = "a result of geardyn.hbm_response() or hbm_sweep()"
    branch: object = None
    """The :class:`~geardyn.engine.continuation.Branch`: harmonics, tangents, exponents
    (``branch.time(i, "d4")``)."""
    stability: str = ""
    """The verdict's name: "floquet", "hill" or "" (none computed)."""
    completed: bool = False
    """The branch reached the end of the requested range."""
    stop_reason: str = ""
    seconds: float = 0.0
    settings: dict = _field(default_factory=dict)
    """``nmax, eta, wbar_start, wbar_end, verify, stability, params`` and the tracer
    options given."""


@dataclasses.dataclass(eq=False, repr=False)
class Sweep(Response):
    """A slow sweep along a response: the rows it visits (column ``branch_index``) and
    where it jumps (``jump``)."""

    direction: str = "up"
    sweep_end: str = ""
    """Why the sweep ends where it does."""


@dataclasses.dataclass(eq=False, repr=False)
class Joined(Response):
    """One response traced from both ends of its range, as one table (column ``piece``: 0
    traced from the start, 1 back from the end); ``branch`` is the first trace's,
    ``completed`` says that one trace covered the range, ``stop_reason`` holds both."""

    covered: bool = False
    """The traces together reach every w_bar of the range (possibly missing solutions
    between their stopping points)."""
    gaps: list = _field(default_factory=list)
    """The w_bar intervals no trace reached."""
    branches: list = _field(default_factory=list)
    """Both traces' branches, by ``piece``."""


@dataclasses.dataclass(eq=False, repr=False)
class TimeSweep(Result):
    """A numerical-simulation sweep, one row per frequency."""

    final_state: list = _field(default_factory=list)
    """The Poincaré state [q, q'] that ends the sweep."""
    direction: str = "up"
    options: dict = _field(default_factory=dict)
    """The :class:`~geardyn.engine.steady.SteadyOptions` used."""


@dataclasses.dataclass(eq=False, repr=False)
class Diagram(Result):
    """An HBM bifurcation diagram in a model parameter (rows in curve order)."""

    produced_by = "the result of geardyn.bifurcation()"
    parameter: str = ""
    nominal: float = np.nan
    """The parameter's nominal value (``value = ratio * nominal``)."""
    wbar: float = np.nan
    nmax: int = 0
    eta: int = 1
    nt: int | None = None
    stability: str = ""
    """The verdict's name (``hbm_solutions_at`` refines with it)."""
    ratio_range: tuple = (np.nan, np.nan)
    b: float = np.nan
    """The backlash of the nominal model (m)."""
    starts: list = _field(default_factory=list)
    """Per start: ``index, ratio, crossing, curve, note``, refined ``d4_max, d4_mean,
    d4_min, stable, X``; failed crossings with a note."""
    curves: list = _field(default_factory=list)
    """Per connected curve, as :attr:`geardyn.engine.curves.Curves.curves`."""
    completed: bool = False
    """Every curve left the range at both ends or is covered by another."""
    stop_reasons: list = _field(default_factory=list)
    folds: list = _field(default_factory=list)
    """``ratio, vertex_ratio, row, branch, curve, d4_max, d4_mean, d4_min``."""
    harmonics: np.ndarray | None = None
    """rows x H x n, the (nmax, eta) layout."""
    lam_scale: float = 1.0
    frequency_branches: list = _field(default_factory=list)
    """Per start ratio, the frequency branch the starts came from: ``ratio, completed,
    stop_reason, points, seconds, solutions``."""
    params: object = None
    """The model the diagram was traced for."""
    seconds: float = 0.0
    options: dict = _field(default_factory=dict)
    """The tracer options given."""


@dataclasses.dataclass(eq=False, repr=False)
class CrossCheck(Result):
    """NS started from HBM states of a diagram, one row per (ratio, start)."""

    parameter: str = ""
    wbar: float = np.nan
    ns_options: dict = _field(default_factory=dict)
    land_tol_mm: float = np.nan


@dataclasses.dataclass(eq=False, repr=False)
class ImpactScan(Result):
    """NS from the high branch of a diagram over scanned ratios (column ``coexisting``:
    the runs from the low and the high branch ended on different motions)."""

    side: str = "above"
    parameter: str = ""
    land_tol_mm: float = np.nan
    bracket: tuple = (None, None)
    """The scanned ratios between which NS from the high branch stops impacting."""
    single_bracket: tuple = (None, None)
    """The scanned ratios between which the two motions become one."""
    coexisting_nominal: bool | None = None
    """Whether the motions differ at ratio 1; run only when they differ at no scanned
    ratio, else None."""


@dataclasses.dataclass(eq=False, repr=False)
class Orbits(Result):
    """Periodic orbits by shooting continuation, rows in branch order."""

    bifurcations: list = _field(default_factory=list)
    """Located points: the parameter, type, multiplier, branch, period, lam_error_bound,
    d4 stats, switched/child."""
    unlocated_or_other: list = _field(default_factory=list)
    cascades: list = _field(default_factory=list)
    """PD points per period and the measured Feigenbaum ratios."""
    branches: list = _field(default_factory=list)
    """Per branch: period, parent, points, stop reason."""
    stop_reasons: list = _field(default_factory=list)
    completed: bool = False
    """Every branch left the range."""
    seconds: float = 0.0
    evaluations: dict = _field(default_factory=dict)
    family: object = None
    """The engine's :class:`~geardyn.engine.orbits.OrbitFamily` (None: nothing traced)."""
    conditioning: dict = _field(default_factory=dict)
    settings: dict = _field(default_factory=dict)
    b: float = np.nan
    impacting_starts: list = _field(default_factory=list)
    """``orbit_response``: each start from an impacting HBM solution (``wbar, d4_max,
    d4_min, regime, run, traced, branch, points, reason``)."""
    parameter: str | None = None
    """``orbit_bifurcation``: the parameter, its nominal value and the fixed w_bar
    (``fixed_wbar``: an ``orbit_response``'s rows have a ``wbar`` column, which it is not)."""
    nominal: float | None = None
    fixed_wbar: float | None = None
