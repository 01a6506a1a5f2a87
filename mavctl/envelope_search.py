"""The envelope's search along one size axis: the largest size a closed-loop run survives, to a tolerance.

A search calls ``passes(size)`` — one closed-loop run — which returns a :class:`Probe`: whether the
run's verdict passed, the criterion of its first failure, and its *severity* σ (the largest value ÷
limit over its criteria: ≤ 1 passes; ``inf`` for divergence; None when unknown, e.g. a run stopped
early).  The pass/fail decision is always the run's verdict; σ only says where to probe next.  The
result is a verified :class:`Bracket`: a size that passed and a size that failed within ``tolerance``
(relative) of it, or the ends — envelope 0 (even the smallest size tried fails) or the largest size
``largest`` passed (no failing size).

Two strategies, the same bracket to the same tolerance:

``"bisect"`` (:func:`bisect_search`)
    double or halve from ``start`` until bracketed, then bisect (arithmetic midpoint) until
    failing ≤ passing × (1 + tolerance): about 8–11 runs for a point.
``"guided"`` (:func:`guided_search`, the default)
    predict the boundary s* from the severities seen — from one run σ ∝ size (s* = s/σ, exact for the
    peak metrics of a linear closed loop), from two runs on a side log σ linear in log s (secant), and
    in a bracket log σ interpolated linearly in log s between its ends (regula falsi) — and probe just
    inside it on the side that closes the bracket: at passing × (1 + tolerance) or failing ÷
    (1 + tolerance) when s* lies between, else at s*(1 ± tolerance/3), replacing the end farther from
    s*.  Safeguards: a guided probe must lie strictly inside what is known, and its expected outcome
    must halve the bracket in log size; after a guided probe whose outcome did not (σ misled), and
    whenever σ is unknown, not finite or not increasing across the bracket, the next probe is a
    doubling, halving or bisection (geometric midpoint) step.  So every other probe at least halves
    the bracket (in log size) as bisection does: never more than about twice bisection's runs, and
    usually 3 (a starting run, one just beyond the boundary, one just inside).

Severities are rounded to 4 significant digits before use: probes then do not depend on the last
bits of a run (a Dask worker's BLAS may split a product differently), and a search is a
deterministic function of the verdicts and the rounded severities.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Mapping

__all__ = ["METHODS", "Bracket", "Probe", "SearchError", "bisect_search", "bracket_problem", "guided_search",
           "search"]

#: the search strategies
METHODS: tuple[str, ...] = ("guided", "bisect")
#: where a guided probe sits inside the predicted boundary, as a share of the tolerance
_INSIDE = 1.0 / 3.0


class SearchError(RuntimeError):
    """A search returned a bracket that is not verified (a defect of the search, not of its input)."""


@dataclass(frozen=True)
class Probe:
    """One run: passed (its verdict), criterion (its first failure; None: passed, or not known), ratios
    (each criterion's value ÷ limit [-], ≤ 1 passes; inf: diverged or never settled; None: not known,
    e.g. a run stopped early).  Its severity σ is the largest ratio."""

    passed: bool
    criterion: str | None = None
    ratios: Mapping[str, float] | None = None

    @property
    def severity(self) -> float | None:
        """σ = the largest ratio (None: not known; 0 without criteria)."""
        return None if self.ratios is None else max(self.ratios.values(), default=0.0)


@dataclass(frozen=True)
class Bracket:
    """The result of a search.  speed : the largest size that passed (0: none did); failing : the
    smallest size that failed (None: ``largest`` passed); criterion : its first failure; runs : the
    calls of ``passes`` the search took; sizes : each probed size, in order."""

    speed: float
    failing: float | None
    criterion: str | None
    runs: int
    sizes: tuple[float, ...]


def bracket_problem(b: Bracket, tolerance: float, smallest: float, largest: float) -> str | None:
    """What is wrong with ``b`` as a verified bracket (None: nothing): failing ≤ speed × (1 + tolerance)
    with speed passing, or speed 0 with a failing size below 2 × ``smallest``, or speed ``largest`` with
    no failing size; the probed sizes must include the ends and number ``runs``."""
    if b.runs != len(b.sizes):
        return f"{b.runs} runs counted but {len(b.sizes)} sizes probed"
    if b.failing is None:
        if b.speed < largest or b.speed not in b.sizes:
            return f"no failing size, but the passing size {b.speed:.6g} is not the largest allowed {largest:.6g}"
        return None
    if b.failing not in b.sizes:
        return f"the failing size {b.failing:.6g} was never probed"
    if b.speed == 0.0:
        return None if b.failing < 2 * smallest else (
            f"envelope 0, but the smallest failing size {b.failing:.6g} is not below 2 × {smallest:.6g}")
    if b.speed not in b.sizes:
        return f"the passing size {b.speed:.6g} was never probed"
    if not b.speed < b.failing <= b.speed * (1 + tolerance):
        return (f"bracket [{b.speed:.6g}, {b.failing:.6g}] is wider than the tolerance {tolerance:g} "
                f"(ratio {b.failing / b.speed:.6g})")
    return None


def _rounded(ratios: Mapping[str, float] | None) -> dict[str, float] | None:
    """The ratios to 4 significant digits (non-finite and non-positive values as they are)."""
    if ratios is None:
        return None
    return {k: (float(f"{v:.4g}") if math.isfinite(v) and v > 0 else float(v)) for k, v in ratios.items()}


class _State:
    """The ends known so far: the largest passing and smallest failing sizes, their ratios, and the
    previous end on each side (for the secant)."""

    def __init__(self, passes: Callable[[float], Probe]):
        self._passes = passes
        self.sizes: list[float] = []
        self.lo: float | None = None
        self.hi: float | None = None
        self.crit: str | None = None
        self.r_lo: dict[str, float] | None = None
        self.r_hi: dict[str, float] | None = None
        self.prev_lo: tuple[float, dict[str, float] | None] | None = None
        self.prev_hi: tuple[float, dict[str, float] | None] | None = None

    def probe(self, size: float) -> bool:
        r = self._passes(size)
        self.sizes.append(size)
        ratios = _rounded(r.ratios)
        if r.passed:
            if self.lo is not None:
                self.prev_lo = (self.lo, self.r_lo)
            self.lo, self.r_lo = size, ratios
        else:
            if self.hi is not None:
                self.prev_hi = (self.hi, self.r_hi)
            self.hi, self.r_hi, self.crit = size, ratios, r.criterion
        return r.passed

    def width(self) -> float:
        """log(hi/lo), inf while open."""
        return math.inf if self.lo is None or self.hi is None else math.log(self.hi / self.lo)

    def result(self, speed: float | None = None) -> Bracket:
        return Bracket(self.lo if speed is None else speed, self.hi, self.crit, len(self.sizes), tuple(self.sizes))


def bisect_search(passes: Callable[[float], Probe], start: float, tolerance: float, smallest: float,
                  largest: float) -> Bracket:
    """Bracket by doubling or halving from ``start``, then bisect until failing ≤ passing × (1 + tolerance)."""
    st = _State(passes)
    st.probe(start)
    while st.hi is None:
        if st.lo >= largest:
            return st.result()
        st.probe(min(2 * st.lo, largest))
    while st.lo is None:
        if 0.5 * st.hi < smallest:
            return st.result(0.0)
        st.probe(0.5 * st.hi)
    while st.hi > st.lo * (1 + tolerance):
        st.probe(0.5 * (st.lo + st.hi))
    return st.result()


def _finite(v: float | None) -> bool:
    return v is not None and 0 < v < math.inf


def _secant(sa: float, va: float, sb: float, vb: float) -> float | None:
    """The size where a ratio is 1 on the line through (log s, log ratio) of (sa, va) and (sb, vb)
    (None: no rising line through finite, positive ratios)."""
    if not (_finite(va) and _finite(vb)) or sa == sb or va == vb:
        return None
    slope = (math.log(vb) - math.log(va)) / (math.log(sb) - math.log(sa))
    if slope <= 0:
        return None
    return math.exp(math.log(sa) - math.log(va) / slope)


def _crossing(end: float, ratio: float, prev: tuple[float, dict[str, float] | None] | None, key: str) -> float:
    """Where one criterion's ratio reaches 1, from one side of the boundary: the secant through this end
    and the previous one on the same side, else ratio ∝ size."""
    guess = None if prev is None or prev[1] is None else _secant(prev[0], prev[1].get(key, math.nan), end, ratio)
    return end / ratio if guess is None else guess


def _prediction(st: _State) -> float | None:
    """The predicted boundary s*: the smallest size at which a criterion's ratio is predicted to reach
    1 (the boundary of σ = the largest ratio), ignoring a criterion at or past its limit in a passing
    run (an applied input pinned at its range) — None: the ratios do not predict one."""
    if st.lo is not None and st.hi is not None:
        if st.r_lo is None or st.r_hi is None:
            return None
        cross = [_secant(st.lo, st.r_lo[k], st.hi, v) for k, v in st.r_hi.items()
                 if v > 1 and k in st.r_lo and st.r_lo[k] < 1]
    elif st.hi is None:                  # passing runs only: the first criterion to reach its limit
        if st.r_lo is None:
            return None
        cross = [_crossing(st.lo, v, st.prev_lo, k) for k, v in st.r_lo.items() if _finite(v) and v < 1]
    else:                                # failing runs only: below every criterion's crossing
        if st.r_hi is None or any(not math.isfinite(v) for v in st.r_hi.values()):
            return None
        cross = [_crossing(st.hi, v, st.prev_hi, k) for k, v in st.r_hi.items() if v > 1]
    cross = [c for c in cross if c is not None]
    return min(cross) if cross else None


def _guided_probe(st: _State, tolerance: float, smallest: float, largest: float) -> float | None:
    """The next guided probe (None: bisect, double or halve instead)."""
    target = _prediction(st)
    if target is None or not math.isfinite(target) or target <= 0:
        return None
    r = 1 + tolerance
    if st.hi is None:                                   # open above: a probe expected to fail
        p = st.lo * r if st.lo * r >= target else target * (1 + _INSIDE * tolerance)
        p = min(p, largest)
        return p if p > st.lo else None
    if st.lo is None:                                   # open below: a probe expected to pass
        p = st.hi / r if st.hi / r <= target else target * (1 - _INSIDE * tolerance)
        p = max(p, smallest)
        return p if p < st.hi else None
    if st.hi / r <= target:                             # a pass at hi / r closes the bracket
        p, expect = st.hi / r * (1 + 1e-12), True
    elif st.lo * r >= target:                           # a failure at lo × r closes it
        p, expect = st.lo * r, False
    elif math.log(st.hi / target) >= math.log(target / st.lo):   # replace the farther end
        p, expect = target * (1 + _INSIDE * tolerance), False
    else:
        p, expect = target * (1 - _INSIDE * tolerance), True
    if not st.lo < p < st.hi:
        return None
    after = math.log(st.hi / p) if expect else math.log(p / st.lo)
    return p if after <= 0.5 * st.width() else None


def _fallback(st: _State) -> float:
    """Today's step: double (open above), halve (open below), else the geometric midpoint."""
    if st.hi is None:
        return 2 * st.lo
    if st.lo is None:
        return 0.5 * st.hi
    return math.sqrt(st.lo * st.hi)


