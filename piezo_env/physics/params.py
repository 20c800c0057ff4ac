"""Motor parameters: Table 1 of the paper in SI units, the readings we take, and derived data.

Every field is in SI units (m, kg, s, N, V, F, Pa). `TABLE1` is the raw paper set;
:func:`calibrated_params` (loaded here from ``piezo_env/data/calibrated.json``, fitted by
:mod:`piezo_env.calibrate`) is the default for simulation and records what each fitted
value was fitted to. ``docs/model.md`` gives the reading taken for each gap in the paper.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

__all__ = ["GRAVITY", "MotorParams", "TABLE1", "CALIBRATION_FILE", "calibration_record",
    "params_from_record", "calibrated_params", "resolve_params"]

GRAVITY = 9.80665  # m/s^2, standard gravity (converts the hanging weight L0 [N] to a mass)


@dataclass(frozen=True)
class MotorParams:
    """One PiezoLEGS-class motor. Frozen; use :meth:`replace` for variants.

    Table 1 (paper) fields: ``length``, ``width``, ``stack_height``, ``d33``,
    ``youngs_modulus``, ``density``, ``permittivity``, ``shear_modulus``.
    The rest are readings (docs/model.md) or motor data the paper does not give.
    """

    # --- Table 1 ---
    length: float = 3.5e-3
    """L, bimorph (stack) length [m]."""
    width: float = 3.0e-3
    """w, out-of-plane width [m]."""
    stack_height: float = 1.35e-3
    """h, depth of ONE stack in the bending direction [m]; the bimorph is 2h deep."""
    d33: float = 4.76e-8
    """Effective stack strain constant [m/V]: free strain = d33 * V / L
    (docs/model.md#piezoelectric-constants)."""
    youngs_modulus: float = 63e9
    """E, short-circuit (constant-field) modulus c^E [Pa]."""
    density: float = 7600.0
    """rho [kg/m^3]."""
    permittivity: float = 5e-5
    """Effective stack permittivity [F/m], read as the clamped eps^S (the free reading
    gives k^2 = 2.9 > 1, which is unphysical; docs/model.md#piezoelectric-constants)."""
    shear_modulus: float = 20e9
    """G [Pa]."""
    # --- readings and motor data ---
    shear_coefficient: float = 5.0 / 6.0
    """kappa, Timoshenko shear coefficient of a rectangle (common simplification)."""
    damping_beta: float = 2e-5
    """Stiffness-proportional damping [C] = beta [K] [s] (paper). Gives zeta ~ 4.5 on
    the first bending mode: the leg follows a drive like a first-order lag of ~beta."""
    actuation_scale: float = 1.0
    """Multiplier on d33 [-]: the active fraction of the stack (paper: "only the active
    elements contribute"). 1.0 in Table 1; fitted in the calibrated set."""
    n_elements: int = 8
    """Timoshenko elements per leg [-]."""
    n_modes: int = 3
    """Vibration modes kept per leg in the reduced model (plus static correction) [-]."""
    preload: float = 50.0
    """N, normal preload of the rollers pressing the rod onto the legs [N] (paper)."""
    rod_mass: float = 0.02
    """Drive rod and slider mass [kg]; not in the paper, our choice (a ~20 g ceramic rod)."""
    contact_stiffness: float = 2e8
    """Normal contact stiffness of one leg tip on the rod [N/m]; not in the paper, our
    choice (order of the leg's own axial stiffness EA/L = 1.5e8 N/m)."""
    friction_slope_lift: float = 0.0625e3 / 2.0
    """Slip-velocity friction slope k when lifting [s/m]: mu = k * v_s. Default: the
    paper's 0.0625 per mm/s halved, since our legs share the whole N
    (docs/model.md#friction)."""
    friction_slope_lower: float = 0.081e3 / 2.0
    """Slip-velocity friction slope k when lowering [s/m]."""
    friction_mu_max: float = 0.3
    """Saturation of the friction coefficient [-] (ceramic contact; docs/model.md#friction)."""
    coulomb_mu: float = 0.2
    """Kinetic coefficient of the regularised Coulomb and LuGre laws [-]."""
    coulomb_velocity: float = 1e-4
    """Regularisation velocity of the Coulomb law (linear inside |v_s| < v_reg) [m/s]."""
    lugre_sigma0: float = 2e4
    """LuGre bristle stiffness per newton of normal load [1/m]: Canudas de Wit et al.'s
    1e5 N/m for a 1 N Coulomb force, scaled to mu_c = 0.2 of each newton of normal load."""
    lugre_sigma1: float = 63.2
    """LuGre bristle damping per newton of normal load [s/m] (316 N s/m per N of Fc, x 0.2)."""
    lugre_sigma2: float = 0.08
    """LuGre viscous term per newton of normal load [s/m] (0.4 N s/m per N of Fc, x 0.2)."""
    lugre_mu_static: float = 0.3
    """LuGre static (breakaway) coefficient [-]."""
    lugre_stribeck_velocity: float = 1e-3
    """LuGre Stribeck velocity [m/s]."""
    stiction_mu: float = 0.2
    """Stiction law: yield level mu_c of the elastic-plastic contact element [-]: the static
    limit (a contact at rest carries any |f| <= mu_c n without creep) and the kinetic level
    at zero slip (sliding: mu = mu_c + k |v_s|). Default our choice; fitted in the
    calibrated set (docs/model.md#friction-laws)."""
    stiction_slope: float = 31.25
    """Stiction law: slip-velocity slope k [s/m] on top of the elastic-plastic element, one
    value for both directions. Default the slip law's lifting default; fitted."""
    stiction_mu_max: float = 0.3
    """Stiction law: saturation of mu [-], >= ``stiction_mu`` (as ``friction_mu_max``)."""
    stiction_stiffness: float = 5e4
    """Stiction law: stiffness sigma0 of the elastic-plastic element per newton of normal
    load [1/m] (0: rigid contact). Default of the order of the LuGre bristle stiffness
    (2e4 1/m); fitted. An effective value: it carries every tangential compliance between
    the leg tips and the rod that the leg model leaves out."""
    name: str = "table1"
    """Label of the set."""
    provenance: tuple = field(default=(), compare=False)
    """Pairs (field, note) saying what each calibrated value was fitted to."""

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            if f.name in ("name", "provenance"):
                continue
            value = getattr(self, f.name)
            lo, hi = _RANGES[f.name]
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"MotorParams.{f.name} must be a number, got {value!r}")
            if not math.isfinite(value) or not (lo <= value <= hi):
                raise ValueError(
                    f"MotorParams.{f.name} = {value!r} is outside the allowed range [{lo}, {hi}]"
                )
        if self.stiction_mu > self.stiction_mu_max:
            raise ValueError(f"MotorParams.stiction_mu = {self.stiction_mu!r} exceeds "
                             f"stiction_mu_max = {self.stiction_mu_max!r}")
        for f in ("n_elements", "n_modes"):
            if int(getattr(self, f)) != getattr(self, f):
                raise ValueError(f"MotorParams.{f} must be an integer")

    def replace(self, **changes) -> MotorParams:
        """A copy with some fields changed (validated)."""
        unknown = set(changes) - {f.name for f in dataclasses.fields(self)}
        if unknown:
            raise ValueError(f"unknown MotorParams field(s): {sorted(unknown)}")
        return dataclasses.replace(self, **changes)

    # --- derived section and electrical quantities ---
    @property
    def depth(self) -> float:
        """Bimorph depth in the bending direction, 2h [m]."""
        return 2.0 * self.stack_height

    @property
    def area(self) -> float:
        """Cross-section of the bimorph, w * 2h [m^2]."""
        return self.width * self.depth

    @property
    def second_moment(self) -> float:
        """I of the bimorph section about its mid-plane, w (2h)^3 / 12 [m^4]."""
        return self.width * self.depth**3 / 12.0

    @property
    def d_effective(self) -> float:
        """d33 times the actuation scale [m/V]."""
        return self.d33 * self.actuation_scale

    @property
    def e33(self) -> float:
        """Piezoelectric stress constant e = d c^E [C/m^2] (e-form, eq. 1)."""
        return self.d_effective * self.youngs_modulus

    @property
    def coupling_k2(self) -> float:
        """Coupling factor k^2 = e^2 / (c^E eps^S + e^2) = e^2/(c^D eps^S), in (0, 1)."""
        e2 = self.e33**2
        return e2 / (self.youngs_modulus * self.permittivity + e2)

    @property
    def permittivity_free(self) -> float:
        """Free (constant-stress) permittivity eps^T = eps^S + d e [F/m]."""
        return self.permittivity + self.d_effective * self.e33

    @property
    def stack_capacitance_clamped(self) -> float:
        """Clamped capacitance of one stack, eps^S w h / L [F]."""
        return self.permittivity * self.width * self.stack_height / self.length

    @property
    def stack_capacitance_free(self) -> float:
        """Free capacitance of one stack, eps^T w h / L [F]."""
        return self.permittivity_free * self.width * self.stack_height / self.length

    @property
    def channel_capacitance(self) -> float:
        """Capacitance of one driver channel (two stacks in parallel, free) [F]."""
        return 2.0 * self.stack_capacitance_free

    @property
    def free_strain_per_volt(self) -> float:
        """Free axial strain of a stack per volt, d / L [1/V]."""
        return self.d_effective / self.length

    def free_tip_transverse(self, v_upper: float, v_lower: float) -> float:
        """Closed-form free tip deflection of two bonded stacks, 3 L^2 (e1 - e2)/(8h) [m]."""
        de = (v_upper - v_lower) * self.free_strain_per_volt
        return 3.0 * self.length**2 * de / (8.0 * self.stack_height)

    def free_tip_axial(self, v_upper: float, v_lower: float) -> float:
        """Closed-form free axial stroke L (e1 + e2)/2 [m]."""
        return self.length * (v_upper + v_lower) * self.free_strain_per_volt / 2.0

    def friction_slope(self, direction: str) -> float:
        """Slip-velocity slope k [s/m] for 'lift' or 'lower'."""
        if direction == "lift":
            return self.friction_slope_lift
        if direction == "lower":
            return self.friction_slope_lower
        raise ValueError(f"direction must be 'lift' or 'lower', got {direction!r}")


