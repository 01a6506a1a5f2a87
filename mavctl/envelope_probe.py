"""One run of an envelope search: its verdict, its first failure and the ratios that guide the search.

:func:`survives` runs a scenario and judges it (:func:`mavctl.metrics.verdict`); :func:`probe` adds
:func:`guide_ratios`, each criterion's value ÷ limit as the search (:mod:`mavctl.envelope_search`) uses
it.  ``early_exit`` stops a run as soon as a criterion that can only get worse has failed
(:class:`_Watched`): the verdict is the full run's, but the first failure and the ratios are not known.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .closed_loop import Run, simulate
from .envelope_search import Probe
from .metrics import _ATTITUDE, Metrics, _above, compute_metrics, criterion_ratios, normalised_error, verdict
from .plant import Plant
from .scenario_kinds import Scenario

__all__ = ["exceeds", "guide_ratios", "probe", "survives"]


def _criterion(failure: Any) -> str:
    """The name of a verdict failure (a structured record's ``criterion``, else its text)."""
    return str(getattr(failure, "criterion", failure))


def exceeds(value: float, limit: float) -> bool:
    """``value`` fails the verdict's limit ``limit`` (beyond its round-off allowance)."""
    return bool(_above("", value, limit, "", ""))


class _Failed(Exception):
    """A run stopped early: a criterion that can only get worse has already failed."""


class _Watched:
    """``law`` stopping its run (raising :class:`_Failed`) as soon as one of the verdict's criteria that
    can only get worse has failed: the attitude of a sampled state past ``attitude_limit`` (the peak
    attitude is at least that), or a command past ``1 + input_excess`` of its limit (the peak command is
    at least that) — with the verdict's own round-off allowance.  A diverging run already stops in
    :func:`mavctl.closed_loop.simulate`."""

    def __init__(self, law: Any, scenario: Scenario, plant: Plant):
        self._law = law
        c = scenario.criteria
        self._attitude = c.attitude_limit
        self._command = None if c.input_excess is None else 1.0 + c.input_excess
        self._limit = np.maximum(np.abs(plant.limits.lower), np.abs(plant.limits.upper))

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_"):
            raise AttributeError(name)
        return getattr(self._law, name)

    def reset(self) -> None:
        self._law.reset()

    def step(self, x: np.ndarray, reference: np.ndarray | None = None) -> np.ndarray:
        if self._attitude is not None and exceeds(float(np.max(np.abs(x[_ATTITUDE]))), self._attitude):
            raise _Failed
        u = self._law.step(x, reference)
        if self._command is not None and exceeds(float(np.max(np.abs(np.asarray(u, dtype=float)) / self._limit)),
                                                 self._command):
            raise _Failed
        return u


#: metrics that never exceed a bound (the applied input is clipped to its range; a share is ≤ 1): a
#: criterion whose limit is at or above it cannot fail, and its ratio, pinned at 1, would mislead
_BOUNDED = {"max_peak_input": 1.0, "max_rms_input": 1.0, "max_saturation_fraction": 1.0}


def guide_ratios(metrics: Metrics, run: Run, plant: Plant) -> dict[str, float]:
    """What the search is guided by: each criterion's value ÷ limit (:func:`mavctl.metrics.criterion_ratios`;
    inf for divergence) [-] — with the settling criteria measured continuously: the largest normalised
    error from the settling limit on, ÷ the settling tolerance (≤ 1 exactly when the run settled within
    the limit; proportional to the size for a linear closed loop, where the settling time itself is a
    step function of it) — and without the criteria that cannot fail (:data:`_BOUNDED`).  The run's
    severity σ is the largest; the verdict decides pass or fail."""
    c, dt = run.scenario.criteria, plant.dt
    ratios = {k: r for k, r in criterion_ratios(metrics, run).items()
              if not (k in _BOUNDED and getattr(c, k) >= _BOUNDED[k])}
    limits = {"settle_wingbeats": c.settle_wingbeats,
              "settle_seconds": None if c.settle_seconds is None else c.settle_seconds / dt}
    e = None
    for key, beats in limits.items():
        if key not in ratios or beats is None or metrics.diverged:
            continue
        e = normalised_error(run, plant) if e is None else e
        tail = e[run.scenario.onset_beat + math.floor(beats):]
        if len(tail) and np.isfinite(tail).all():
            ratios[key] = float(np.max(tail)) / c.settle_tolerance
    return ratios


def probe(controller: Any, scenario: Scenario, fidelity: str, plant: Plant, early_exit: bool = False) -> Probe:
    """One run of ``scenario``: its verdict, first failure and :func:`guide_ratios` (none for a run stopped early)."""
    if early_exit:
        try:
            run = simulate(_Watched(controller, scenario, plant), scenario, fidelity, plant)
        except _Failed:
            return Probe(False)
    else:
        run = simulate(controller, scenario, fidelity, plant)
    m = compute_metrics(run, plant)
    v = verdict(m, run)
    return Probe(v.passed, None if v.passed else _criterion(v.failures[0]), guide_ratios(m, run, plant))


def survives(controller: Any, scenario: Scenario, fidelity: str, plant: Plant,
             early_exit: bool = False) -> tuple[bool, str | None]:
    """Whether the run of ``scenario`` passes its verdict, and the first failure if not.

    ``early_exit``: stop the run as soon as a criterion that can only get worse has failed
    (:class:`_Watched`); the verdict is then exactly the full run's, but the first failure is not
    known (None) — the full run names it."""
    p = probe(controller, scenario, fidelity, plant, early_exit)
    return p.passed, p.criterion
