"""The analytical hover model for a whole batch of designs at once.

The same quantities as :func:`mavctl.analysis.analyze` with the analytical method and a
hover trim — the closed forms (:mod:`mavctl.closed_form`), the hover trim, the hover
matrix of eq. (27) (:mod:`mavctl.linear`) and the paper's modes (:mod:`mavctl.modes`) —
evaluated with numpy over a leading batch axis, with no Python loop per design.

The trim is the strip model's (:mod:`mavctl.trim`) in closed form: at hover the
cycle-averaged wrench of the normal-force strip model depends on the chord only through
the moments c̄R³r̂2² and c̄R⁴r̂3³, so per wing, with φ̇ = dφ/dt, s_m = −1 on the downstroke
and +1 on the upstroke, and side sign s::

    Z = ½ρ c̄R³r̂2² ⟨C_N cos α φ̇²⟩            X = ½ρ c̄R³r̂2² ⟨C_N sin α s_m cos φ φ̇²⟩
    Y = ½ρ c̄R³r̂2² ⟨s C_N sin α s_m sin φ φ̇²⟩
    L = s·½ρ c̄R⁴r̂3³ ⟨C_N cos α cos φ φ̇²⟩ − l1 Y    M = l1 X + ½ρ c̄R⁴r̂3³ ⟨C_N cos α sin φ φ̇²⟩
    N = −s·½ρ c̄R⁴r̂3³ ⟨C_N sin α s_m φ̇²⟩

averaged on the strip model's Gauss–Legendre nodes (24 per half-stroke).  The lift is
∝ Φ²n² at fixed η, σ, so a symmetric trim is one square root; otherwise (σ ≠ 0.5) Newton
on the trim variable and the stroke offset φ0, with the derivatives in closed form.  The
control matrix B comes from the same derivatives.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from . import closed_form as cf
from . import coefficients as coef
from . import kinematics as kin
from .vehicle import Vehicle

#: The numeric :class:`~mavctl.vehicle.Vehicle` fields a batch carries, one value per design.
FIELDS: tuple[str, ...] = (
    "mass", "body_length", "wing_base_height", "Ixx", "Iyy", "Izz", "Ixz", "wing_length", "mean_chord",
    "r1", "r2", "r3", "flap_frequency", "stroke_amplitude", "stroke_offset", "split_cycle",
    "rotation_amplitude", "air_density", "gravity", "max_stroke_amplitude", "max_flap_frequency")

#: Gauss–Legendre nodes per half-stroke: closed forms (as closed_form.flapping_damping), trim
#: and B (as the strip model, blade_element.BladeElementModel).
DAMPING_POINTS, WRENCH_POINTS = 64, 24

@dataclass(frozen=True)
class Designs:
    """A batch of vehicles: ``base`` with the :data:`FIELDS` replaced by (B,) arrays, SI.

    base : Vehicle — everything not varied (name, inputs, limits, trim variable)
    values : dict[str, (B,) array] — every field of :data:`FIELDS`
    """

    base: Vehicle
    values: dict[str, np.ndarray]

    @classmethod
    def from_vehicle(cls, base: Vehicle, **arrays) -> "Designs":
        """``base`` repeated, with some fields given as arrays (broadcast to one length)."""
        unknown = sorted(set(arrays) - set(FIELDS))
        if unknown:
            raise KeyError(f"not batch fields: {', '.join(unknown)} (known: {', '.join(FIELDS)})")
        size = np.broadcast(*[np.atleast_1d(np.asarray(a, float)) for a in arrays.values()]).shape if arrays else (1,)
        vals = {f: np.broadcast_to(np.asarray(arrays.get(f, getattr(base, f)), float), size).copy() for f in FIELDS}
        return cls(base, vals)

    @classmethod
    def from_vehicles(cls, vehicles: list[Vehicle]) -> "Designs":
        return cls(vehicles[0], {f: np.array([getattr(v, f) for v in vehicles], float) for f in FIELDS})

    def __getattr__(self, name: str) -> np.ndarray:
        if name in FIELDS:
            return self.values[name]
        raise AttributeError(name)

    def __len__(self) -> int:
        return len(self.values["mass"])

    def with_values(self, **arrays) -> "Designs":
        return Designs(self.base, {**self.values, **{k: np.asarray(v, float) for k, v in arrays.items()}})

    def vehicle(self, i: int) -> Vehicle:
        """Design ``i`` as a :class:`Vehicle` (not re-validated)."""
        return replace(self.base, **{f: float(self.values[f][i]) for f in FIELDS})

    @property
    def weight(self) -> np.ndarray:
        return self.mass * self.gravity

    @property
    def mean_flapping_speed(self) -> np.ndarray:
        """U = 2ΦnR r̂2 [m/s]."""
        return 2.0 * self.stroke_amplitude * self.flap_frequency * self.wing_length * self.r2


# -- closed forms ---------------------------------------------------------------------------

def _shared(values: np.ndarray) -> np.ndarray:
    """(B, 1) values, or (1, 1) when every design has the same (node functions evaluated once)."""
    return values[:1, None] if np.all(values == values[0]) else values[:, None]


def _stroke_nodes(split_cycle: np.ndarray, points: int) -> tuple[np.ndarray, np.ndarray]:
    """(B, 2·points) nodes t̂ and weights: :func:`mavctl.kinematics.stroke_quadrature` per design."""
    x, w = np.polynomial.legendre.leggauss(points)
    x01, w01 = 0.5 * (x + 1.0), 0.5 * w
    s = split_cycle[:, None]
    return (np.concatenate([s * x01, s + (1.0 - s) * x01], axis=1),
            np.concatenate([s * w01, (1.0 - s) * w01], axis=1))


def damping(d: Designs) -> np.ndarray:
    """(B, 8) closed-form derivatives, :data:`mavctl.closed_form.DERIVATIVE_NAMES` order, SI.

    :func:`mavctl.closed_form.flapping_damping` for each design (symmetric kinematics).
    """
    sigma, eta = _shared(d.split_cycle), _shared(d.rotation_amplitude)
    t, w = _stroke_nodes(sigma[:, 0], DAMPING_POINTS)
    wing = kin.WingKinematics(d.stroke_amplitude[:, None], d.stroke_offset[:, None], sigma, eta)
    phi = kin.stroke_angle(t, wing)
    rate = np.abs(kin.stroke_rate(t, wing, d.flap_frequency[:, None]))
    alpha = kin.angle_of_attack(t, wing)  # (1, nodes) when σ and η are shared
    cd = coef.drag_coefficient(alpha)
    lift_slope = coef.normal_coefficient_slope(alpha) * np.cos(alpha)
    cos2, sin2 = np.cos(phi) ** 2, np.sin(phi) ** 2
    mean = lambda f: np.einsum("bi,bi->b", np.broadcast_to(w, f.shape), f)  # noqa: E731
    rho, R, c, r1, r3 = d.air_density, d.wing_length, d.mean_chord, d.r1, d.r3
    one = {"X_u": -rho * R**2 * c * r1 * mean(cd * cos2 * rate),
           "Y_v": -rho * R**2 * c * r1 * mean(cd * sin2 * rate),
           "Z_w": -0.5 * rho * R**2 * c * r1 * mean(lift_slope * rate),
           "L_p": -0.5 * rho * R**4 * c * r3**3 * mean(lift_slope * cos2 * rate),
           "M_q": -0.5 * rho * R**4 * c * r3**3 * mean(lift_slope * sin2 * rate),
           "N_r": -rho * R**4 * c * r3**3 * mean(cd * rate)}
    total = {k: (0.0 + v) + v for k, v in one.items()}  # left + right, as closed_form sums them
    l1 = d.wing_base_height
    total.update(M_u=l1 * total["X_u"], L_v=-l1 * total["Y_v"])
    return np.stack([total[n] for n in cf.DERIVATIVE_NAMES], axis=1)


def jacobians(derivatives: np.ndarray) -> np.ndarray:
    """(B, 6, 6) ∂(X, Y, Z, L, M, N)/∂(u, v, w, p, q, r) filled with (B, 8) derivatives."""
    J = np.zeros((len(derivatives), 6, 6))
    for k, name in enumerate(cf.DERIVATIVE_NAMES):
        J[:, cf.JACOBIAN_ROWS.index(name[0]), cf.JACOBIAN_COLS.index(name[2])] = derivatives[:, k]
    return J


def reference_scales(d: Designs) -> np.ndarray:
    """(B, 8) the paper's scale of each derivative (:func:`mavctl.closed_form.reference_scales`)."""
    rho, R, c, n, U = d.air_density, d.wing_length, d.mean_chord, d.flap_frequency, d.mean_flapping_speed
    by_kind = {"force": rho * U * R * c, "rate": rho * U**2 * R * c**2 / n, "cross": rho * U * R * c**2}
    kind = {"X_u": "force", "Y_v": "force", "Z_w": "force", "L_p": "rate", "M_q": "rate", "N_r": "rate",
            "L_v": "cross", "M_u": "cross"}
    return np.stack([by_kind[kind[n_]] for n_ in cf.DERIVATIVE_NAMES], axis=1)


