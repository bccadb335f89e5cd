"""Wind: the mean-plus-gust process of eqs. 3.13-3.14 and the Isherwood loads of eq. 3.17.

Two sides share these conventions:

* NumPy reference functions (float64; for tests and hand computations): :func:`relative_wind`,
  :func:`isherwood_1972_nodes`, :func:`isherwood_coefficients`, :func:`wind_loads`.
* :class:`WindModel`, the Taichi side for the simulator's fused step kernel: per-boat process
  state, ``step_boat`` / ``body_loads`` ``@ti.func`` s, and subset resets.

Conventions (SI inside; the thesis works in knots and degrees, converted here at the edge):

* Wind direction psi_w: the direction the wind blows TOWARD, counter-clockwise from world +x (ENU),
  the same convention as the ocean. Heading psi: the body x axis, counter-clockwise from +x.
* gamma_R = psi_w - psi (eq. 3.16); the apparent air velocity in body axes is
  (u_R, v_R) = V_w (cos gamma_R, sin gamma_R) - (u, v) - (u_c, v_c), where (u, v) is the boat's
  velocity through the water and (u_c, v_c) the current, both in body axes, so their sum is the
  velocity over ground (eq. 3.16 writes +u_c: docs/physics.md).
* Isherwood's angle is where the apparent wind comes FROM, off the bow: gamma = atan2(-v_R, -u_R),
  0 = head wind, +pi/2 = from port, -pi/2 = from starboard. The coefficients are functions of
  |gamma|, 0..pi; the other side mirrors (C_Y and C_N change sign, C_X does not).
* Signs of the loads (body x forward, y port, z up; the thesis's Unity F_z and M_y are our F_y and
  M_z): Isherwood's C_X positive is a force toward the stern, so a head wind slows the boat (eq.
  3.18 drops that sign: docs/physics.md). C_Y positive pushes to leeward, so a wind from starboard
  pushes the boat to port (+y). C_N positive turns the bow to leeward.
* Loads act at the hull-frame origin (midships for the shipped hull, Isherwood's reference): apply
  (F_x, F_y) there and M_z as a pure yaw moment.

The coefficients come from one of two models (``AirConfig.isherwood_model``):

* ``"polynomial"``: the thesis's 9th-order fits of eq. A.1 / Table A.1 in the angle in degrees,
  with C_Y = C_N = 0 outside ``isherwood_side_range_deg``. Near 0 and 180 deg they carry fit
  artefacts (C_X rises from 0.26 at 0 deg to 0.43 at 10 deg for the Test boat).
* ``"table"``: Isherwood's regression (R. M. Isherwood, "Wind resistance of merchant ships",
  Trans. RINA 114, 1972, pp. 327-338), whose coefficients A_0..A_6, B_0..B_6, C_0..C_5 are
  tabulated every 10 deg from 0 to 180 deg (:data:`ISHERWOOD_1972_X`, ``_Y``, ``_N``):

      C_X = A_0 + A_1 2 A_L/L^2 + A_2 2 A_T/B^2 + A_3 L/B + A_4 S/L + A_5 C/L + A_6 M
      C_Y = B_0 + B_1 2 A_L/L^2 + B_2 2 A_T/B^2 + B_3 L/B + B_4 S/L + B_5 C/L + B_6 A_SS/A_L
      C_N = C_0 + C_1 2 A_L/L^2 + C_2 2 A_T/B^2 + C_3 L/B + C_4 S/L + C_5 C/L

  with L the length overall and B the beam, for X = q A_T C_X, Y = q A_L C_Y, N = q A_L L C_N
  (eq. 3.17). The boat's coefficients are evaluated at the 19 tabulated angles and interpolated
  linearly in angle: the same as interpolating the A, B, C columns (the regression is linear in
  them), as the transcriptions below do; it meets the table at the nodes and never leaves the
  range of two neighbouring nodes, so no overshoot near 0 and 180 deg, where a cubic through
  the kinked columns (A_0 falls from 2.152 to 1.714 and back to 1.818) would ring. C_Y and C_N
  are 0 at 0 and 180 deg in the table, so the mirrored sides meet continuously.

  Source of the numbers: Fossen's MSS toolbox, ``GNC/isherwood72.m`` (github cybergalactic/MSS,
  2001, revised 2008; it cites "RINA Transcripts 115, 327-338", the volume is 114 of 1972), cross-
  checked against an independently formatted Python port (a wind-coefficients module with
  ``blendermann`` and ``isherwood`` functions): all 19 x 20 numbers agree. The two disagree only
  in the sign applied on top of the table: both use C_X = -(A_0 + ...) for a force along body x
  forward (the table's C_X is positive for a force toward the stern, as here), MSS takes
  C_Y = +(B_0 + ...) and the port -(B_0 + ...) for their own side conventions; here the table's
  C_Y > 0 is to leeward and C_N > 0 bow to leeward, which the mirroring above turns into body
  signs (tests/vessel/test_wind.py checks them against the thesis's polynomial at 20-160 deg).
"""

