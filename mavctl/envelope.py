"""Gust-tolerance envelopes: the largest disturbance a controller survives.

For each family of disturbance — a 1-cosine gust along ±x, ±y, ±z at a fixed duration
(``gust``) and across durations (``gust_curve``, the envelope curve), a steady wind step
per axis (``wind_step``) and Dryden-form turbulence (``turbulence``, its intensity) — the
largest size (peak gust speed, wind speed, turbulence std) at which the run still
*survives*: the scenario's verdict (:func:`mavctl.metrics.compute_metrics` and
:func:`mavctl.metrics.verdict`, whatever criteria the scenario has) passes.

The scenarios are the default scenario file's (or a given list's) first ``gust``,
``wind_step`` and ``turbulence`` entries with their size, direction and duration replaced
(``dataclasses.replace``), so they keep that file's criteria, start beat and run length
(a longer gust gets a longer run, keeping the same tail after it).  Each point's search
(:mod:`mavctl.envelope_search`) starts at the template's size and ends with a surviving size
and a failing one within ``tolerance`` (relative) of it; by default it probes where the runs'
ratios of value ÷ limit (:func:`mavctl.envelope_probe.guide_ratios`) predict the boundary —
usually 3 runs a point — and falls back to doubling, halving and bisection steps where they do
not (``search="bisect"``: those steps alone, 8–11 runs a point).  A controller that
fails at the smallest size tried (``min_speed_U``) has envelope 0; one that survives the
largest (``max_speed_U``) is reported at that size with no failing criterion.

Sizes are in U, the mean flapping speed 2ΦnR r̂2, and in m/s.  With ``workers > 1`` the
points are searched in a process pool (or on a Dask cluster given its scheduler
address, as the Monte Carlo); each worker rebuilds the controller from the
vehicle and spec (small picklable job specs) — the results equal the serial ones.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from typing import Any, Sequence

from . import __version__
from .controllers import Controller
from .envelope_probe import guide_ratios, probe, survives
from .envelope_search import METHODS
from .envelope_search import search as run_search
from .errors import ArgumentError
from .jobs import MAX_WORKERS, Executor, Job, JobGraph
from .plant import Plant
from .scenario_kinds import GustScenario, Scaled, Scenario, TurbulenceScenario, WindStepScenario
from .scenarios import load_scenarios
from .signals import FIDELITIES
from .sources import LoopSource

__all__ = ["DIRECTIONS", "DURATIONS", "FAMILIES", "Envelope", "EnvelopePoint", "envelope", "envelope_scenario",
           "finish_envelope", "format_envelope", "guide_ratios", "submit_envelope", "survives"]

#: the disturbance families, in report order
FAMILIES: tuple[str, ...] = ("gust", "gust_curve", "wind_step", "turbulence")
#: the world-frame directions of the gusts and wind steps
DIRECTIONS: dict[str, tuple[float, float, float]] = {
    "+x": (1.0, 0.0, 0.0), "-x": (-1.0, 0.0, 0.0), "+y": (0.0, 1.0, 0.0),
    "-y": (0.0, -1.0, 0.0), "+z": (0.0, 0.0, 1.0), "-z": (0.0, 0.0, -1.0)}
#: the gust durations of the envelope curve [wingbeats]
DURATIONS: tuple[float, ...] = (5.0, 10.0, 20.0, 50.0, 100.0)
#: the default directions of each family ("along" for turbulence: the template's direction)
_FAMILY_DIRECTIONS = {"gust": tuple(DIRECTIONS), "gust_curve": tuple(DIRECTIONS),
                      "wind_step": ("+x", "+y", "+z"), "turbulence": ("along",)}
_KIND = {"gust": GustScenario, "gust_curve": GustScenario, "wind_step": WindStepScenario,
         "turbulence": TurbulenceScenario}

#: the units of the JSON's quantities
_UNITS = {"speed_U": "U (mean flapping speed)", "speed_m_per_s": "m/s", "failing_speed_U": "U",
          "duration_beats": "wingbeats", "U_m_per_s": "m/s", "tolerance": "relative"}


@dataclass(frozen=True)
class EnvelopePoint:
    """The envelope of one family, direction, fidelity (and gust duration).

    speed_U / speed_m_per_s : the largest size that survives [U] / [m/s] (0: none tried did)
    failing_speed_U : the smallest size found failing [U] (None: survived ``max_speed_U``)
    criterion : the verdict's first failure at ``failing_speed_U`` (None if none failed)
    duration_beats : the gust's duration [wingbeats] (None for wind steps and turbulence)
    runs : closed-loop simulations the search took
    """

    family: str
    direction: str
    fidelity: str
    duration_beats: float | None
    speed_U: float
    speed_m_per_s: float
    failing_speed_U: float | None
    criterion: str | None
    runs: int

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class Envelope:
    """A controller's envelope: one :class:`EnvelopePoint` per family, direction, fidelity
    (and duration, for the curve).  U : the vehicle's mean flapping speed [m/s]."""

    controller: str
    vehicle: str
    U: float
    tolerance: float
    points: tuple[EnvelopePoint, ...]

    def select(self, family: str, fidelity: str = "linear") -> list[EnvelopePoint]:
        """The points of one family at one fidelity."""
        return [p for p in self.points if p.family == family and p.fidelity == fidelity]

    def worst(self, family: str = "gust", fidelity: str = "linear") -> EnvelopePoint:
        """The direction with the smallest envelope (for ``gust``: at the fixed duration)."""
        pts = self.select(family, fidelity)
        if not pts:
            raise ArgumentError(f"the envelope has no {family!r} points at the {fidelity} fidelity")
        return min(pts, key=lambda p: p.speed_U)

    def to_dict(self) -> dict[str, Any]:
        return {"mavctl_version": __version__, "schema": 1, "controller": self.controller, "plant": self.vehicle,
                "U_m_per_s": self.U, "tolerance": self.tolerance, "units": _UNITS,
                "entries": [p.to_dict() for p in self.points]}


