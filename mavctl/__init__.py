"""mavctl: hover controller design for flapping-wing micro air vehicles.

The package follows the data: vehicle file → :class:`~mavctl.vehicle.Vehicle` →
aerodynamics (:mod:`~mavctl.closed_form` | blade element) → linear hover model
(:mod:`~mavctl.linear`, :mod:`~mavctl.modes`) → trim (:mod:`~mavctl.trim`) → open-loop
analysis (:mod:`~mavctl.analysis`) → plant (:mod:`~mavctl.plant`) → controllers → closed loop →
metrics and verdict (:mod:`~mavctl.verify`) → report (:mod:`~mavctl.evidence`,
:mod:`~mavctl.report`).
"""

__version__ = "0.1.0"

from .errors import MavctlError  # noqa: E402,F401
from .vehicle import Vehicle, load_vehicle, bundled_vehicles  # noqa: E402,F401
