"""Savitsky's planing-hull method (``openplaning``) for the parameters of :mod:`.planing_hull`.

The independent reference of the towing trials (:mod:`vessel.trials.towing`): openplaning's
``PlaningBoat`` (Savitsky 1964 lift, drag and centre of pressure; Savitsky & Brown 1976; Faltinsen
2005 for the heave-pitch matrices), solved for its steady calm-water trim and heave
(``get_steady_trim``), with the prismatic hull of the transom station (chine beam, deadrise), the
CG, the pitch radius of gyration and the thrust line that :func:`planing_hull_parameters` measures,
and the boat's water density, viscosity and g. openplaning is a test dependency (``[test]``
extra): it is imported on first use.

Air drag is left out (openplaning's is a box estimate, not the simulator's Isherwood and eq. 3.5
loads): :class:`SavitskyResult` is the water's part, hydrodynamic (pressure) plus frictional.

openplaning 0.4.9 imports ``pkg_resources`` at module level, which setuptools >= 81 no longer
ships; it uses it only for the Fridsma tables of ``get_seaway_behavior`` (``seaway_drag_type``
2; :func:`savitsky_seaway` uses 1, Savitsky & Brown's regressions, which read none). The
import therefore runs with a stand-in ``pkg_resources`` that resolves those tables through
``importlib.resources``, registered for the import only.
"""

from __future__ import annotations

import importlib
import importlib.resources
import importlib.util
import sys
import types
import warnings
from dataclasses import dataclass

from taichi_ocean.config import require
from vessel.trials.planing_hull import PlaningHullParameters

WETTED_LENGTHS = {1: "Faltinsen 2005 wave rise", 2: "Savitsky 1964", 3: "Savitsky & Brown 1976"}
"""openplaning's ``wetted_lengths_type`` choices."""


@dataclass(frozen=True)
class OracleConfig:
    """How openplaning is run (``[oracle]`` of ``vessel/trials/towing.toml``)."""

    wetted_lengths_type: int
    """openplaning's wetted-length method (-): 1 Faltinsen 2005, 2 Savitsky 1964, 3 Savitsky &
    Brown 1976."""
    hull_roughness_m: float
    """openplaning's average hull roughness (m); 0 leaves the smooth ITTC-1957 friction line."""
    station: str
    """Where the prismatic hull's chine beam and deadrise are taken: ``transom`` or ``mid``."""

    def __post_init__(self) -> None:
        require(
            self.wetted_lengths_type in WETTED_LENGTHS,
            f"wetted_lengths_type must be one of {sorted(WETTED_LENGTHS)}, "
            f"got {self.wetted_lengths_type}",
        )
        require(
            self.hull_roughness_m >= 0.0,
            f"hull_roughness_m must be >= 0, got {self.hull_roughness_m}",
        )
        require(
            self.station in ("transom", "mid"),
            f"station must be 'transom' or 'mid', got {self.station!r}",
        )


@dataclass(frozen=True)
class SavitskyResult:
    """openplaning's steady calm-water running state at one speed (SI; degrees where named)."""

    speed_ms: float
    """Speed (m/s)."""
    mass_kg: float
    """Displacement mass (kg)."""
    resistance_n: float
    """Water resistance, horizontal: hydrodynamic plus frictional (N)."""
    hydrodynamic_n: float
    """Horizontal part of the bottom's pressure force, lift x tan(trim) (N)."""
    friction_n: float
    """Horizontal part of the bottom's friction (ITTC-1957, mean bottom velocity) (N)."""
    thrust_n: float
    """Thrust along the thrust line that balances it (N)."""
    lift_n: float
    """Vertical pressure force of the bottom (N)."""
    trim_deg: float
    """Trim of the keel, bow up positive (deg)."""
    cg_height_m: float
    """Height of the CG above the still water (m) (openplaning's z_wl)."""
    keel_wetted_length_m: float
    """Wetted keel length L_K (m)."""
    chine_wetted_length_m: float
    """Wetted chine length L_C (m)."""
    mean_wetted_length_beam_ratio: float
    """lambda = (L_K + L_C) / (2 b) (-)."""
    wetted_area_m2: float
    """Wetted bottom area (m^2)."""
    pressure_centre_m: float
    """Centre of pressure forward of the transom (m)."""
    porpoising_eigenvalue: bool
    """openplaning's heave-pitch eigenvalue check finds an unstable mode (-)."""
    pitch_settling_s: float
    """Its estimate of the pitch settling time, -3 / Re(first eigenvalue) (s; negative: growing)."""
    porpoising_chart: bool
    """Savitsky's (1964) chart: the trim exceeds the critical trim (-)."""
    critical_trim_deg: float
    """The chart's critical trim (deg)."""
    notes: tuple[str, ...]
    """openplaning's warnings (ranges of its regressions left), deduplicated."""


def _stand_in_pkg_resources() -> types.ModuleType:
    module = types.ModuleType("pkg_resources")

    def resource_filename(package: str, name: str) -> str:
        return str(importlib.resources.files(package).joinpath(*name.replace("\\", "/").split("/")))

    module.resource_filename = resource_filename  # type: ignore[attr-defined]
    return module