# -- one search --------------------------------------------------------------------------

@dataclass(frozen=True)
class _Point:
    """What one search is for (picklable)."""

    family: str
    direction: str
    fidelity: str
    duration_beats: float | None


@dataclass(frozen=True)
class _Search:
    """How to search: tolerance and size limits [U], the template scenarios by family, early exit, the
    method (:data:`mavctl.envelope_search.METHODS`)."""

    tolerance: float
    min_speed_U: float
    max_speed_U: float
    templates: dict[str, Scenario]
    early_exit: bool = False
    method: str = "guided"


def _templates(scenarios: Sequence[Scenario] | None, families: Sequence[str]) -> dict[str, Scenario]:
    """The first scenario of the kind of each family (default: the shipped scenario file)."""
    scenarios = load_scenarios() if scenarios is None else list(scenarios)
    out = {}
    for family in families:
        kind = _KIND[family]
        found = [s for s in scenarios if type(s) is kind]
        if not found:
            raise ArgumentError(f"envelope: the scenarios have no '{kind.kind}' entry to build the {family!r} "
                                "family from")
        out[family] = found[0]
    return out


def scenario_of(template: Scenario, point: "_Point | EnvelopePoint", size_U: float) -> Scenario:
    """The template with size ``size_U`` [U] and the point's direction and duration."""
    changes: dict[str, Any] = {"speed": Scaled(size_U, "U"),
                               "name": f"envelope_{point.family}_{point.direction}_{size_U:.6g}U"}
    if point.direction in DIRECTIONS:
        changes["direction"] = DIRECTIONS[point.direction]
    if point.duration_beats is not None:
        tail = template.beats - template.start_beat - math.ceil(template.duration_beats)
        changes["duration_beats"] = point.duration_beats
        changes["beats"] = max(template.beats, template.start_beat + math.ceil(point.duration_beats) + tail)
    return replace(template, **changes)


def envelope_scenario(point: EnvelopePoint, size_U: float, scenarios: Sequence[Scenario] | None = None) -> Scenario:
    """The scenario an envelope search runs for ``point`` at size ``size_U`` [U] (templates:
    ``scenarios``, default the shipped file) — to re-run a point just inside or beyond it."""
    return scenario_of(_templates(scenarios, (point.family,))[point.family], point, size_U)


def _search_point(controller: Any, plant: Plant, point: _Point, search: _Search) -> EnvelopePoint:
    template = search.templates[point.family]
    b = run_search(lambda s: probe(controller, scenario_of(template, point, s), point.fidelity, plant,
                                    early_exit=search.early_exit),
                   template.speed.si(plant.vehicle) / plant.vehicle.mean_flapping_speed, search.tolerance,
                   search.min_speed_U, search.max_speed_U, search.method)
    crit = b.criterion
    if b.failing is not None and crit is None:   # stopped early: the full run names its first failure
        crit = survives(controller, scenario_of(template, point, b.failing), point.fidelity, plant)[1]
    return EnvelopePoint(family=point.family, direction=point.direction, fidelity=point.fidelity,
                         duration_beats=point.duration_beats, speed_U=b.speed,
                         speed_m_per_s=b.speed * plant.vehicle.mean_flapping_speed, failing_speed_U=b.failing,
                         criterion=crit, runs=b.runs)