# Allowed (physical) ranges, inclusive, SI units.
_RANGES: dict[str, tuple[float, float]] = {
    "length": (1e-4, 0.1),
    "width": (1e-4, 0.1),
    "stack_height": (1e-5, 0.05),
    "d33": (1e-12, 1e-5),
    "youngs_modulus": (1e8, 1e12),
    "density": (100.0, 30000.0),
    "permittivity": (1e-12, 1.0),
    "shear_modulus": (1e7, 1e12),
    "shear_coefficient": (0.1, 1.0),
    "damping_beta": (0.0, 1e-2),
    "actuation_scale": (1e-3, 10.0),
    "n_elements": (1, 200),
    "n_modes": (1, 20),
    "preload": (0.0, 1e4),
    "rod_mass": (1e-5, 100.0),
    "contact_stiffness": (1e3, 1e12),
    "friction_slope_lift": (1e-3, 1e6),
    "friction_slope_lower": (1e-3, 1e6),
    "friction_mu_max": (1e-3, 5.0),
    "coulomb_mu": (0.0, 5.0),
    "coulomb_velocity": (1e-9, 1.0),
    "lugre_sigma0": (1.0, 1e12),
    "lugre_sigma1": (0.0, 1e9),
    "lugre_sigma2": (0.0, 1e6),
    "lugre_mu_static": (0.0, 5.0),
    "lugre_stribeck_velocity": (1e-9, 1.0),
    "stiction_mu": (0.0, 5.0),
    "stiction_slope": (1e-3, 1e6),
    "stiction_mu_max": (1e-3, 5.0),
    "stiction_stiffness": (0.0, 1e12),
}