import math
from functools import lru_cache

import numpy as np

from taichi_ocean import runtime, units
from taichi_ocean.runtime import ti
from vessel import rng
from vessel.config import BoatConfig, load_boat_config

HARRIS_T_KN = 286.0
"""eq. 3.14: T = sqrt(286 / V_w(0)) s, V_w(0) in knots."""
HARRIS_K_KN = 5286.0
"""eq. 3.14: K = sqrt(5286 k V_w(0)), V_w(0) in knots."""
CALM_KN = 1e-3
"""Floor on V_w(0) in eq. 3.14 (kn) so T stays finite in calm air (K -> 0 switches gusts off)."""
_STEP_LANES = 4
"""Normal draws per boat and step (w_1..w_4); reset draws use the lane after them."""
_RAD_TO_DEG = 180.0 / math.pi


def relative_wind(speed_ms, direction_rad, heading_rad, u, v, u_c=0.0, v_c=0.0):
    """Apparent wind in body axes, eqs. 3.15-3.16 (arrays broadcast).

    Returns (u_R, v_R, V_R): the air velocity relative to the boat along body x and y (m/s) and its
    magnitude (m/s). See the module doc for the angle conventions.
    """
    gamma = np.asarray(direction_rad, dtype=np.float64) - heading_rad  # eq. 3.16
    u_r = speed_ms * np.cos(gamma) - u - u_c
    v_r = speed_ms * np.sin(gamma) - v - v_c
    return u_r, v_r, np.hypot(u_r, v_r)  # eq. 3.15


