"""The boat definition: mass, geometry, drives, hydrodynamic, air and wind constants.

One frozen dataclass tree, loaded from a TOML file (`vessel/boats/test_boat.toml` by default) by
:func:`taichi_ocean.config.load_toml`, so an error names the file and the field. Edge units (knots,
degrees, rpm) appear only in field names that say so (``top_speed_kn``, ``max_angle_deg``); the SI
values are read through properties (``top_speed_ms``, ``max_angle_rad``). Drive shaft speeds stay in
rpm throughout because the thrust table and the drive commands are tabulated per rpm (thesis sec. 3.4.1).

Frames: body x forward, y port, z up, relative to the origin of the hull mesh.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from taichi_ocean import units
from taichi_ocean.config import ConfigError, load_toml
from vessel.propulsion.config import IpsDriveConfig, load_ips_drive_config

BOATS_DIR = Path(__file__).resolve().parent / "boats"
"""Where the shipped boat definitions live."""

DEFAULT_BOAT_TOML = BOATS_DIR / "test_boat.toml"
"""The thesis's Test boat (Table 1.1), its hull, drives and air loads held to references."""
THESIS_BOAT_TOML = BOATS_DIR / "test_boat_thesis.toml"
"""The same boat in the thesis's own model (eq. 3.10 hull, a thrust table scaled to 30 kn)."""


PROPULSION_THRUST_SCALE_RANGE = (0.9, 1.1)
"""Bounds (-) of a drive's ``thrust_scale`` with a propulsion model: the model's thrust follows from
the engine and the propellers; a remaining correction beyond +-10 % would hide a modelling error."""


def _require_positive(owner: object, *names: str) -> None:
    for name in names:
        value = getattr(owner, name)
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a positive finite number, got {value!r}")


def _require_non_negative(owner: object, *names: str) -> None:
    for name in names:
        value = getattr(owner, name)
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
            raise ValueError(f"{name} must be a non-negative finite number, got {value!r}")


def _require_finite(name: str, values: tuple[float, ...]) -> None:
    if not all(math.isfinite(v) for v in values):
        raise ValueError(f"{name} must hold finite numbers, got {values!r}")


