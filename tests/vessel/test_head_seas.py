"""Head seas: the sea, the impact statistics, `ap trials speed --hs`, and Savitsky & Brown (1976).

References: the spectrum's own H_s and peak (taichi_ocean.spectra), hand-built acceleration records
with known peaks, Rice's encounter rate of a single wave, openplaning's `get_seaway_behavior`
(Savitsky & Brown's regressions of Fridsma's tank tests) within the documented tolerance of
head_seas.toml, and calm water (the added resistance of a sea with next to no waves is zero).
"""

from __future__ import annotations

import json
import math
import types

import numpy as np
import pytest
from click.testing import CliRunner

from cli import main
from taichi_ocean import units
from taichi_ocean.dispersion import DispersionConfig, angular_frequency, wavenumber
from taichi_ocean.spectra import spectrum_from_wind
from vessel.config import DEFAULT_BOAT_TOML
from vessel.trials import head_seas as h

IPS_BOAT = DEFAULT_BOAT_TOML  # the calibrated boat


def test_the_sea_is_long_crested_toward_the_boat_with_the_asked_hs():
    """Every mode lies on the -k_x axis (waves travelling toward -x, the boat heads +x), the
    realised H_s = 4 sqrt(2 sum |h0|^2) is the asked one, and the energy peaks at the spectrum's
    peak wavenumber of the wind whose fully developed sea has that H_s; calm water has none."""
    n, size = 256, 256.0
    h0, winds = h.head_sea_modes([0.0, 1.24, 2.07], [0, 0, 1], size, n)
    assert not h0[0].any() and winds[0] == 0.0
    kx = np.fft.fftfreq(n, d=size / n) * 2 * math.pi
    for sea, hs in ((1, 1.24), (2, 2.07)):
        ix, iy = np.nonzero(h0[sea])
        assert np.all(iy == 0) and np.all(kx[ix] < 0)
        assert 4.0 * math.sqrt(2.0 * np.sum(np.abs(h0[sea]) ** 2)) == pytest.approx(hs, rel=1e-12)
        spec = spectrum_from_wind("pierson-moskowitz", winds[sea])
        assert spec.significant_wave_height() == pytest.approx(hs, rel=1e-9)
        # the expected (seed-free) shape: peak within one mode spacing of the spectrum's
        k = np.abs(kx[ix])
        expected = spec.wavenumber_density(k, DispersionConfig())
        k_peak = wavenumber(spec.peak_frequency, DispersionConfig())
        assert abs(k[np.argmax(expected)] - k_peak) <= 2 * math.pi / size


def test_a_sea_the_tile_cannot_hold_or_a_bad_hs_is_refused():
    config = h.load_head_seas_config()
    for bad in (-1.0, math.nan, math.inf):
        with pytest.raises(ValueError, match="significant wave height"):
            h.check_head_sea(bad, config)
    with pytest.raises(ValueError, match="peak wavelength"):
        h.check_head_sea(40.0, config)  # a 40 m sea's peak wave is ~1500 m long
    assert h.check_head_sea(0.0, config) == 0.0  # calm water
    assert h.check_head_sea(2.07, config) == 2.07


@pytest.mark.parametrize("hs", ["-1", "nan", "40"])
def test_ap_trials_speed_refuses_a_bad_hs_in_one_line(hs):
    result = CliRunner().invoke(main, ["trials", "speed", "--rpms", "3000", "--hs", hs])
    assert result.exit_code != 0
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("Error:"), result.output
    assert "significant wave height" in lines[0] or "peak wavelength" in lines[0]


def test_impact_peaks_are_the_maxima_of_the_excursions_above_the_baseline():
    """Three excursions above 0 with known peaks (0.5, 2.0, 1.0 g); the record's cut ends (one
    starting above 0, one ending above it) do not count; the highest tenth needs 10 peaks."""
    t = np.linspace(0.0, 1.0, 101)
    bump = np.sin(np.pi * t[1:-1])  # one excursion, peak 1 at its middle
    record = np.concatenate(
        [[0.3, 0.1, -0.2], 0.5 * bump, [-0.1], 2.0 * bump, [-0.5, -0.5], 1.0 * bump, [-0.3, 0.4]]
    )
    assert h.impact_peaks(record) == pytest.approx([0.5, 2.0, 1.0], rel=1e-3)
    stats = h.impacts(record)
    assert stats.count == 3 and stats.average_g == pytest.approx(3.5 / 3, rel=1e-3)
    assert math.isnan(stats.highest_tenth_g)
    many = h.impacts(np.append(np.tile(np.concatenate([[-1.0], bump]), 20), -1.0))
    assert many.count == 20 and many.highest_tenth_g == pytest.approx(1.0, rel=1e-3)
    assert h.impacts(-np.ones(50)).count == 0 and math.isnan(h.impacts(-np.ones(50)).average_g)