ISHERWOOD_1972_STEP_DEG = 10.0
"""Angle step of Isherwood's (1972) tables (deg): rows at 0, 10, ..., 180 deg off the bow."""
# Isherwood (1972), Trans. RINA 114, the tables of the regression coefficients (module doc for the
# source and the cross-check). Rows: 0, 10, ..., 180 deg off the bow.
ISHERWOOD_1972_X = np.array(
    [  # A_0     A_1     A_2     A_3     A_4    A_5    A_6
        [2.152, -5.00, 0.243, -0.164, 0.0, 0.0, 0.0],
        [1.714, -3.33, 0.145, -0.121, 0.0, 0.0, 0.0],
        [1.818, -3.97, 0.211, -0.143, 0.0, 0.0, 0.033],
        [1.965, -4.81, 0.243, -0.154, 0.0, 0.0, 0.041],
        [2.333, -5.99, 0.247, -0.190, 0.0, 0.0, 0.042],
        [1.726, -6.54, 0.189, -0.173, 0.348, 0.0, 0.048],
        [0.913, -4.68, 0.0, -0.104, 0.482, 0.0, 0.052],
        [0.457, -2.88, 0.0, -0.068, 0.346, 0.0, 0.043],
        [0.341, -0.91, 0.0, -0.031, 0.0, 0.0, 0.032],
        [0.355, 0.0, 0.0, 0.0, -0.247, 0.0, 0.018],
        [0.601, 0.0, 0.0, 0.0, -0.372, 0.0, -0.020],
        [0.651, 1.29, 0.0, 0.0, -0.582, 0.0, -0.031],
        [0.564, 2.54, 0.0, 0.0, -0.748, 0.0, -0.024],
        [-0.142, 3.58, 0.0, 0.047, -0.700, 0.0, -0.028],
        [-0.677, 3.64, 0.0, 0.069, -0.529, 0.0, -0.032],
        [-0.723, 3.14, 0.0, 0.064, -0.475, 0.0, -0.032],
        [-2.148, 2.56, 0.0, 0.081, 0.0, 1.27, -0.027],
        [-2.707, 3.97, -0.175, 0.126, 0.0, 1.81, 0.0],
        [-2.529, 3.76, -0.174, 0.128, 0.0, 1.55, 0.0],
    ]
)
"""(19, 7) A_0..A_6 of C_X: (1, 2 A_L/L^2, 2 A_T/B^2, L/B, S/L, C/L, M) weights."""
ISHERWOOD_1972_Y = np.array(
    [  # B_0     B_1    B_2     B_3     B_4     B_5    B_6
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        [0.096, 0.22, 0.0, 0.0, 0.0, 0.0, 0.0],
        [0.176, 0.71, 0.0, 0.0, 0.0, 0.0, 0.0],
        [0.225, 1.38, 0.0, 0.023, 0.0, -0.29, 0.0],
        [0.329, 1.82, 0.0, 0.043, 0.0, -0.59, 0.0],
        [1.164, 1.26, 0.121, 0.0, -0.242, -0.95, 0.0],
        [1.163, 0.96, 0.101, 0.0, -0.177, -0.88, 0.0],
        [0.916, 0.53, 0.069, 0.0, 0.0, -0.65, 0.0],
        [0.844, 0.55, 0.082, 0.0, 0.0, -0.54, 0.0],
        [0.889, 0.0, 0.138, 0.0, 0.0, -0.66, 0.0],
        [0.799, 0.0, 0.155, 0.0, 0.0, -0.55, 0.0],
        [0.797, 0.0, 0.151, 0.0, 0.0, -0.55, 0.0],
        [0.996, 0.0, 0.184, 0.0, -0.212, -0.66, 0.34],
        [1.014, 0.0, 0.191, 0.0, -0.280, -0.69, 0.44],
        [0.784, 0.0, 0.166, 0.0, -0.209, -0.53, 0.38],
        [0.536, 0.0, 0.176, -0.029, -0.163, 0.0, 0.27],
        [0.251, 0.0, 0.106, -0.022, 0.0, 0.0, 0.0],
        [0.125, 0.0, 0.046, -0.012, 0.0, 0.0, 0.0],
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    ]
)
"""(19, 7) B_0..B_6 of C_Y: (1, 2 A_L/L^2, 2 A_T/B^2, L/B, S/L, C/L, A_SS/A_L) weights."""
ISHERWOOD_1972_N = np.array(
    [  # C_0      C_1     C_2      C_3     C_4     C_5
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        [0.0596, 0.061, 0.0, 0.0, 0.0, -0.074],
        [0.1106, 0.204, 0.0, 0.0, 0.0, -0.170],
        [0.2258, 0.245, 0.0, 0.0, 0.0, -0.380],
        [0.2017, 0.457, 0.0, 0.0067, 0.0, -0.472],
        [0.1759, 0.573, 0.0, 0.0118, 0.0, -0.523],
        [0.1925, 0.480, 0.0, 0.0115, 0.0, -0.546],
        [0.2133, 0.315, 0.0, 0.0081, 0.0, -0.526],
        [0.1827, 0.254, 0.0, 0.0053, 0.0, -0.443],
        [0.2627, 0.0, 0.0, 0.0, 0.0, -0.508],
        [0.2102, 0.0, -0.0195, 0.0, 0.0335, -0.492],
        [0.1567, 0.0, -0.0258, 0.0, 0.0497, -0.457],
        [0.0801, 0.0, -0.0311, 0.0, 0.0740, -0.396],
        [-0.0189, 0.0, -0.0488, 0.0101, 0.1128, -0.420],
        [0.0256, 0.0, -0.0422, 0.0100, 0.0889, -0.463],
        [0.0552, 0.0, -0.0381, 0.0109, 0.0689, -0.476],
        [0.0881, 0.0, -0.0306, 0.0091, 0.0366, -0.415],
        [0.0851, 0.0, -0.0122, 0.0025, 0.0, -0.220],
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    ]
)
"""(19, 6) C_0..C_5 of C_N: (1, 2 A_L/L^2, 2 A_T/B^2, L/B, S/L, C/L) weights."""
ISHERWOOD_1972_STEP_RAD = units.deg_to_rad(ISHERWOOD_1972_STEP_DEG)
"""The table's angle step (rad), the one conversion of its degrees."""
ISHERWOOD_1972_ANGLES_RAD = ISHERWOOD_1972_STEP_RAD * np.arange(len(ISHERWOOD_1972_X))
"""(19,) the tabulated angles off the bow (rad), 0..pi."""


@lru_cache(maxsize=1)
def _default_boat() -> BoatConfig:
    return load_boat_config()