@dataclass(frozen=True)
class DriveConfig:
    """One azimuth drive (Volvo Penta D6-IPS): a thrust vector at a point (thesis sec. 3.4.1).

    Angle convention: 0 pushes straight ahead (+x); a positive angle rotates the thrust toward port
    (+y), about +z.
    """

    name: str
    """Label used in logs (e.g. ``port``, ``starboard``)."""
    position_m: tuple[float, float, float]
    """Point where the thrust acts, body frame (m)."""
    max_rpm: float
    """Maximum shaft speed (rpm); thesis sec. 3.4.1: 3500."""
    max_angle_deg: float
    """Largest drive angle either side of straight ahead (deg); thesis: 30."""
    rpm_slew_rpm_s: float
    """Largest rate of change of shaft speed (rpm/s)."""
    angle_slew_deg_s: float
    """Largest steering rate of the drive (deg/s)."""
    thrust_curve_rpm: tuple[float, ...]
    """Shaft speeds of the thrust table (rpm), strictly increasing, from 0 to at least max_rpm."""
    thrust_curve_n: tuple[float, ...]
    """Ahead thrust at those speeds (N), non-decreasing; linear interpolation between rows."""
    reverse_thrust_factor: float
    """Astern thrust as a fraction of ahead thrust at the same |rpm| (-)."""
    thrust_scale: float = 1.0
    """Multiplier on the thrust (-): the knob the calm-water top-speed calibration sets for the
    table; with a ``propulsion`` model it must lie in :data:`PROPULSION_THRUST_SCALE_RANGE`."""
    propulsion: str = ""
    """Propulsion model of the drive (:class:`vessel.propulsion.config.IpsDriveConfig` TOML), path
    relative to the boat TOML as ``hull_mesh``; empty: the thrust table. With a model the shaft
    speed follows engine, governor and propellers (:mod:`vessel.propulsion.kernel`), the table is
    not used by the simulator, and ``max_rpm`` and the slew rate limit the governor set-point."""

    def __post_init__(self) -> None:
        _require_positive(
            self, "max_rpm", "max_angle_deg", "rpm_slew_rpm_s", "angle_slew_deg_s", "thrust_scale"
        )
        lo, hi = PROPULSION_THRUST_SCALE_RANGE
        if self.propulsion and not lo <= self.thrust_scale <= hi:
            raise ValueError(
                f"thrust_scale must lie in [{lo}, {hi}] for a drive with a propulsion model "
                f"({self.propulsion!r}), which has no free thrust scale; got {self.thrust_scale}"
            )
        _require_non_negative(self, "reverse_thrust_factor")
        _require_finite("position_m", self.position_m)
        if self.max_angle_deg > 180.0:
            raise ValueError(f"max_angle_deg must be at most 180, got {self.max_angle_deg}")
        rpm, thrust = np.asarray(self.thrust_curve_rpm), np.asarray(self.thrust_curve_n)
        if rpm.size < 2 or rpm.size != thrust.size:
            raise ValueError(
                "thrust_curve_rpm and thrust_curve_n must have the same length (>= 2), "
                f"got {rpm.size} and {thrust.size}"
            )
        _require_finite("thrust_curve_rpm", self.thrust_curve_rpm)
        _require_finite("thrust_curve_n", self.thrust_curve_n)
        if rpm[0] != 0.0 or np.any(np.diff(rpm) <= 0):
            raise ValueError("thrust_curve_rpm must start at 0 and increase strictly")
        if rpm[-1] < self.max_rpm:
            raise ValueError(
                f"thrust_curve_rpm must reach max_rpm ({self.max_rpm}), ends at {rpm[-1]}"
            )
        if thrust[0] < 0 or np.any(np.diff(thrust) < 0):
            raise ValueError("thrust_curve_n must be non-negative and non-decreasing")

    @property
    def max_angle_rad(self) -> float:
        """Largest drive angle either side (rad)."""
        return units.deg_to_rad(self.max_angle_deg)

    @property
    def angle_slew_rad_s(self) -> float:
        """Largest steering rate (rad/s)."""
        return units.deg_to_rad(self.angle_slew_deg_s)

    def thrust_n(self, rpm: np.ndarray | float) -> np.ndarray:
        """Thrust (N) for a signed shaft speed (rpm): the scaled table, astern reduced by the factor.

        This is the NumPy reference of the drive model; speeds beyond the table are clipped to it.
        """
        rpm = np.asarray(rpm, dtype=np.float64)
        ahead = self.thrust_scale * np.interp(
            np.abs(rpm), self.thrust_curve_rpm, self.thrust_curve_n
        )
        return np.where(rpm >= 0.0, ahead, -self.reverse_thrust_factor * ahead)


PRESSURE_LAWS = ("eq310", "planing")
"""Values of :attr:`HydroConfig.pressure_law`."""