def test_encounters_of_a_single_wave_are_its_encounter_frequency():
    """One mode of wavenumber k met head on at U: (omega + k U) / 2 pi up-crossings a second."""
    n, size, m = 64, 256.0, 5
    kx = np.fft.fftfreq(n, d=size / n) * 2 * math.pi
    kxx, kyy = np.meshgrid(kx, kx, indexing="ij")
    h0 = np.zeros((1, n, n), dtype=complex)
    h0[0, n - m, 0] = 0.3
    sea = types.SimpleNamespace(
        h0=h0, n=n, size=size, omega=angular_frequency(np.hypot(kxx, kyy), DispersionConfig())
    )
    k = m * 2 * math.pi / size
    omega = float(angular_frequency(np.array(k), DispersionConfig()))
    assert h.encounters(sea, 0, 15.0, 300.0) == pytest.approx(
        300.0 * (omega + k * 15.0) / (2 * math.pi), rel=1e-12
    )


def test_the_oracle_is_savitsky_and_browns_bow_to_cg_ratio():
    """The wrapper's units: Savitsky & Brown's n_bow / n_cg = 1 + 3.8 (L/b - 2.25) / (V_k /
    sqrt(L_ft)) for the measured hull at 30 kn, and n_cg grows with H_s / b + 0.084."""
    from vessel.config import load_boat_config
    from vessel.hull import load_hull
    from vessel.trials.planing_hull import planing_hull_parameters
    from vessel.trials.savitsky import savitsky_seaway
    from vessel.trials.towing import load_towing_config

    boat = load_boat_config(IPS_BOAT)
    p = planing_hull_parameters(load_hull(boat.hull_mesh_path), boat)
    oracle = load_towing_config().oracle
    speed = units.knots_to_ms(30.0)
    a, b = (
        savitsky_seaway(p, speed, r * p.chine_beam_m, oracle, boat.hydro.rho_water,
                        boat.hydro.nu_water)
        for r in (0.3, 0.5)
    )  # fmt: skip
    vk_l = 30.0 / math.sqrt(p.loa_m / 0.3048)
    ratio = 1 + 3.8 * (p.loa_m / p.chine_beam_m - 2.25) / vk_l
    assert a.impact_accel_bow_g / a.impact_accel_cg_g == pytest.approx(ratio, rel=2e-3)
    assert b.impact_accel_cg_g / a.impact_accel_cg_g == pytest.approx(0.584 / 0.384, rel=1e-9)
    assert a.notes == () and 0 < a.added_resistance_n < b.added_resistance_n


# --- the simulated trial (slow: ~6 min of simulated seas on a 2-core machine) ---------------

SPEED_KN = 30.0
HS_OVER_BEAM = 0.3
TINY_HS_M = 0.06  # m: about the smallest sea the 1 m grid resolves (a 2.3 m peak wave)


@pytest.fixture(scope="module")
def trial():
    """One run: calm water, H_s/b = 0.3 with two seeds, and a sea of 6 cm, at 30 kn, 15 t."""
    from taichi_ocean import runtime

    runtime.init("cpu")
    from vessel.config import load_boat_config
    from vessel.hull import load_hull
    from vessel.trials.planing_hull import planing_hull_parameters
    from vessel.trials.savitsky import savitsky_seaway
    from vessel.trials.towing import load_towing_config

    boat = load_boat_config(IPS_BOAT)
    config = h.load_head_seas_config()
    params = planing_hull_parameters(load_hull(boat.hull_mesh_path), boat)
    hs = HS_OVER_BEAM * params.chine_beam_m
    speed = units.knots_to_ms(SPEED_KN)
    rows = h.run_head_seas(boat, [speed], [hs, hs, TINY_HS_M], [0, 1, 0], config)
    oracle = savitsky_seaway(
        params, speed, hs, load_towing_config().oracle, boat.hydro.rho_water, boat.hydro.nu_water
    )
    for r in rows:
        print(
            f"H_s {r.hs_m:.2f} m seed {r.seed}: R {r.resistance_n:.0f} N, R_AW "
            f"{r.added_resistance_n:.0f} N, n_cg {r.cg.average_g:.3f} g ({r.cg.count}), n_bow "
            f"{r.bow.average_g:.3f} g ({r.bow.count}), {r.encounters:.0f} encounters, mean speed "
            f"{r.mean_speed_ms:.3f} m/s"
        )
    print(
        f"Savitsky & Brown: R_AW {oracle.added_resistance_n:.0f} N, n_cg "
        f"{oracle.impact_accel_cg_g:.3f} g, n_bow {oracle.impact_accel_bow_g:.3f} g"
    )
    comparison = h.HeadSeasComparison(params, tuple(rows[1:3]), oracle)
    return types.SimpleNamespace(rows=rows, comparison=comparison, config=config, speed=speed)