def planing_boat_class() -> type:
    """openplaning's ``PlaningBoat`` (see the module doc for the ``pkg_resources`` stand-in).

    Raises:
        ImportError: naming the ``[test]`` extra when openplaning is not installed.
    """
    module = sys.modules.get("openplaning.openplaning")
    if module is None:
        if importlib.util.find_spec("openplaning") is None:
            raise ImportError(
                "openplaning is a test dependency: install the lock (make test) or "
                "pip install 'ap[test]'"
            )
        if importlib.util.find_spec("pkg_resources") is not None:
            module = importlib.import_module("openplaning.openplaning")
        else:
            sys.modules["pkg_resources"] = _stand_in_pkg_resources()
            try:
                module = importlib.import_module("openplaning.openplaning")
            finally:
                del sys.modules["pkg_resources"]
    return module.PlaningBoat


def planing_boat(
    params: PlaningHullParameters,
    speed_ms: float,
    config: OracleConfig,
    rho_water: float,
    nu_water: float,
):
    """openplaning's ``PlaningBoat`` for ``params`` at ``speed_ms``, not yet solved."""
    mid = config.station == "mid"
    return planing_boat_class()(
        speed=speed_ms,
        weight=params.weight_n,
        beam=params.chine_beam_mid_m if mid else params.chine_beam_m,
        lcg=params.lcg_m,
        vcg=params.vcg_m,
        r_g=params.pitch_gyradius_m,
        beta=params.deadrise_mid_deg if mid else params.deadrise_deg,
        epsilon=params.thrust_angle_deg,
        vT=params.thrust_vcg_m,
        lT=params.thrust_lcg_m,
        loa=params.loa_m,
        ahr=config.hull_roughness_m,
        rho=rho_water,
        nu=nu_water,
        g=params.g,
        wetted_lengths_type=config.wetted_lengths_type,
    )


def savitsky(
    params: PlaningHullParameters,
    speed_ms: float,
    config: OracleConfig,
    rho_water: float,
    nu_water: float,
) -> SavitskyResult:
    """openplaning's steady calm-water state at ``speed_ms`` (see the module doc).

    openplaning changes the global warning filters while it solves; they are restored here.
    """
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        boat = planing_boat(params, speed_ms, config, rho_water, nu_water)
        boat.get_steady_trim()
        boat.get_forces()
        boat.get_eom_matrices()
        boat.check_porpoising()
    notes = tuple(dict.fromkeys(str(w.message) for w in caught))
    (eig, settling), (chart, critical) = boat.porpoising
    hydro_x, hydro_z = float(boat.hydrodynamic_force[0]), float(boat.hydrodynamic_force[1])
    friction_x = float(boat.skin_friction[0])
    thrust_x, thrust_z = float(boat.thrust_force[0]), float(boat.thrust_force[1])
    return SavitskyResult(
        speed_ms=float(speed_ms),
        mass_kg=params.mass_kg,
        resistance_n=hydro_x + friction_x,
        hydrodynamic_n=hydro_x,
        friction_n=friction_x,
        thrust_n=float((thrust_x**2 + thrust_z**2) ** 0.5),
        lift_n=hydro_z,
        trim_deg=float(boat.tau),
        cg_height_m=float(boat.z_wl),
        keel_wetted_length_m=float(boat.L_K),
        chine_wetted_length_m=float(boat.L_C),
        mean_wetted_length_beam_ratio=float(boat.lambda_W),
        wetted_area_m2=float(boat.wetted_bottom_area),
        pressure_centre_m=float(boat.lcp),
        porpoising_eigenvalue=bool(eig),
        pitch_settling_s=float(settling),
        porpoising_chart=bool(chart),
        critical_trim_deg=float(critical),
        notes=notes,
    )


@dataclass(frozen=True)
class SeawayResult:
    """openplaning's Savitsky & Brown (1976) head-seas figures at one speed and H_s (SI; g)."""

    speed_ms: float
    """Speed (m/s)."""
    hs_m: float
    """Significant wave height (m)."""
    trim_deg: float
    """The calm-water trim the regressions take (deg)."""
    added_resistance_n: float
    """Added resistance in waves R_AW (N)."""
    impact_accel_cg_g: float
    """Average impact acceleration at the CG (g)."""
    impact_accel_bow_g: float
    """Average impact acceleration at the bow (g)."""
    notes: tuple[str, ...]
    """openplaning's warnings (ranges of the regressions left), deduplicated."""


def savitsky_seaway(
    params: PlaningHullParameters,
    speed_ms: float,
    hs_m: float,
    config: OracleConfig,
    rho_water: float,
    nu_water: float,
) -> SeawayResult:
    """openplaning's ``get_seaway_behavior`` (Savitsky & Brown 1976: ``seaway_drag_type`` 1) for
    ``params`` at ``speed_ms`` in head seas of significant height ``hs_m``, at its own steady
    calm-water trim (:func:`savitsky`'s), the length overall ``params.loa_m``."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        boat = planing_boat(params, speed_ms, config, rho_water, nu_water)
        boat.H_sig = float(hs_m)
        boat.get_steady_trim()
        boat.get_seaway_behavior()
    n_cg, n_bow = (float(v) for v in boat.avg_impact_acc)
    return SeawayResult(
        speed_ms=float(speed_ms),
        hs_m=float(hs_m),
        trim_deg=float(boat.tau),
        added_resistance_n=float(boat.R_AW),
        impact_accel_cg_g=n_cg,
        impact_accel_bow_g=n_bow,
        notes=tuple(dict.fromkeys(str(w.message) for w in caught)),
    )