@dataclass(frozen=True)
class HydroConfig:
    """Water properties and the user coefficients of eqs. 3.8-3.12."""

    rho_water: float
    """Sea-water density (kg/m^3); thesis: 1027."""
    nu_water: float
    """Kinematic viscosity of sea water at 20 C (m^2/s); thesis: 1e-6."""
    C_PD1: float
    """Linear pressure-drag coefficient of eq. 3.10 (N s/m^3 = kg/(m^2 s))."""
    C_PD2: float
    """Quadratic pressure-drag coefficient of eq. 3.10 (N s^2/m^4 = kg/m^3)."""
    C_SD1: float
    """Linear suction-drag coefficient of eq. 3.10 (kg/(m^2 s))."""
    C_SD2: float
    """Quadratic suction-drag coefficient of eq. 3.10 (kg/m^3)."""
    f_p: float
    """Pressure falloff exponent on cos(angle of incidence) in eq. 3.10 (-)."""
    f_s: float
    """Suction falloff exponent in eq. 3.10 (-)."""
    slamming_scale: float
    """Multiplier on the slamming force of eq. 3.12 (-); 0 switches slamming off."""
    pressure_law: str = "eq310"
    """The dynamic pressure on the wetted faces (:mod:`vessel.forces`): ``"eq310"`` (the thesis's
    eq. 3.10, C_PD1 |v| + C_PD2 |v|^2 times cos^f_p) or ``"planing"`` (on the bottom, C_PD1 |v|
    cos plus a planing plate's chordwise pressure and the 2D+t momentum of the pitch rate, with
    the bottom's hydrostatic pressure relieved toward the dry transom; eq. 3.10 on every other
    face)."""
    planing_lift_slope: float = 0.0
    """``"planing"``: the bottom's lift per wetted area and radian of incidence, K (1/rad)."""
    planing_relief: float = 0.0
    """``"planing"``: the hydrostatic relief length over B C_V, k (-): r = tanh(x_T / (k B C_V))."""
    planing_beam_m: float = 0.0
    """``"planing"``: the chine beam B of the beam Froude number C_V = U / sqrt(g B) (m)."""

    def __post_init__(self) -> None:
        _require_positive(self, "rho_water", "nu_water")
        _require_non_negative(
            self, "C_PD1", "C_PD2", "C_SD1", "C_SD2", "f_p", "f_s", "slamming_scale"
        )
        if self.pressure_law not in PRESSURE_LAWS:
            raise ValueError(
                f"pressure_law must be one of {PRESSURE_LAWS}, got {self.pressure_law!r}"
            )
        if self.pressure_law == "planing":
            _require_positive(self, "planing_lift_slope", "planing_relief", "planing_beam_m")
            if self.f_p != 1.0:
                raise ValueError(
                    f"the planing pressure law is linear in the incidence: f_p must be 1, "
                    f"got {self.f_p!r}"
                )


ISHERWOOD_MODELS = ("polynomial", "table")
"""Values of :attr:`AirConfig.isherwood_model`."""


@dataclass(frozen=True)
class AirConfig:
    """Air properties, above-water projected geometry and the Isherwood wind coefficients.

    Two sources of the eq. 3.18 coefficients (``isherwood_model``, see :mod:`vessel.wind`):

    * ``"polynomial"``: the thesis's 9th-order fits (eq. A.1, Table A.1) for the Test boat, in the
      relative wind angle in degrees (0 = head wind, 180 = from astern). They already encode A_SS,
      S, C and M, which are then only kept so the boat is fully described.
    * ``"table"``: Isherwood's (1972) regression evaluated from this geometry (A_L, A_T, A_SS, S, C,
      M) and the boat's length and beam, interpolated in angle; the polynomial fields stay out.

    Air drag of the hull: eq. 3.5 puts ``C_air`` on the dry hull panels, while Isherwood's C_X is
    the whole above-water body's drag, hull included. ``C_air = 0`` switches the panel drag off and
    leaves the hull's own air drag to Isherwood alone; the table model requires it, so the air
    load is counted once. The polynomial model keeps both for the shipped Test boat, whose
    certified results were made with them.
    """

    rho_air: float
    """Air density (kg/m^3); thesis: 1.225."""
    C_air: float
    """Forward air-drag coefficient of eq. 3.5 on the dry hull panels (-); thesis (Volvo Penta):
    0.85. 0: no panel air drag (required with ``isherwood_model = "table"``)."""
    A_T: float
    """Transverse projected area above water (m^2), eqs. 3.5 and 3.17."""
    A_L: float
    """Lateral projected area above water (m^2), eq. 3.17."""
    A_SS: float
    """Lateral projected area of the superstructure (m^2), eq. 3.18."""
    S: float
    """Perimeter of the lateral projection (m), eq. 3.18."""
    C: float
    """Distance from the bow to the centroid of the lateral projection (m), eq. 3.18."""
    M: int
    """Number of groups of masts seen in the lateral projection (-), eq. 3.18."""
    isherwood_cx: tuple[float, ...] = ()
    """Polynomial model: C_X polynomial p_1..p_10 of eq. A.1, highest power first (per deg^k)."""
    isherwood_cy: tuple[float, ...] = ()
    """Polynomial model: C_Y polynomial p_1..p_10 of eq. A.1 (per deg^k); zero outside the side
    range."""
    isherwood_cn: tuple[float, ...] = ()
    """Polynomial model: C_N polynomial p_1..p_10 of eq. A.1 (per deg^k); zero outside the side
    range."""
    isherwood_side_range_deg: tuple[float, ...] = ()
    """Polynomial model: the angles (lo, hi) in deg outside which C_Y and C_N are forced to 0
    (Appendix A: 10 and 170)."""
    isherwood_model: str = "polynomial"
    """Source of the eq. 3.18 coefficients: one of :data:`ISHERWOOD_MODELS`."""

    def __post_init__(self) -> None:
        _require_positive(self, "rho_air", "A_T", "A_L", "S", "C")
        _require_non_negative(self, "C_air", "A_SS", "M")
        if self.A_SS > self.A_L:
            raise ValueError(f"A_SS ({self.A_SS}) cannot exceed the lateral area A_L ({self.A_L})")
        if self.isherwood_model not in ISHERWOOD_MODELS:
            raise ValueError(
                f"isherwood_model must be one of {', '.join(map(repr, ISHERWOOD_MODELS))}, "
                f"got {self.isherwood_model!r}"
            )
        polynomial = ("isherwood_cx", "isherwood_cy", "isherwood_cn", "isherwood_side_range_deg")
        if self.isherwood_model == "table":
            for name in polynomial:
                if getattr(self, name):
                    raise ValueError(
                        f"{name} belongs to the polynomial model; leave it out with "
                        'isherwood_model = "table"'
                    )
            if self.C_air != 0.0:
                raise ValueError(
                    f'C_air must be 0 with isherwood_model = "table" (got {self.C_air}): the 1972 '
                    "C_X already carries the hull's own air drag, which eq. 3.5 would count again"
                )
            return
        for name in polynomial[:3]:
            coeffs = getattr(self, name)
            if len(coeffs) != 10:
                raise ValueError(
                    f"{name} must hold the 10 coefficients of eq. A.1, got {len(coeffs)}"
                )
            _require_finite(name, coeffs)
        side = self.isherwood_side_range_deg
        if not (len(side) == 2 and 0.0 <= side[0] < side[1] <= 180.0):
            raise ValueError(
                f"isherwood_side_range_deg must be (lo, hi) with 0 <= lo < hi <= 180, got {side}"
            )