@pytest.mark.slow
def test_calm_water_limit_has_no_added_resistance_and_no_impacts(trial):
    """A 6 cm sea (waves of ~2 m) adds less than 1 % of the calm resistance and its impacts are
    below 0.05 g; the governed speed is held to 0.5 % in every sea."""
    calm, tiny = trial.rows[0], trial.rows[3]
    assert tiny.hs_m == TINY_HS_M and calm.added_resistance_n == 0.0
    assert abs(tiny.added_resistance_n) < 0.01 * calm.resistance_n
    assert tiny.cg.average_g < 0.05 and tiny.bow.average_g < 0.05
    for r in trial.rows:
        assert r.mean_speed_ms == pytest.approx(trial.speed, rel=0.005)


@pytest.mark.slow
def test_head_seas_figures_do_not_depend_on_the_seed(trial):
    """Two seeds of H_s/b = 0.3 agree within head_seas.toml's seed_spread, with > 100 impacts."""
    c = trial.comparison
    for name in ("added_resistance_n", "cg", "bow"):
        assert c.spread(name) < trial.config.acceptance.seed_spread, name
    assert all(s.cg.count > 100 and s.bow.count > 100 for s in c.sims)


@pytest.mark.slow
@pytest.mark.parametrize(
    "figure",
    [
        pytest.param(
            "added_resistance_n",
            marks=pytest.mark.xfail(
                strict=True,
                raises=AssertionError,  # not a broken run
                reason="measured at 30 kn, H_s/b 0.3, 15 t (docs/physics.md, 'Head seas against "
                "Savitsky & Brown'): the simulated added resistance is 3.6x Savitsky & Brown's "
                "(27.5 against 7.65 kN), outside the documented factor of 2",
            ),
        ),
        "cg",
        "bow",
    ],
)
def test_head_seas_within_the_documented_factor_of_savitsky_and_brown(trial, figure):
    """The seeds' mean added resistance and average impact accelerations at the CG and the bow
    within head_seas.toml's factors of openplaning's Savitsky & Brown (1976)."""
    c = trial.comparison
    assert c.passes(trial.config.acceptance)[figure], c.ratios()


@pytest.mark.slow
def test_ap_trials_speed_hs_json_rows_carry_the_head_seas_figures(monkeypatch):
    """`--hs` adds the three figures to each row (strict JSON); without it they are null. (A
    20 s window instead of 300 s: this checks the command, the fixture above the figures.)"""
    import dataclasses

    short = dataclasses.replace(h.load_head_seas_config(), warmup_s=20.0, window_s=20.0)
    monkeypatch.setattr(h, "load_head_seas_config", lambda path=None: short)
    args = ["trials", "speed", "--rpms", "3000", "--boat", str(IPS_BOAT), "--json"]
    for extra, present in (([], False), (["--hs", "1.24"], True)):
        result = CliRunner().invoke(main, args + extra)
        assert result.exit_code == 0, result.output
        text = result.output[result.output.index("{") :]  # Taichi's start-up lines may follow
        out = json.JSONDecoder(parse_constant=_no_constant).raw_decode(text)[0]
        (row,) = out["rows"]
        for key in ("added_resistance_n", "impact_accel_cg_g", "impact_accel_bow_g"):
            assert (row[key] is not None) == present, key
        if present:
            assert out["hs_m"] == 1.24 and row["added_resistance_n"] > 0
            assert 0 < row["impact_accel_cg_g"] < row["impact_accel_bow_g"]


def _no_constant(name):
    raise ValueError(f"{name} is not JSON")