def isherwood_1972_nodes(boat: BoatConfig) -> np.ndarray:
    """(3, 19) Isherwood's (1972) C_X, C_Y, C_N of ``boat`` at :data:`ISHERWOOD_1972_ANGLES_RAD`.

    The regression of the module doc with the boat's ``air`` geometry, L = ``loa_m`` and
    B = ``beam_m``, in Isherwood's signs (C_X > 0 toward the stern, C_Y > 0 to leeward, C_N > 0
    bow to leeward). Evaluated for any ``isherwood_model``: the loads use it in the table model.
    """
    air, length, beam = boat.air, boat.loa_m, boat.beam_m
    shared = [1.0, 2.0 * air.A_L / length**2, 2.0 * air.A_T / beam**2, length / beam]
    shared += [air.S / length, air.C / length]
    return np.stack(
        [
            ISHERWOOD_1972_X @ np.array([*shared, air.M]),
            ISHERWOOD_1972_Y @ np.array([*shared, air.A_SS / air.A_L]),
            ISHERWOOD_1972_N @ np.array(shared),
        ]
    )


def _isherwood_magnitudes(angle_rad: np.ndarray, boat: BoatConfig):
    """Isherwood-signed (C_X, C_Y, C_N) of ``boat``'s model at |gamma| = ``angle_rad`` in [0, pi]."""
    air = boat.air
    if air.isherwood_model == "table":
        nodes = isherwood_1972_nodes(boat)
        return tuple(np.interp(angle_rad, ISHERWOOD_1972_ANGLES_RAD, row) for row in nodes)
    deg = angle_rad * _RAD_TO_DEG  # eq. A.1 takes degrees
    lo, hi = air.isherwood_side_range_deg
    tabulated = (deg >= lo) & (deg <= hi)
    return (
        np.polyval(air.isherwood_cx, deg),
        np.where(tabulated, np.polyval(air.isherwood_cy, deg), 0.0),
        np.where(tabulated, np.polyval(air.isherwood_cn, deg), 0.0),
    )


def isherwood_coefficients(gamma_r_rad, boat: BoatConfig | None = None):
    """Body-frame wind coefficients (C_X, C_Y, C_N) for the apparent-wind angle gamma (rad).

    gamma is where the apparent wind comes from, counter-clockwise off the bow (0 head wind,
    positive from port); arrays broadcast. It is folded to |gamma| in [0, pi] for the
    Isherwood-signed coefficients P_X, P_Y, P_N of ``boat``'s model (default: the shipped Test
    boat; module doc); then C_X = -P_X, C_Y = -sign(gamma) P_Y and C_N = -sign(gamma) P_N. With
    q = rho_air V_R^2 / 2: F_x = q A_T C_X, F_y = q A_L C_Y, M_z = q A_L L C_N (eq. 3.17).
    """
    boat = boat if boat is not None else _default_boat()
    gamma = np.angle(np.exp(1j * np.asarray(gamma_r_rad, dtype=np.float64)))  # wrap to (-pi, pi]
    side = np.where(gamma > 0.0, 1.0, -1.0)
    p_x, p_y, p_n = _isherwood_magnitudes(np.abs(gamma), boat)
    return -p_x, -side * p_y, -side * p_n


def wind_loads(boat: BoatConfig, speed_ms, direction_rad, heading_rad, u, v, u_c=0.0, v_c=0.0):
    """Body-frame wind force and yaw moment (F_x N, F_y N, M_z N m), eq. 3.17 in SI.

    Arguments as in :func:`relative_wind`; ``boat`` gives the coefficients, the areas and the
    length L (``loa_m``) of eq. 3.17.
    """
    air = boat.air
    u_r, v_r, v_rel = relative_wind(speed_ms, direction_rad, heading_rad, u, v, u_c, v_c)
    c_x, c_y, c_n = isherwood_coefficients(np.arctan2(-v_r, -u_r), boat)
    q = 0.5 * air.rho_air * v_rel**2  # eq. 3.17 (the thesis's rho_w is the air density)
    return q * air.A_T * c_x, q * air.A_L * c_y, q * air.A_L * boat.loa_m * c_n


def _is_tensor(value) -> bool:
    """True for a torch tensor (checked by module name, so NumPy-only callers never import torch)."""
    return type(value).__module__.startswith("torch")


def _chebyshev(poly_deg: tuple[float, ...]) -> tuple[float, ...]:
    """Chebyshev coefficients on [0, 180] deg of an eq. A.1 polynomial (highest power first).

    The monomial form cancels terms of ~1e4 to give values of ~1, far beyond float32; the same
    polynomial in the Chebyshev basis has O(1) coefficients and Clenshaw's recurrence is stable.
    """
    mono = np.polynomial.Polynomial(np.asarray(poly_deg[::-1], dtype=np.float64))
    cheb = mono.convert(kind=np.polynomial.Chebyshev, domain=[0.0, 180.0])
    return tuple(float(c) for c in cheb.coef)