@dataclass(frozen=True)
class WindConfig:
    """The mean-plus-gust wind process of eqs. 3.13-3.14 (Harris spectrum approximation).

    The thesis states the process in knots and degrees; the SI properties convert at this edge.
    """

    turbulence_factor: float
    """k of eq. 3.14 (-); thesis: 0.05."""
    mean_speed_kn: float
    """Default initial mean wind speed x_1(0) (kn); thesis: 5."""
    initial_gust_kn: float
    """Initial gust x_2(0) (kn); thesis: 0.5."""
    speed_noise_std_kn: float
    """std of w_1, w_2 per noise sample (kn); thesis: 0.5."""
    direction_noise_std_deg: float
    """std of w_3, w_4 per noise sample (deg); thesis: 2."""
    noise_sample_interval_s: float
    """Interval at which the thesis's w are drawn (s); sets the white-noise intensity."""
    direction_gust_fraction: float
    """Share of the initial direction put in the gust x_4(0) (-); thesis: 0.1."""

    def __post_init__(self) -> None:
        _require_positive(self, "turbulence_factor", "noise_sample_interval_s")
        _require_non_negative(
            self,
            "mean_speed_kn",
            "initial_gust_kn",
            "speed_noise_std_kn",
            "direction_noise_std_deg",
            "direction_gust_fraction",
        )
        if self.direction_gust_fraction > 1.0:
            raise ValueError(
                f"direction_gust_fraction must be within [0, 1], got {self.direction_gust_fraction}"
            )

    @property
    def mean_speed_ms(self) -> float:
        """Default initial mean wind speed (m/s)."""
        return units.knots_to_ms(self.mean_speed_kn)

    @property
    def initial_gust_ms(self) -> float:
        """Initial gust (m/s)."""
        return units.knots_to_ms(self.initial_gust_kn)

    @property
    def speed_noise_std_ms(self) -> float:
        """std of w_1, w_2 per noise sample (m/s)."""
        return units.knots_to_ms(self.speed_noise_std_kn)

    @property
    def direction_noise_std_rad(self) -> float:
        """std of w_3, w_4 per noise sample (rad)."""
        return units.deg_to_rad(self.direction_noise_std_deg)