def guided_search(passes: Callable[[float], Probe], start: float, tolerance: float, smallest: float,
                  largest: float) -> Bracket:
    """The bracket of :func:`bisect_search`, probed where the severities predict the boundary (module
    docstring); the same ends (0, ``largest``) and the same tolerance."""
    st = _State(passes)
    st.probe(start)
    guided_ok = True            # the previous guided probe did what it was expected to
    while True:
        if st.lo is not None and st.hi is not None and st.hi <= st.lo * (1 + tolerance):
            return st.result()
        if st.hi is None and st.lo >= largest:
            return st.result()
        p = _guided_probe(st, tolerance, smallest, largest) if guided_ok else None
        if p is None:
            guided_ok = True
            p = _fallback(st)
            if st.hi is None:
                p = min(p, largest)
            elif st.lo is None and p < smallest:
                return st.result(0.0)
            st.probe(p)
            continue
        before, was_open = st.width(), st.lo is None or st.hi is None
        st.probe(p)
        guided_ok = (st.lo is not None and st.hi is not None) if was_open else st.width() <= 0.5 * before


def search(passes: Callable[[float], Probe], start: float, tolerance: float, smallest: float, largest: float,
           method: str = "guided") -> Bracket:
    """The verified bracket of ``method`` (:data:`METHODS`) from ``start`` (clamped to [smallest, largest]);
    :class:`SearchError` when the search's bracket is not verified (:func:`bracket_problem`)."""
    fn = {"guided": guided_search, "bisect": bisect_search}[method]
    b = fn(passes, min(max(start, smallest), largest), tolerance, smallest, largest)
    problem = bracket_problem(b, tolerance, smallest, largest)
    if problem is not None:
        raise SearchError(f"envelope search ({method}): {problem}")
    return b