# -- workers -----------------------------------------------------------------------------

def _job(args: tuple[LoopSource, _Point, _Search]) -> EnvelopePoint:
    source, point, search = args
    controller, plant = source.build()
    return _search_point(controller, plant, point, search)


def _points(families: Sequence[str], fidelities: Sequence[str], duration: float,
            durations: Sequence[float], directions: Sequence[str] | None) -> list[_Point]:
    out = []
    for family in families:
        dirs = _FAMILY_DIRECTIONS[family] if directions is None or family == "turbulence" else directions
        durs: Sequence[float | None] = {"gust": (duration,), "gust_curve": durations}.get(family, (None,))
        out += [_Point(family, d, f, None if t is None else float(t)) for f in fidelities for d in dirs for t in durs]
    return out


def _check(families, fidelities, tolerance, directions, workers, min_speed_U, max_speed_U, search="guided") -> None:
    for name, given, allowed in (("family", families, FAMILIES), ("fidelity", fidelities, FIDELITIES),
                                 ("direction", directions or (), tuple(DIRECTIONS))):
        bad = [g for g in given if g not in allowed]
        if bad:
            raise ArgumentError(f"envelope: {name} {bad[0]!r} is not known (allowed: {', '.join(allowed)})")
    if not families or not fidelities:
        raise ArgumentError("envelope: give at least one family and one fidelity")
    if not (isinstance(tolerance, (int, float)) and 0 < tolerance < 1):
        raise ArgumentError(f"envelope: tolerance must be in (0, 1) (relative), got {tolerance!r}")
    if not 0 < min_speed_U < max_speed_U:
        raise ArgumentError(f"envelope: need 0 < min_speed_U < max_speed_U, got {min_speed_U!r}, {max_speed_U!r}")
    if not isinstance(workers, int) or workers < 1:
        raise ArgumentError(f"envelope: workers must be a whole number >= 1, got {workers!r}")
    if search not in METHODS:
        raise ArgumentError(f"envelope: search {search!r} is not known (allowed: {', '.join(METHODS)})")


@dataclass
class PendingEnvelope:
    """An envelope whose point searches are submitted (:func:`submit_envelope`), not yet collected."""

    controller: str
    plant: Plant
    tolerance: float
    points: list[Job]


def submit_envelope(controller: Any, graph: JobGraph, families: Sequence[str] | None = None,
                    fidelities: Sequence[str] = ("linear",), *, tolerance: float = 0.02, plant: Plant | None = None,
                    duration_beats: float = 20.0, durations: Sequence[float] = DURATIONS,
                    directions: Sequence[str] | None = None, scenarios: Sequence[Scenario] | None = None,
                    min_speed_U: float = 1e-4, max_speed_U: float = 10.0, early_exit: bool = False,
                    search: str = "guided") -> PendingEnvelope:
    """Submit one job per envelope point (its whole search) to ``graph``; the
    arguments are :func:`envelope`'s.  On a pool or a cluster the workers rebuild the loop from its
    :class:`~mavctl.sources.LoopSource` (a controller without one is refused); in this process the
    searches run when collected (:func:`finish_envelope`)."""
    families = tuple(FAMILIES if families is None else families)
    _check(families, tuple(fidelities), tolerance, directions, 1, min_speed_U, max_speed_U, search)
    plant = controller.plant if plant is None else plant
    how = _Search(tolerance=float(tolerance), min_speed_U=min_speed_U, max_speed_U=max_speed_U,
                  templates=_templates(scenarios, families), early_exit=bool(early_exit), method=search)
    points = _points(families, tuple(fidelities), duration_beats, durations, directions)
    if graph.executor.serial:
        jobs = [graph.here(lambda p=p: _search_point(controller, plant, p, how)) for p in points]
    else:
        source = LoopSource.of(controller, plant)
        if source is None:
            raise ArgumentError(f"envelope: controller {controller.name!r} has no spec for the workers to rebuild it "
                                "from (workers = 1 runs it here)")
        jobs = [graph.submit(_job, (source, p, how)) for p in points]
    return PendingEnvelope(controller.name, plant, float(tolerance), jobs)


