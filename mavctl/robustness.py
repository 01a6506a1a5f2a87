"""Robustness of a closed loop: the eigenvalue Monte Carlo (the loop margins are in
:mod:`mavctl.margins`).

Monte Carlo: mass, the inertia entries and every nonzero stability and control
derivative are scaled independently by factors uniform in [1 − s, 1 + s] (s = 0.2 by
default); each sample's linear plant is closed with the nominal gain, and the fraction
stable and the worst case (largest spectral radius, discrete; largest real part,
continuous) are reported.  Samples are drawn from the seed in chunks (memory stays bounded;
at most :data:`MAX_SAMPLES`), so the result does not depend on how they are spread over
workers: a local process pool by default, or a Dask cluster (``dask.distributed``) given its
scheduler address (``tcp://`` or ``tls://`` with Dask's TLS settings), which is checked
first and must be trusted — the campaign and its results travel by pickle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import scipy.linalg
from tqdm import tqdm

from .closed_form import flapping_damping
from .controllers.base import Controller, augment_with_integrators
from .errors import ArgumentError
from .jobs import MAX_WORKERS, Executor
from .linear import hover_matrix
from .plant import Plant
from .scheduler import MAX_SAMPLES, check_scheduler
from .signals import STATES
from .vehicle import Vehicle


@dataclass(frozen=True)
class SampleFactors:
    """One Monte Carlo sample: factors [-] on the mass, the inertia entries (Ixx, Iyy, Izz,
    Ixz), the stability derivatives J (6, 6) and the control derivatives P (6, m)."""

    mass: float
    inertia: np.ndarray
    J: np.ndarray
    P: np.ndarray


@dataclass(frozen=True)
class WorstFactors:
    """The factors [-] of the worst sample: mass, inertia (Ixx, Iyy, Izz, Ixz), the nonzero
    stability derivatives (row-major order of J), and the largest |factor − 1| of the
    control derivatives."""

    mass: float
    inertia: list[float]
    stability_derivatives: list[float]
    control_derivatives_max_deviation: float

    def to_dict(self) -> dict[str, Any]:
        return {"mass": self.mass, "inertia": self.inertia, "stability_derivatives": self.stability_derivatives,
                "control_derivatives_max_deviation": self.control_derivatives_max_deviation}


@dataclass(frozen=True)
class MonteCarloResult:
    """samples, fraction_stable, worst (spectral radius or real part), worst_factors (the
    sample's parameter factors), spread, seed."""

    samples: int
    fraction_stable: float
    worst: float
    worst_factors: WorstFactors
    spread: float
    seed: int
    measure: str
    values: np.ndarray

    def to_dict(self) -> dict[str, Any]:
        return {"samples": self.samples, "fraction_stable": self.fraction_stable, "worst": self.worst,
                "measure": self.measure, "spread": self.spread, "seed": self.seed,
                "worst_factors": self.worst_factors.to_dict()}


@dataclass(frozen=True)
class NominalLoop:
    """What a Monte Carlo sample perturbs and closes: the nominal parameters and gain.

    J : (6, 6) stability derivatives ∂(X,Y,Z,L,M,N)/∂(u,v,w,p,q,r) [SI]
    P : (6, m) control derivatives [SI per input unit]
    vehicle : Vehicle (mass [kg] and inertia [kg·m²] are scaled per sample)
    K : (m, n) gain; integral : with the three position integrators
    dt : sample time of a discrete design [s], None for a continuous one
    """

    J: np.ndarray
    P: np.ndarray
    vehicle: Vehicle
    K: np.ndarray
    integral: bool
    dt: float | None


def _nominal(controller: Controller, plant: Plant) -> NominalLoop:
    _f, J, _P = plant.model.averaged_jacobians(np.zeros(6), plant.trim_params)
    J = np.array(J)
    if plant.method == "analytical":
        J = flapping_damping(plant.vehicle, plant.trim.kinematics).jacobian()
    return NominalLoop(J=J, P=plant.control_derivatives, vehicle=plant.vehicle, K=np.asarray(controller.K),
                       integral=controller.integral, dt=controller.dt)


def _closed_loop_measure(nom: NominalLoop, factors: SampleFactors) -> float:
    """Spectral radius (discrete) or largest real part (continuous) of one sample's loop."""
    n0, f = nom.vehicle, factors
    v = replace(n0, mass=n0.mass * f.mass, Ixx=n0.Ixx * f.inertia[0], Iyy=n0.Iyy * f.inertia[1],
                Izz=n0.Izz * f.inertia[2], Ixz=n0.Ixz * f.inertia[3])
    if np.linalg.eigvalsh(v.inertia_matrix).min() <= 0:
        return math.inf
    J = nom.J * f.J
    P = nom.P * f.P
    A = hover_matrix(v, J)
    B = np.zeros((len(STATES), P.shape[1]))
    B[0:3] = P[0:3] / v.mass
    B[3:6] = np.linalg.solve(v.inertia_matrix, P[3:6])
    n, m = B.shape
    dt = nom.dt
    if dt is None:
        Acl, Bcl = A, B
    else:
        M = scipy.linalg.expm(np.block([[A, B], [np.zeros((m, n + m))]]) * dt)
        Acl, Bcl = M[:n, :n], M[:n, n:]
    if nom.integral:
        Acl, Bcl = augment_with_integrators(Acl, Bcl, dt)
    ev = np.linalg.eigvals(Acl - Bcl @ nom.K)
    return float(np.max(np.abs(ev))) if dt is not None else float(np.max(ev.real))


def closed_loop_measures(nom: NominalLoop, factors: list[SampleFactors]) -> np.ndarray:
    """:func:`_closed_loop_measure` of every sample at once: the matrices stacked on a leading
    axis and numpy's batched solve and eigenvalues (the same LAPACK calls per matrix, so the
    values are those of the sample-by-sample loop, bit for bit)."""
    N = len(factors)
    if N == 0:
        return np.zeros(0)
    v0 = nom.vehicle
    mass = v0.mass * np.array([f.mass for f in factors])
    inertia = np.array([f.inertia for f in factors]) * np.array([v0.Ixx, v0.Iyy, v0.Izz, v0.Ixz])
    Jm = np.zeros((N, 3, 3))
    Jm[:, 0, 0], Jm[:, 1, 1], Jm[:, 2, 2] = inertia[:, 0], inertia[:, 1], inertia[:, 2]
    Jm[:, 0, 2] = Jm[:, 2, 0] = -inertia[:, 3]
    valid = np.linalg.eigvalsh(Jm).min(axis=1) > 0
    out = np.full(N, math.inf)
    idx = np.flatnonzero(valid)
    if idx.size == 0:
        return out
    Jm, mass = Jm[idx], mass[idx]
    J = nom.J * np.array([factors[i].J for i in idx])
    P = nom.P * np.array([factors[i].P for i in idx])
    n, m, M = len(STATES), P.shape[2], len(idx)
    A = np.zeros((M, n, n))
    A[:, 0:3, 0:6] = J[:, 0:3, :] / mass[:, None, None]
    A[:, 3:6, 0:6] = np.linalg.solve(Jm, J[:, 3:6, :])
    A += hover_matrix(v0, np.zeros((6, 6)))  # the gravity and kinematics entries (J enters above)
    B = np.zeros((M, n, m))
    B[:, 0:3] = P[:, 0:3] / mass[:, None, None]
    B[:, 3:6] = np.linalg.solve(Jm, P[:, 3:6])
    dt = nom.dt
    if dt is None:
        Acl, Bcl = A, B
    else:
        E = np.zeros((M, n + m, n + m))
        E[:, :n, :n], E[:, :n, n:] = A, B
        Md = np.array([scipy.linalg.expm(e * dt) for e in E])
        Acl, Bcl = Md[:, :n, :n], Md[:, :n, n:]
    if nom.integral:
        k = 3
        Aa = np.zeros((M, n + k, n + k))
        Aa[:, :n, :n] = Acl
        ref_A, _ = augment_with_integrators(np.zeros((n, n)), np.zeros((n, m)), dt)
        Aa += ref_A
        Ba = np.zeros((M, n + k, m))
        Ba[:, :n] = Bcl
        Acl, Bcl = Aa, Ba
    ev = np.linalg.eigvals(Acl - Bcl @ nom.K)
    out[idx] = np.max(np.abs(ev), axis=1) if dt is not None else np.max(ev.real, axis=1)
    return out


def _batch(args):
    nom, batch = args
    return closed_loop_measures(nom, batch).tolist()


#: the largest Monte Carlo campaign [samples]: the values stay in memory (8 bytes each), the
#: factors are drawn and evaluated chunk by chunk
#: samples drawn and evaluated at a time (whole batches of them)
CHUNK_SAMPLES: int = 2_000
#: campaigns up to this size run in this process whatever ``workers`` says: batched, 200
#: samples take about 0.1 s, less than starting a process pool
IN_PROCESS_SAMPLES: int = 2_000


def check_samples(samples: Any) -> int:
    """``samples`` as the size of a Monte Carlo campaign: a whole number in [1, :data:`MAX_SAMPLES`]."""
    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or not 1 <= samples <= MAX_SAMPLES:
        raise ArgumentError(f"Monte Carlo samples must be a whole number in [1, {MAX_SAMPLES}], got {samples!r}")
    return int(samples)


def _factor_chunks(nom: NominalLoop, samples: int, spread: float, seed: int, chunk: int):
    """:func:`draw_factors` in lists of at most ``chunk`` samples, drawn one list at a time
    (the same random stream: the concatenation is :func:`draw_factors`' list)."""
    rng = np.random.default_rng(seed)
    mask_J = nom.J != 0
    mask_P = np.abs(nom.P) > 1e-12 * np.abs(nom.P).max()
    u = lambda shape: rng.uniform(1 - spread, 1 + spread, shape)  # noqa: E731
    for first in range(0, samples, chunk):
        yield [SampleFactors(mass=float(u(())), inertia=u(4), J=np.where(mask_J, u(nom.J.shape), 1.0),
                             P=np.where(mask_P, u(nom.P.shape), 1.0)) for _ in range(min(chunk, samples - first))]


def draw_factors(nom: NominalLoop, samples: int, spread: float, seed: int) -> list[SampleFactors]:
    """Per sample, factors uniform in [1 − spread, 1 + spread] on mass, the four inertia
    entries and every nonzero stability (J) and control (P) derivative; seeded."""
    return [f for chunk in _factor_chunks(nom, samples, spread, seed, max(samples, 1)) for f in chunk]


def _executor(workers: int | None, scheduler: str | None, serial: bool, executor: Executor | None) -> Executor:
    """Where the chunks run: the Dask cluster, else here (``serial``), else ``executor`` or a local pool."""
    if scheduler is not None:
        return Executor(scheduler=scheduler, progress=False)
    if serial:
        return Executor(workers=1, progress=False)
    if executor is not None:
        return executor
    return Executor(workers=None if workers is None else min(workers, MAX_WORKERS), progress=False)


def monte_carlo(controller: Controller, plant: Plant | None = None, samples: int = 500, spread: float = 0.2,
                seed: int = 0, workers: int | None = None, scheduler: str | None = None,
                progress: bool = False, batch_size: int = 50, executor: Executor | None = None) -> MonteCarloResult:
    """Fraction of ±``spread`` parameter perturbations that the nominal gain keeps stable.

    Parameters
    ----------
    controller : Controller
    plant : Plant, optional — the plant whose parameters are perturbed (default the design plant)
    samples, spread, seed : campaign size (1 … :data:`MAX_SAMPLES`), relative half-width, random seed
    workers : processes of the local pool (None: os.cpu_count(); 0 or 1: run in this process, as
        does any campaign of at most :data:`IN_PROCESS_SAMPLES`)
    scheduler : address of a Dask scheduler (``tcp://`` or ``tls://``, e.g. "tcp://10.0.0.5:8786"): run
        the campaign there (checked first, :func:`check_scheduler`; it must be trusted)
    progress : show a tqdm progress bar
    executor : an open :class:`~mavctl.jobs.Executor` for a campaign beyond :data:`IN_PROCESS_SAMPLES`
        (instead of a pool of ``workers``)

    The samples are drawn and evaluated :data:`CHUNK_SAMPLES` at a time, so memory stays bounded;
    the result is the same as drawing them all up front.
    """
    samples = check_samples(samples)
    if not 0 <= spread < 1:
        raise ArgumentError(f"spread must be in [0, 1), got {spread}")
    if scheduler is not None:
        check_scheduler(scheduler)
    plant = controller.plant if plant is None else plant
    nom = _nominal(controller, plant)
    chunk = max(batch_size, CHUNK_SAMPLES // batch_size * batch_size)
    bar = tqdm(total=samples, desc=f"Monte Carlo {plant.vehicle.name}/{controller.name}",
               unit="sample") if progress else None
    values: list[float] = []
    candidates: dict[int, SampleFactors] = {}     # per chunk, its worst sample (the first of the largest)
    serial = workers in (0, 1) or samples <= max(batch_size, IN_PROCESS_SAMPLES)
    with _executor(workers, scheduler, serial, executor) as ex:
        for factors in _factor_chunks(nom, samples, spread, seed, chunk):
            batches = ex.map(_batch, [(nom, factors[i:i + batch_size]) for i in range(0, len(factors), batch_size)],
                             desc="Monte Carlo")
            vals = [x for b in batches for x in b]
            candidates[len(values)] = factors[int(np.argmax(vals))]
            values += vals
            if bar:
                bar.update(len(vals))
    if bar:
        bar.close()
    vals = np.array(values)
    discrete = nom.dt is not None
    stable = vals < 1.0 if discrete else vals < 0.0
    worst = int(np.argmax(vals))
    wf = candidates[max(k for k in candidates if k <= worst)]
    return MonteCarloResult(samples=samples, fraction_stable=float(np.mean(stable)), worst=float(vals[worst]),
                            worst_factors=WorstFactors(
                                mass=wf.mass, inertia=wf.inertia.tolist(),
                                stability_derivatives=wf.J[nom.J != 0].tolist(),
                                control_derivatives_max_deviation=float(np.max(np.abs(wf.P - 1.0)))),
                            spread=spread, seed=seed, measure="spectral radius" if discrete else "max real part",
                            values=vals)