def inertia_matrices(d: Designs) -> np.ndarray:
    """(B, 3, 3) [[Ixx, 0, −Ixz], [0, Iyy, 0], [−Ixz, 0, Izz]] [kg·m²]."""
    I = np.zeros((len(d), 3, 3))
    I[:, 0, 0], I[:, 1, 1], I[:, 2, 2] = d.Ixx, d.Iyy, d.Izz
    I[:, 0, 2] = I[:, 2, 0] = -d.Ixz
    return I


# -- the hover wrench, trim and B -----------------------------------------------------------

def _node_sums(d: Designs) -> list[tuple[float, np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """Per half-stroke: (s_m, cos θ (Nq,), w·C_N cos α sin²θ, w·C_N sin α s_m sin²θ (both (B|1, Nq)), weights)."""
    x, wq = np.polynomial.legendre.leggauss(WRENCH_POINTS)
    x01, w01 = 0.5 * (x + 1.0), 0.5 * wq
    eta = _shared(d.rotation_amplitude)
    out = []
    for s_m, theta in ((-1.0, math.pi * x01), (1.0, math.pi + math.pi * x01)):
        sin_t = np.sin(theta)
        alpha = 0.5 * math.pi - eta * (-s_m) * sin_t  # |sin θ| = −s_m sin θ on each half-stroke
        cn = coef.normal_coefficient(alpha)
        out.append((s_m, np.cos(theta), w01 * cn * np.cos(alpha) * sin_t**2,
                    w01 * cn * np.sin(alpha) * s_m * sin_t**2))
    return out


def _side_map(d: Designs, raw: np.ndarray, side: int) -> np.ndarray:
    """(B, 6) wrench of one wing (s = ±1) from its six node sums (B, 6) (module doc)."""
    a2 = 0.5 * d.air_density * d.mean_chord * d.wing_length**3 * d.r2**2
    a3 = 0.5 * d.air_density * d.mean_chord * d.wing_length**4 * d.r3**3
    l1 = d.wing_base_height
    X, Y, Z = a2 * raw[:, 0], side * a2 * raw[:, 1], a2 * raw[:, 2]
    return np.stack([X, Y, Z, side * a3 * raw[:, 3] - l1 * Y, l1 * X + a3 * raw[:, 4], -side * a3 * raw[:, 5]],
                    axis=1)


def wing_sums(d: Designs) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """(B, 6) node sums of one wing, ⟨(along·cos φ, along·sin φ, up, up·cos φ, up·sin φ, along) φ̇²⟩, and
    their exact derivatives by :data:`WING_PARAMETERS` (along = C_N sin α s_m, up = C_N cos α)."""
    amp, off, sigma, n = (d.values[k][:, None] for k in ("stroke_amplitude", "stroke_offset", "split_cycle",
                                                         "flap_frequency"))
    dot = lambda a, k: np.einsum("bi,bi->b", a, np.broadcast_to(k, a.shape))  # noqa: E731
    raw = 0.0
    deriv = dict.fromkeys(WING_PARAMETERS, 0.0)
    for (s_m, cos_t, k_up, k_al), share, dshare in zip(_node_sums(d), (sigma, 1.0 - sigma), (1.0, -1.0)):
        phi = off + 0.5 * amp * cos_t
        c, s = np.cos(phi), np.sin(phi)
        g = ((0.5 * math.pi) * amp * n) ** 2 / share  # share × φ̇² / sin²θ
        z = np.zeros(len(d))
        r = g * np.stack([dot(c, k_al), dot(s, k_al), dot(np.ones_like(c), k_up), dot(c, k_up), dot(s, k_up), dot(
            np.ones_like(c), k_al)], axis=1)
        r_off = g * np.stack([-dot(s, k_al), dot(c, k_al), z, -dot(s, k_up), dot(c, k_up), z], axis=1)
        r_amp = 2.0 * r / amp + 0.5 * g * np.stack([-dot(s * cos_t, k_al), dot(c * cos_t, k_al), z,
                                                     -dot(s * cos_t, k_up), dot(c * cos_t, k_up), z], axis=1)
        raw = raw + r
        deriv["stroke_amplitude"] = deriv["stroke_amplitude"] + r_amp
        deriv["stroke_offset"] = deriv["stroke_offset"] + r_off
        deriv["split_cycle"] = deriv["split_cycle"] - dshare * r / share
    return raw, deriv


#: per-wing kinematic parameters the hover wrench depends on (besides n and η)
WING_PARAMETERS: tuple[str, ...] = ("stroke_amplitude", "stroke_offset", "split_cycle")


def wrench_and_jacobian(d: Designs) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """(B, 6) hover wrench of the wing pair (symmetric kinematics) and its derivatives:
    ``{"<side>_<param>": (B, 6)}`` for :data:`WING_PARAMETERS` per side and ``"flap_frequency"``, SI, exact."""
    raw, deriv = wing_sums(d)
    total = 0.0
    jac: dict[str, np.ndarray] = {}
    for side_name, s in kin.SIDES:
        total = total + _side_map(d, raw, s)
        for p in WING_PARAMETERS:
            jac[f"{side_name}_{p}"] = _side_map(d, deriv[p], s)
    jac["flap_frequency"] = 2.0 * total / d.flap_frequency[:, None]  # the hover wrench is ∝ n²
    return total, jac


def control_matrices(d: Designs, mixer: list[dict[str, float]]) -> np.ndarray:
    """(B, 12, m) input matrix B at hover (as :class:`mavctl.plant.Plant`'s B): ``mixer`` gives per
    input {"<side>_<parameter>" or "flap_frequency": coefficient} — :data:`mavctl.plant.MIXER`'s
    entries, which the caller passes (the plant comes after this module)."""
    _w, jac = wrench_and_jacobian(d)
    F = np.stack([sum(c * jac[p] for p, c in col.items()) for col in mixer], axis=2)  # (B,6,m)
    Bm = np.zeros((len(d), 12, len(mixer)))
    Bm[:, 0:3] = F[:, 0:3] / d.mass[:, None, None]
    Bm[:, 3:6] = np.linalg.solve(inertia_matrices(d), F[:, 3:6])
    return Bm


@dataclass(frozen=True)
class BatchTrim:
    """The hover trim of each design (see :class:`mavctl.trim.Trim`).

    trim_variable : str
    value : (B,) — the trimmed stroke amplitude [rad] or flap frequency [Hz] (NaN: no trim)
    stroke_offset : (B,) — trimmed φ0 [rad]
    lift_over_weight_untrimmed : (B,) — at the designs' own kinematics [-]
    residual : (B, 6) — forces ÷ weight, moments ÷ (weight·R) at trim
    ok : (B,) bool;  reason : tuple[str] — why a design cannot trim ("" when it can)
    """

    trim_variable: str
    value: np.ndarray
    stroke_offset: np.ndarray
    lift_over_weight_untrimmed: np.ndarray
    residual: np.ndarray
    ok: np.ndarray
    reason: tuple[str, ...]


def _residual(d: Designs) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    w, jac = wrench_and_jacobian(d)
    scale = np.stack([np.ones(len(d))] * 3 + [1.0 / d.wing_length] * 3, axis=1) / d.weight[:, None]
    w = w.copy()
    w[:, 2] -= d.weight
    return w * scale, {k: v * scale for k, v in jac.items()}


def trim(d: Designs, tol: float = 1e-14, max_iterations: int = 30) -> BatchTrim:
    """Trim every design: the trim variable carries the weight, φ0 zeroes the pitch moment.

    Designs that cannot trim (no lift, past the vehicle's limit, the wing through the body,
    no convergence) get ``ok = False`` and a reason; they do not stop the others.
    """
    variable = d.base.trim_variable
    r0, _ = _residual(d)
    low = r0[:, 2] + 1.0
    with np.errstate(invalid="ignore", divide="ignore"):
        factor = np.where(low > 0, 1.0 / np.sqrt(np.where(low > 0, low, 1.0)), np.nan)
    key = variable if variable == "flap_frequency" else "stroke_amplitude"
    x = d.values[key] * factor
    cur = d.with_values(**{key: np.where(np.isfinite(x), x, d.values[key])})
    done = np.zeros(len(d), bool)
    r = r0
    for _ in range(max_iterations):
        r, jac = _residual(cur)
        done = np.max(np.abs(r[:, [2, 4]]), axis=1) <= tol  # what the two trim variables can zero
        if done.all():
            break
        if variable == "flap_frequency":
            dv = jac["flap_frequency"]
        else:
            dv = jac["left_stroke_amplitude"] + jac["right_stroke_amplitude"]
        do = jac["left_stroke_offset"] + jac["right_stroke_offset"]
        G = np.stack([np.stack([dv[:, 2], do[:, 2]], 1), np.stack([dv[:, 4], do[:, 4]], 1)], 1)
        ok = np.abs(np.linalg.det(G)) > 0
        step = np.zeros((len(d), 2))
        step[ok] = np.linalg.solve(G[ok], -r[ok][:, [2, 4], None])[:, :, 0]
        step[done] = 0.0
        val = cur.values[key] + step[:, 0]
        val = np.where(val > 0, val, 0.5 * cur.values[key])
        cur = cur.with_values(**{key: val, "stroke_offset": cur.stroke_offset + step[:, 1]})
    value = cur.values[key]
    limit = d.max_flap_frequency if variable == "flap_frequency" else d.max_stroke_amplitude
    ok = ((low > 0) & (np.max(np.abs(r), axis=1) <= 1e-9) & (value <= limit * (1 + 1e-12))
          & ((variable == "flap_frequency") | (np.abs(cur.stroke_offset) + value / 2 <= math.pi)))
    reasons = [""] * len(d)
    for i in np.flatnonzero(~ok):  # messages for the designs that cannot trim only
        reasons[i] = _trim_problem(variable, low[i], value[i], cur.stroke_offset[i], limit[i], r[i])
    return BatchTrim(variable, np.where(ok, value, np.nan), np.where(ok, cur.stroke_offset, np.nan), low,
                     r, ok, tuple(reasons))


def _trim_problem(variable, lift_over_weight, value, offset, limit, residual) -> str:
    """Why one design cannot trim, or "" (the messages of :func:`mavctl.trim.trim`)."""
    unit, scale = ("Hz", 1.0) if variable == "flap_frequency" else ("deg", 180.0 / math.pi)
    if not lift_over_weight > 0:
        return f"no lift at the design's kinematics (lift/weight {lift_over_weight:g})"
    big = int(np.argmax(np.abs(residual)))
    if not abs(residual[big]) <= 1e-9:
        if max(abs(residual[2]), abs(residual[4])) <= 1e-9:
            return (f"the trim leaves {'XYZLMN'[big]} = {residual[big]:.3g} (÷ weight, moments ÷ weight·R), which "
                    "the trim variable and the stroke offset cannot balance")
        return f"trim did not converge (residual {abs(residual[big]):.2e})"
    if value > limit * (1 + 1e-12):
        return f"hover trim needs {variable} = {value * scale:g} {unit}, above the limit {limit * scale:g} {unit}"
    if variable == "stroke_amplitude" and abs(offset) + value / 2 > math.pi:
        return f"trimmed stroke offset {offset * scale:g} deg would sweep the wing through the body"
    return ""


def trimmed(d: Designs, t: BatchTrim) -> Designs:
    """The designs at their trimmed kinematics (untrimmable ones keep their own)."""
    key = "flap_frequency" if t.trim_variable == "flap_frequency" else "stroke_amplitude"
    return d.with_values(**{key: np.where(t.ok, t.value, d.values[key]),
                            "stroke_offset": np.where(t.ok, t.stroke_offset, d.stroke_offset)})