def finish_envelope(pending: PendingEnvelope) -> Envelope:
    """Collect the points of :func:`submit_envelope` (waiting for them)."""
    v = pending.plant.vehicle
    return Envelope(controller=pending.controller, vehicle=v.name, U=v.mean_flapping_speed,
                    tolerance=pending.tolerance, points=tuple(j.result() for j in pending.points))


def envelope(controller: Controller, families: Sequence[str] | None = None, fidelities: Sequence[str] = ("linear",),
             *, tolerance: float = 0.02, plant: Plant | None = None, workers: int = 1, duration_beats: float = 20.0,
             durations: Sequence[float] = DURATIONS, directions: Sequence[str] | None = None,
             scenarios: Sequence[Scenario] | None = None, min_speed_U: float = 1e-4,
             max_speed_U: float = 10.0, scheduler: str | None = None,
             executor: Executor | None = None, early_exit: bool = False, search: str = "guided") -> Envelope:
    """The largest disturbance of each family that ``controller`` survives.

    Parameters
    ----------
    controller : Controller — designed from a spec when ``workers > 1`` (workers rebuild it)
    families : subset of :data:`FAMILIES` (default all)
    fidelities : subset of :data:`~mavctl.signals.FIDELITIES`
    tolerance : relative width of the final bracket [-]
    plant : the simulated plant (default the design plant); e.g. with other input limits
    workers : processes of a local pool (1: here)
    scheduler : address of a Dask scheduler (e.g. "tcp://10.0.0.5:8786"): search the points there
    executor : an open :class:`~mavctl.jobs.Executor` to search on instead of ``workers``/``scheduler``
    duration_beats : the ``gust`` family's duration; durations : the ``gust_curve``'s [wingbeats]
    directions : gust and wind-step directions, keys of :data:`DIRECTIONS` (default: ±x, ±y,
        ±z for gusts, +x, +y, +z for wind steps)
    scenarios : the templates (default: the shipped scenario file)
    min_speed_U, max_speed_U : the search's smallest and largest size [U]
    early_exit : stop each run as soon as a criterion that can only get worse has failed (see
        :func:`survives`; each verdict is exactly the full run's — the final failing size is re-run in
        full to name its first failure).  Off by default: on the fruit fly's LQR and MPC the gusts fail
        by settling and saturation, which it does not catch, so it saved nothing there; and a stopped
        run has no ratios to guide the search, so the guided search then takes bisection steps (with
        ``search="bisect"`` the envelope is exactly the full runs'; guided, the same boundary to the
        tolerance, in more runs: e.g. 7–8 runs a point against 3 without early exit).
    search : how each point is searched (:data:`mavctl.envelope_search.METHODS`): ``"guided"`` (default)
        probes where the runs' severities predict the boundary, ``"bisect"`` doubles or halves, then
        bisects — the same verified bracket to the same tolerance (:mod:`mavctl.envelope_search`)
    """
    families = tuple(FAMILIES if families is None else families)
    _check(families, tuple(fidelities), tolerance, directions, workers, min_speed_U, max_speed_U, search)
    one = len(_points(families, tuple(fidelities), duration_beats, durations, directions)) == 1
    ex = executor if executor is not None else Executor(workers=1 if one and scheduler is None else
                                                         min(workers, MAX_WORKERS), scheduler=scheduler, progress=False)
    with ex, JobGraph(ex, "envelope", progress=False) as graph:
        pending = submit_envelope(controller, graph, families, fidelities, tolerance=tolerance, plant=plant,
                                  duration_beats=duration_beats, durations=durations, directions=directions,
                                  scenarios=scenarios, min_speed_U=min_speed_U, max_speed_U=max_speed_U,
                                  early_exit=early_exit, search=search)
        return finish_envelope(pending)


# -- command line ------------------------------------------------------------------------

def format_envelope(env: Envelope) -> str:
    """An aligned text table of the envelope."""
    head = f"{'family':<11} {'direction':<9} {'fidelity':<9} {'beats':>6} {'speed [U]':>10} {'[m/s]':>9}  fails beyond"
    rows = [f"envelope of {env.controller} on {env.vehicle} (U = {env.U:.4g} m/s, tolerance {env.tolerance:.0%})", head]
    for p in env.points:
        beats = "" if p.duration_beats is None else f"{p.duration_beats:g}"
        rows.append(f"{p.family:<11} {p.direction:<9} {p.fidelity:<9} {beats:>6} {p.speed_U:>10.4g} "
                    f"{p.speed_m_per_s:>9.4g}  {p.criterion or '(survived the largest size tried)'}")
    return "\n".join(rows)