TABLE1 = MotorParams()
"""The paper's Table 1 with our readings for what it leaves out (raw, uncalibrated)."""


# --------------------------------------------------------------------------- the calibrated set

CALIBRATION_FILE = Path(__file__).resolve().parent.parent / "data" / "calibrated.json"
"""The stored calibration record (``python -m piezo_env.calibrate --write`` refits it)."""


@lru_cache(maxsize=1)
def calibration_record() -> dict:
    """The stored calibration record: fitted values, the data they were fitted to, the
    residuals and the physics step (see docs/model.md, "Calibration")."""
    return json.loads(CALIBRATION_FILE.read_text())


def params_from_record(record: dict, base: MotorParams = TABLE1) -> MotorParams:
    """The calibrated MotorParams of a fit record (the slip fit, plus the stiction law's
    fit under 'stiction' when present), each fitted value noting what it was fitted to."""
    note = (f"least squares to {record['data']['source']}, loads "
            f"{record['data']['lift_load'][0]}-{record['data']['lift_load'][-1]} N; "
            f"rms residual {record['rms_residual_mm_per_s']:.3f} mm/s")
    prov = tuple((k, note) for k in record["values"])
    values = dict(record["values"])
    stiction = record.get("stiction")  # the stiction law's fit, on the same actuation
    if stiction:
        values.update(stiction["values"])
        prov += tuple((k, stiction["fitted_to"][k]) for k in stiction["values"])
    return base.replace(**values, name="calibrated", provenance=prov)


@lru_cache(maxsize=1)
def calibrated_params() -> MotorParams:
    """The default parameter set: Table 1 with the stored calibrated values."""
    return params_from_record(calibration_record())


def resolve_params(params) -> MotorParams:
    """A MotorParams from itself, 'calibrated' (also for None) or 'table1'."""
    if params is None or params == "calibrated":
        return calibrated_params()
    if isinstance(params, MotorParams):
        return params
    if isinstance(params, str) and params == "table1":
        return TABLE1
    raise TypeError(f"params = {params!r} is invalid: it must be 'calibrated', 'table1' or a "
                    "MotorParams (use MotorParams().replace(...) for variants)")