@dataclass(frozen=True)
class LegFoilConfig:
    """The drive legs as foils (``[legs]``; :mod:`vessel.drives` gives the model).

    Each drive's underwater leg is a symmetric foil turned with its thrust. Below stall: lift
    normal to the inflow with slope ``lift_slope``, drag ``profile_drag`` + C_L^2 / (pi e AR)
    (induced drag, Oswald factor e, effective aspect ratio AR). Past the stall angle
    ``lift_max / lift_slope`` the coefficients blend over ``stall_blend_deg`` into those of a flat
    plate's normal force ``normal_force`` sin(alpha) (C_L = C_N cos alpha, C_D = C_N sin alpha
    + profile drag). Without this section a boat's legs are the fins of
    :class:`vessel.sim_config.SimConfig` (lift normal to the chord, no drag).
    """

    area_m2: float
    """Lateral area of each leg (m^2)."""
    lift_slope: float
    """Lift-curve slope below stall (1/rad)."""
    lift_max: float
    """Lift coefficient at which the leg stalls (-)."""
    aspect_ratio: float
    """Effective aspect ratio of the leg, the hull acting as an end plate (-)."""
    oswald_efficiency: float
    """Span efficiency e of the induced drag C_L^2 / (pi e AR) (-), in (0, 1]."""
    profile_drag: float
    """Profile (section) drag coefficient C_D0 on the lateral area (-)."""
    normal_force: float
    """Normal-force coefficient of the stalled leg at 90 deg incidence, C_N,90 (-)."""
    stall_blend_deg: float
    """Incidence over which the attached coefficients blend into the stalled ones (deg)."""

    def __post_init__(self) -> None:
        _require_positive(
            self, "area_m2", "lift_slope", "lift_max", "aspect_ratio", "normal_force",
            "stall_blend_deg",
        )  # fmt: skip
        _require_non_negative(self, "profile_drag")
        if not 0.0 < self.oswald_efficiency <= 1.0:
            raise ValueError(
                f"oswald_efficiency must lie in (0, 1], got {self.oswald_efficiency!r}"
            )
        if self.stall_angle_rad + self.stall_blend_rad > 0.5 * math.pi:
            raise ValueError(
                "the stall angle lift_max / lift_slope plus stall_blend_deg must stay below 90 "
                f"deg, got {math.degrees(self.stall_angle_rad):.1f} + {self.stall_blend_deg} deg"
            )

    @property
    def stall_angle_rad(self) -> float:
        """Incidence at which the attached lift reaches ``lift_max`` (rad)."""
        return self.lift_max / self.lift_slope

    @property
    def stall_blend_rad(self) -> float:
        """``stall_blend_deg`` in rad."""
        return math.radians(self.stall_blend_deg)


