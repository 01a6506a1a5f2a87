"""The evidence a design report shows, gathered with the library's own functions (no plotting).

:func:`gather` runs the analysis (closed forms and blade element), the trim and plant, each
controller's design and its verification at the requested fidelities (margins, Monte Carlo);
:mod:`mavctl.report` lays the result out on pages.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

from tqdm import tqdm

from .analysis import Analysis, analyze
from .closed_loop import SimulationOptions
from .controllers import Controller, bundled_specs, design_for, load_spec
from .errors import ArgumentError, MavctlError
from .floquet import FloquetAnalysis, floquet_analysis
from .plant import Plant, build_plant
from .scenarios import Scenario, load_scenarios
from .signals import FIDELITIES
from .verify import Verification, verify
from .vehicle import Vehicle, load_vehicle


@dataclass(frozen=True)
class ControllerEvidence:
    """One controller of a report.

    spec : str — the spec as given (bundled name or path)
    controller : Controller | None — None when the design failed
    verification : Verification | None — None when the design failed
    error : str | None — why the design failed
    """

    spec: str
    controller: Controller | None
    verification: Verification | None
    error: str | None = None

    @property
    def passed(self) -> bool:
        return self.verification is not None and self.verification.passed


@dataclass(frozen=True)
class ReportData:
    """Everything a report shows.

    vehicle : Vehicle — as loaded (the file's kinematics)
    analytical : Analysis — closed forms at the file's kinematics
    blade_element : Analysis — strip model with the wing-base translation
    blade_element_neglect : Analysis — strip model without it, as the closed forms
    plant : Plant — the analytical hover plant at trim
    controllers : list[ControllerEvidence]
    scenarios : list[Scenario]
    fidelities : tuple[str] — of :data:`mavctl.signals.FIDELITIES`
    floquet : FloquetAnalysis | None — the periodic hover's Floquet modes against the averaged ones
    """

    vehicle: Vehicle
    analytical: Analysis
    blade_element: Analysis
    blade_element_neglect: Analysis
    plant: Plant
    controllers: list[ControllerEvidence]
    scenarios: list[Scenario]
    fidelities: tuple[str, ...]
    floquet: FloquetAnalysis | None = None

    @property
    def passed(self) -> bool:
        return all(c.passed for c in self.controllers)


def _controller_evidence(v: Vehicle, spec: str, plant: Plant, scenarios: Sequence[Scenario],
                         fidelities: Sequence[str], monte_carlo_samples: int,
                         workers: int | None) -> ControllerEvidence:
    try:
        c = design_for(v, spec, plant=plant)
        ver = verify(c, scenarios, tuple(fidelities), SimulationOptions(), margins=True,
                     monte_carlo_samples=monte_carlo_samples, workers=workers)
        return ControllerEvidence(str(spec), c, ver)
    except MavctlError as exc:  # a design that fails is reported, not fatal
        return ControllerEvidence(str(spec), None, None, error=str(exc))


def gather(vehicle: Vehicle | str, specs: Sequence[str] | None = None, fidelities: Sequence[str] = FIDELITIES,
           scenarios: Sequence[Scenario] | None = None, monte_carlo_samples: int = 200, progress: bool = False,
           workers: int | None = None) -> ReportData:
    """Compute everything a report shows (no plotting).

    Parameters are those of :func:`mavctl.report.write_report`; ``progress`` shows a bar on stderr.
    """
    v = load_vehicle(vehicle)
    specs = list(specs) if specs else bundled_specs()
    if not specs:
        raise ArgumentError("no controller specs to report on (none bundled, none given)")
    for s in specs:
        load_spec(s)  # validate every spec before any work is done
    scenarios = load_scenarios() if scenarios is None else list(scenarios)
    bar = tqdm(total=1 + len(specs), desc=f"report {v.name}", unit="step") if progress else None
    plant = build_plant(v)
    plant.require_stabilizable()  # refuse before the analyses and designs, naming the modes
    an = analyze(v, "analytical")
    be = analyze(v, "blade-element", model=plant.model)
    be0 = analyze(v, "blade-element", neglect_base_translation=True)
    floquet = floquet_analysis(plant)
    if bar:
        bar.update(1)
    evidence = []
    for s in specs:
        if bar:
            bar.set_postfix_str(str(s))
        evidence.append(_controller_evidence(v, s, plant, scenarios, fidelities, monte_carlo_samples, workers))
        if bar:
            bar.update(1)
    if bar:
        bar.close()
    return ReportData(vehicle=v, analytical=an, blade_element=be, blade_element_neglect=be0, plant=plant,
                      controllers=evidence, scenarios=scenarios, fidelities=tuple(fidelities), floquet=floquet)
