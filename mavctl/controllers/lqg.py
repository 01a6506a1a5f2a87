"""LQG as a spec: the LQR of the spec's weights run on the estimate from the spec's sensor set.

``type = "lqg"`` takes the weights of an LQR spec and an ``[estimator]`` table (sensor set, estimator
kind, noise overrides; :class:`~mavctl.controllers.spec.EstimatorOptions`).  :func:`design_lqg` returns
the :class:`~mavctl.output_feedback.OutputFeedback` of that LQR: a control law like any other, so
``verify``, reports and Monte Carlo fly it unchanged; its design attributes (K, eigenvalues, margins)
are the LQR's, its sensor noise is seeded with 0.

The sensors, estimator and output-feedback modules come after the controllers in the pipeline; they
import nothing from here, and are imported inside :func:`design_lqg` only.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from ..plant import Plant
from .lqr import design_lqr
from .spec import ControllerSpec


def design_lqg(plant: Plant, spec: ControllerSpec) -> Any:
    """The LQR of ``spec``'s weights on ``plant``, run on the estimate of ``spec.estimator``."""
    from ..output_feedback import output_feedback
    from ..sensors import load_sensors

    options = spec.estimator
    sensors = load_sensors(None if options.sensors == "default" else options.sensors)
    knobs = {k: getattr(options, k) for k in ("process_noise", "wind_noise") if getattr(options, k) is not None}
    sensors = dataclasses.replace(sensors, **knobs)
    lqr = design_lqr(plant, spec)
    return output_feedback(lqr, sensors, seed=0, estimator=options.kind, name=spec.name)