@dataclass(frozen=True)
class BoatConfig:
    """Everything the simulator needs to know about one boat type."""

    name: str
    """Human-readable name."""
    mass_kg: float
    """Mass (kg); Table 1.1: 15000."""
    loa_m: float
    """Length overall (m); Table 1.1: 15."""
    beam_m: float
    """Beam overall (m); Table 1.1: 5.173."""
    depth_m: float
    """Depth overall, keel to deck (m); Table 1.1: 2.658."""
    cg_m: tuple[float, float, float]
    """Centre of gravity, body frame relative to the hull-mesh origin (m)."""
    inertia_kgm2: tuple[float, float, float]
    """Principal moments of inertia Ixx, Iyy, Izz about the CG (kg m^2)."""
    top_speed_kn: float
    """Calm-water top speed at max rpm (kn); the target of the thrust calibration."""
    hull_mesh: str
    """Closed hull mesh (STL, OBJ, PLY, GLB), path relative to this TOML file (metres, body frame)."""
    g: float
    """Gravitational acceleration (m/s^2)."""
    drives: tuple[DriveConfig, ...]
    """The azimuth drives."""
    hydro: HydroConfig
    """Water and hydrodynamic coefficients."""
    air: AirConfig
    """Air and wind-load geometry."""
    wind: WindConfig
    """Wind process defaults."""
    legs: LegFoilConfig | None = None
    """The drive legs as foils; None: the fins of :class:`vessel.sim_config.SimConfig`."""
    source: str = ""
    """File this config was read from (set by :func:`load_boat_config`; empty when built in code)."""

    def __post_init__(self) -> None:
        _require_positive(self, "mass_kg", "loa_m", "beam_m", "depth_m", "top_speed_kn", "g")
        _require_finite("cg_m", self.cg_m)
        if not all(math.isfinite(i) and i > 0 for i in self.inertia_kgm2):
            raise ValueError(
                f"inertia_kgm2 must be three positive numbers, got {self.inertia_kgm2}"
            )
        ixx, iyy, izz = self.inertia_kgm2
        if ixx + iyy < izz or iyy + izz < ixx or izz + ixx < iyy:
            raise ValueError(
                f"inertia_kgm2 {self.inertia_kgm2} violates the triangle inequality "
                "of principal moments (no rigid body has them)"
            )
        if not self.drives:
            raise ValueError("drives must list at least one drive")
        modelled = [bool(d.propulsion) for d in self.drives]
        if any(modelled) and not all(modelled):
            # One state layout and one compiled step per boat: the set-point columns exist for all.
            raise ValueError(
                "drives: either every drive names a propulsion model or none does, got "
                + ", ".join(f"{d.name}: {d.propulsion or 'table'}" for d in self.drives)
            )
        if not self.hull_mesh:
            raise ValueError("hull_mesh must name a mesh file")
        if self.air.C > self.loa_m:
            raise ValueError(f"air.C ({self.air.C}) lies beyond the length overall ({self.loa_m})")

    @property
    def top_speed_ms(self) -> float:
        """Calm-water top speed (m/s)."""
        return units.knots_to_ms(self.top_speed_kn)

    @property
    def hull_mesh_path(self) -> Path:
        """The hull mesh file, resolved against the directory of the TOML file."""
        base = Path(self.source).parent if self.source else BOATS_DIR
        return (base / self.hull_mesh).resolve()

    @property
    def weight_n(self) -> float:
        """Weight m g (N)."""
        return self.mass_kg * self.g

    @property
    def has_propulsion(self) -> bool:
        """The drives have propulsion models (all of them; ``__post_init__`` refuses a mix)."""
        return bool(self.drives[0].propulsion)

    def propulsion_configs(self) -> tuple[IpsDriveConfig, ...]:
        """Each drive's propulsion model, loaded from its ``propulsion`` file; () for table drives.

        Files resolve against the directory of the boat TOML, as ``hull_mesh``.

        Raises:
            taichi_ocean.config.ConfigError: naming the boat file, the drive's field and the
                propulsion file (missing, bad TOML, bad field).
        """
        if not self.has_propulsion:
            return ()
        base = Path(self.source).parent if self.source else BOATS_DIR
        configs = []
        for k, drive in enumerate(self.drives):
            path = (base / drive.propulsion).resolve()
            try:
                configs.append(load_ips_drive_config(path))
            except ConfigError as exc:
                raise ConfigError(
                    f"{self.source or self.name}: drives[{k}] ({drive.name}).propulsion = "
                    f"{drive.propulsion!r}: {exc}"
                ) from None
        return tuple(configs)


def load_boat_config(path: str | Path | None = None) -> BoatConfig:
    """Load a boat definition from TOML (default: the shipped Test boat).

    Raises:
        taichi_ocean.config.ConfigError: naming the file and the field for a missing file, bad
            TOML, a missing, unknown or invalid field, here or in a drive's propulsion file.
    """
    path = Path(path) if path is not None else DEFAULT_BOAT_TOML
    config = dataclasses.replace(load_toml(BoatConfig, path), source=str(path.resolve()))
    config.propulsion_configs()  # a bad propulsion file fails here, not when a simulator starts
    return config