@ti.data_oriented
class WindModel:
    """Per-boat wind process (eqs. 3.13-3.14) and Isherwood loads (eq. 3.17) in Taichi.

    State per boat b (SI): x_1 mean speed and x_2 gust (m/s), x_3 mean direction and x_4 direction
    gust (rad), with V_w = clip(x_1 + x_2, 0, max_speed) and psi_w = x_3 + x_4. x_1 and x_3 are
    random walks (x' = w); x_2 and x_4 follow x' = -(x - K w)/T, advanced by the exact
    discretisation of that Ornstein-Uhlenbeck process, so the statistics do not depend on dt. The
    white noises w have intensity std * sqrt(noise_sample_interval_s) (the thesis draws w with the
    std of eq. 3.13 once per physics frame). Draws come from :mod:`vessel.rng` keyed by
    (seed, stream, per-boat counter): deterministic and independent of the processing order. A
    boat's stream is its index until :meth:`reset` gives it a key (a run index): then its counter
    restarts at 0, so its draws depend on the key alone, not on the slot or on what ran there.

    Args:
        num_boats: number of boats (>= 1).
        config: the boat (its ``air``, ``wind`` and ``loa_m`` are used).
        seed: seed of every draw (initial directions and noise).

    Call :meth:`reset` before use; until then every boat has calm air.
    """

    def __init__(self, num_boats: int, config: BoatConfig, seed: int):
        if int(num_boats) < 1:
            raise ValueError(f"num_boats must be >= 1, got {num_boats}")
        runtime.ensure_init()
        self.num_boats = int(num_boats)
        self.config = config
        self.seed = int(seed) & 0xFFFFFFFF
        # Taichi literals are i32: carry the seed's 32 bits as a signed value (rng casts to u32).
        self._seed_bits = self.seed - (1 << 32) if self.seed >= 1 << 31 else self.seed
        wind, air = config.wind, config.air
        sqrt_interval = math.sqrt(wind.noise_sample_interval_s)
        self._sigma_speed = wind.speed_noise_std_ms * sqrt_interval  # m/s per sqrt(s)
        self._sigma_dir = wind.direction_noise_std_rad * sqrt_interval  # rad per sqrt(s)
        self._q_area_x = 0.5 * air.rho_air * air.A_T  # kg/m, eq. 3.17
        self._q_area_y = 0.5 * air.rho_air * air.A_L  # kg/m
        self._q_area_n = 0.5 * air.rho_air * air.A_L * config.loa_m  # kg
        self._table_model = air.isherwood_model == "table"
        if self._table_model:
            # (3, 19): the boat's C_X, C_Y, C_N at the tabulated angles, Isherwood's signs.
            nodes = isherwood_1972_nodes(config)
            self._num_nodes = nodes.shape[1]
            self._table = ti.field(ti.f32, shape=nodes.shape)
            self._table.from_numpy(nodes.astype(np.float32))
        else:
            self._side_lo, self._side_hi = air.isherwood_side_range_deg
            self._cheb = tuple(
                _chebyshev(p) for p in (air.isherwood_cx, air.isherwood_cy, air.isherwood_cn)
            )
        self._turbulence = wind.turbulence_factor
        self._gust_fraction = wind.direction_gust_fraction

        self.state = ti.Vector.field(4, ti.f32, shape=self.num_boats)
        """x_1 (m/s), x_2 (m/s), x_3 (rad), x_4 (rad) per boat."""
        self.time_constant = ti.field(ti.f32, shape=self.num_boats)
        """T of eq. 3.14 per boat (s)."""
        self.gain = ti.field(ti.f32, shape=self.num_boats)
        """K of eq. 3.14 per boat (-)."""
        self.max_speed = ti.field(ti.f32, shape=self.num_boats)
        """Cap on V_w per boat (m/s); the thesis's disturbance levels cap V_w(t) (sec. 4.1)."""
        self.counter = ti.field(ti.u32, shape=self.num_boats)
        """Random draws consumed per boat (steps and resets) since its stream was keyed."""
        self.stream = ti.field(ti.u32, shape=self.num_boats)
        """Stream of each boat's draws: its index, or the key of its last keyed reset."""
        self._init_streams()
        self.time_constant.fill(1.0)  # any positive T: keeps step_boat finite before a reset

    # ---- Taichi functions for fused kernels -------------------------------------------------

    @ti.func
    def step_boat(self, b, dt):
        """Advance boat b's wind process by dt (s): eq. 3.13 with the Harris filter of eq. 3.14."""
        c = self.counter[b]
        self.counter[b] = c + ti.u32(1)
        x = self.state[b]
        decay = ti.exp(-dt / self.time_constant[b])
        ou = self.gain[b] * ti.sqrt((1.0 - decay * decay) / (2.0 * self.time_constant[b]))
        walk = ti.sqrt(dt)
        s = self.stream[b]
        x[0] += self._sigma_speed * walk * rng.normal(self._seed_bits, s, c, 0)
        x[1] = decay * x[1] + ou * self._sigma_speed * rng.normal(self._seed_bits, s, c, 1)
        x[2] += self._sigma_dir * walk * rng.normal(self._seed_bits, s, c, 2)
        x[3] = decay * x[3] + ou * self._sigma_dir * rng.normal(self._seed_bits, s, c, 3)
        self.state[b] = x

    @ti.func
    def speed(self, b) -> ti.f32:
        """V_w(t) of boat b (m/s), eq. 3.13, clipped to [0, max_speed]."""
        x = self.state[b]
        return ti.min(ti.max(x[0] + x[1], 0.0), self.max_speed[b])

    @ti.func
    def direction(self, b) -> ti.f32:
        """psi_w(t) of boat b (rad, toward which the wind blows), eq. 3.13."""
        x = self.state[b]
        return x[2] + x[3]

    @ti.func
    def _clenshaw(self, which: ti.template(), t):
        """Clenshaw's recurrence for Chebyshev series ``which`` (0: C_X, 1: C_Y, 2: C_N) at t."""
        coeffs = ti.static(self._cheb[which])
        b1 = 0.0
        b2 = 0.0
        for k in ti.static(range(len(coeffs) - 1, 0, -1)):
            b0 = coeffs[k] + 2.0 * t * b1 - b2
            b2 = b1
            b1 = b0
        return coeffs[0] + t * b1 - b2

    @ti.func
    def _coefficients(self, from_angle) -> ti.math.vec3:
        """eq. 3.18 at the apparent-wind angle ``from_angle`` (rad, module doc): Isherwood's C_X
        (> 0 toward the stern), and C_Y, C_N signed for body y and z (leeward of that side)."""
        leeward = ti.select(from_angle > 0.0, -1.0, 1.0)
        c = ti.math.vec3(0.0)
        if ti.static(self._table_model):
            # Linear in angle between the two tabulated nodes around |gamma|; the weight is
            # clamped so float32's pi (a hair above pi) cannot extrapolate past 180 deg.
            x = ti.abs(from_angle) / ISHERWOOD_1972_STEP_RAD
            i = ti.min(ti.cast(x, ti.i32), self._num_nodes - 2)
            w = ti.min(x - i, 1.0)
            for k in ti.static(range(3)):
                c[k] = (1.0 - w) * self._table[k, i] + w * self._table[k, i + 1]
            c[1] *= leeward
            c[2] *= leeward
        else:
            deg = ti.abs(from_angle) * _RAD_TO_DEG
            t = deg / 90.0 - 1.0  # [0, 180] deg onto the Chebyshev interval [-1, 1]
            c[0] = self._clenshaw(0, t)
            if deg >= self._side_lo and deg <= self._side_hi:
                c[1] = leeward * self._clenshaw(1, t)
                c[2] = leeward * self._clenshaw(2, t)
        return c

    @ti.func
    def body_loads(self, b, heading_rad, u_body, v_body) -> ti.math.vec3:
        """Wind (F_x N, F_y N, M_z N m) on boat b in body axes, eq. 3.17.

        heading_rad: yaw of body x from world +x (rad); u_body, v_body: velocity over ground along
        body x and y (m/s). Loads act at the hull-frame origin (see the module doc).
        """
        gamma = self.direction(b) - heading_rad  # eq. 3.16
        speed = self.speed(b)
        u_r = speed * ti.cos(gamma) - u_body
        v_r = speed * ti.sin(gamma) - v_body
        v2 = u_r * u_r + v_r * v_r  # eq. 3.15, squared
        c = self._coefficients(ti.atan2(-v_r, -u_r))
        return ti.math.vec3(
            -self._q_area_x * v2 * c[0], self._q_area_y * v2 * c[1], self._q_area_n * v2 * c[2]
        )

    # ---- kernels ------------------------------------------------------------------------------

    @ti.kernel
    def _step_all(self, dt: ti.f32):
        for b in range(self.num_boats):
            self.step_boat(b, dt)

    @ti.kernel
    def _loads_all(
        self,
        heading: ti.types.ndarray(dtype=ti.f32, ndim=1),
        u: ti.types.ndarray(dtype=ti.f32, ndim=1),
        v: ti.types.ndarray(dtype=ti.f32, ndim=1),
        out: ti.types.ndarray(dtype=ti.f32, ndim=2),
    ):
        for b in range(self.num_boats):
            f = self.body_loads(b, heading[b], u[b], v[b])
            for k in ti.static(range(3)):
                out[b, k] = f[k]

    @ti.kernel
    def _init_streams(self):
        for b in range(self.num_boats):
            self.stream[b] = ti.cast(b, ti.u32)

    @ti.kernel
    def _set_keys(
        self,
        mask: ti.types.ndarray(dtype=ti.i32, ndim=1),
        keys: ti.types.ndarray(dtype=ti.i32, ndim=1),
    ):
        for b in range(self.num_boats):
            if mask[b] != 0:
                self.stream[b] = ti.cast(keys[b], ti.u32)
                self.counter[b] = ti.u32(0)

    @ti.kernel
    def _reset(
        self,
        mask: ti.types.ndarray(dtype=ti.i32, ndim=1),
        mean_speed: ti.types.ndarray(dtype=ti.f32, ndim=1),
        gust: ti.types.ndarray(dtype=ti.f32, ndim=1),
        max_speed: ti.types.ndarray(dtype=ti.f32, ndim=1),
        direction: ti.types.ndarray(dtype=ti.f32, ndim=1),
        random_direction: ti.i32,
    ):
        for b in range(self.num_boats):
            if mask[b] != 0:
                c = self.counter[b]
                self.counter[b] = c + ti.u32(1)
                psi = direction[b]
                if random_direction != 0:  # thesis: 0 <= psi_w(0) < 360 deg, uniform
                    psi = (
                        2.0
                        * math.pi
                        * rng.uniform(self._seed_bits, self.stream[b], c, 2 * _STEP_LANES)
                    )
                v0_kn = ti.max((mean_speed[b] + gust[b]) / units.KNOT_M_S, CALM_KN)  # V_w(0)
                self.time_constant[b] = ti.sqrt(HARRIS_T_KN / v0_kn)  # eq. 3.14
                self.gain[b] = ti.sqrt(HARRIS_K_KN * self._turbulence * v0_kn)
                self.max_speed[b] = max_speed[b]
                self.state[b] = ti.Vector(
                    [
                        mean_speed[b],
                        gust[b],
                        (1.0 - self._gust_fraction) * psi,
                        self._gust_fraction * psi,
                    ]
                )

    # ---- host API -----------------------------------------------------------------------------

    def step(self, dt: float) -> None:
        """Advance every boat's wind by dt (s) (one launch; the simulator uses ``step_boat``)."""
        if not dt > 0:
            raise ValueError(f"dt must be positive, got {dt}")
        self._step_all(float(dt))

    def reset(
        self,
        boats,
        mean_speed_ms=None,
        initial_gust_ms=None,
        max_speed_ms=math.inf,
        direction_rad=None,
        keys=None,
    ) -> None:
        """Restart the wind of a subset of boats; the others are untouched.

        Args:
            boats: boolean mask (num_boats,) or integer indices, NumPy or torch (torch inputs stay
                on their device: no host copy).
            mean_speed_ms: x_1(0) (m/s), scalar or per-boat (num_boats,); default the config's.
            initial_gust_ms: x_2(0) (m/s), scalar or per-boat; default the config's.
            max_speed_ms: cap on V_w (m/s), scalar or per-boat.
            direction_rad: psi_w(0) (rad), scalar or per-boat; ``None`` draws it uniformly in
                [0, 2 pi) per boat from the seed.
            keys: per-boat (num_boats,) integers in [0, 2^31), read for the selected boats: each
                becomes the boat's stream and its counter restarts, so its draws from here on are
                keyed by (seed, key, counter) (certify keys them by run index). ``None``: the
                boats keep their streams and counters.
        """
        wind = self.config.wind
        mean = wind.mean_speed_ms if mean_speed_ms is None else mean_speed_ms
        gust = wind.initial_gust_ms if initial_gust_ms is None else initial_gust_ms
        for value, name in ((mean, "mean_speed_ms"), (max_speed_ms, "max_speed_ms")):
            if not _is_tensor(value) and np.any(np.asarray(value) < 0):
                raise ValueError(f"{name} must be non-negative, got {value}")
        mask, xp, kw = self._mask(boats)
        per_boat = [
            self._per_boat(a, xp, kw, name)
            for a, name in (
                (mean, "mean_speed_ms"),
                (gust, "initial_gust_ms"),
                (max_speed_ms, "max_speed_ms"),
                (0.0 if direction_rad is None else direction_rad, "direction_rad"),
            )
        ]
        if keys is not None:
            self._set_keys(mask, self._keys(keys, xp, kw))
        self._reset(mask, *per_boat, int(direction_rad is None))

    def loads(self, heading_rad, u_body, v_body) -> np.ndarray:
        """(num_boats, 3) body loads (F_x, F_y, M_z) for per-boat heading and velocity (host API)."""
        args = [
            np.ascontiguousarray(np.broadcast_to(np.asarray(a, np.float32), (self.num_boats,)))
            for a in (heading_rad, u_body, v_body)
        ]
        out = np.zeros((self.num_boats, 3), dtype=np.float32)
        self._loads_all(*args, out)
        return out

    @property
    def bytes_per_boat(self) -> int:
        """Device memory of one boat's wind state (bytes): state, T, K, cap, counter and stream."""
        return 4 * (4 + 1 + 1 + 1 + 1 + 1)  # 32-bit words: x_1..x_4, T, K, cap, counter, stream

    def speed_ms(self) -> np.ndarray:
        """(num_boats,) current V_w (m/s), as :meth:`speed` (host copy)."""
        x = self.state.to_numpy().astype(np.float64)
        return np.clip(x[:, 0] + x[:, 1], 0.0, self.max_speed.to_numpy())

    def direction_rad(self) -> np.ndarray:
        """(num_boats,) current psi_w (rad) (host copy)."""
        x = self.state.to_numpy().astype(np.float64)
        return x[:, 2] + x[:, 3]

    def _mask(self, boats):
        """Turn a mask or index array into an int32 mask on the caller's device."""
        if _is_tensor(boats):
            import torch

            if boats.dtype == torch.bool:
                if boats.shape != (self.num_boats,):
                    raise ValueError(
                        f"boolean mask must have shape ({self.num_boats},), "
                        f"got {tuple(boats.shape)}"
                    )
                return boats.to(torch.int32).contiguous(), torch, {"device": boats.device}
            mask = torch.zeros(self.num_boats, dtype=torch.int32, device=boats.device)
            mask[boats.long()] = 1
            return mask, torch, {"device": boats.device}
        boats = np.asarray(boats)
        if boats.dtype == bool:
            if boats.shape != (self.num_boats,):
                raise ValueError(
                    f"boolean mask must have shape ({self.num_boats},), got {boats.shape}"
                )
            return boats.astype(np.int32), np, {}
        if boats.size and (boats.min() < -self.num_boats or boats.max() >= self.num_boats):
            raise ValueError(f"boat indices must lie in [0, {self.num_boats}), got {boats}")
        mask = np.zeros(self.num_boats, dtype=np.int32)
        mask[boats.astype(np.int64)] = 1
        return mask, np, {}

    def _keys(self, keys, xp, kw):
        """Per-boat stream keys as a contiguous int32 array on the mask's device."""
        if xp is np:
            arr = np.asarray(keys, dtype=np.int64)
        else:
            arr = xp.as_tensor(keys, **kw).to(xp.int64)
        if tuple(arr.shape) != (self.num_boats,):
            raise ValueError(f"keys must have shape ({self.num_boats},), got {tuple(arr.shape)}")
        if bool((arr < 0).any()) or bool((arr >= 1 << 31).any()):
            raise ValueError("keys must lie in [0, 2^31)")
        if xp is np:
            return np.ascontiguousarray(arr.astype(np.int32))
        return arr.to(xp.int32).contiguous()

    def _per_boat(self, value, xp, kw, name):
        """A scalar or a (num_boats,) array as a contiguous float32 array on the mask's device."""
        if xp is np:
            arr = np.asarray(value, dtype=np.float32)
        else:
            arr = xp.as_tensor(value, dtype=xp.float32, **kw)
        if arr.ndim == 0:
            arr = xp.full((self.num_boats,), float(value), dtype=xp.float32, **kw)
        if tuple(arr.shape) != (self.num_boats,):
            raise ValueError(
                f"{name} must be a scalar or have shape ({self.num_boats},), got {tuple(arr.shape)}"
            )
        return arr.contiguous() if xp is not np else np.ascontiguousarray(arr)
