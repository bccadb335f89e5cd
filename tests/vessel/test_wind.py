"""Wind: eq. 3.17 loads by hand from Table A.1 and from Isherwood's 1972 table, the table model
against the thesis's polynomial, the Taichi loads against the NumPy reference in both models, and
the gust process against the statistics of a random walk and an Ornstein-Uhlenbeck process."""

import dataclasses
import math

import numpy as np
import pytest
import torch

from vessel.config import BOATS_DIR, load_boat_config
from vessel.wind import (
    ISHERWOOD_1972_ANGLES_RAD,
    WindModel,
    isherwood_1972_nodes,
    isherwood_coefficients,
    relative_wind,
    wind_loads,
)

# Thesis Appendix A, Table A.1, typed from the thesis (p_1 .. p_10, angle in degrees).
P_X = [
    -1.64882367716472e-17,
    1.22916417745904e-14,
    -3.61488114298683e-12,
    5.16612271798030e-10,
    -3.32200462754575e-08,
    1.43546889713605e-07,
    9.15407197493763e-05,
    -0.00407842083170941,
    0.0486513349761720,
    0.258987460484858,
]
P_Y = [
    1.21149434755140e-17,
    -9.50518372731261e-15,
    3.04837551595768e-12,
    -5.10377316842586e-10,
    4.67775061186077e-08,
    -2.16628885201390e-06,
    3.08962520011244e-05,
    0.000660920447195799,
    0.00787254304240812,
    0.00215461443447406,
]
P_N = [
    5.49108052515805e-18,
    -4.53194159810532e-15,
    1.55811005495267e-12,
    -2.87052554715277e-10,
    3.02063438699443e-08,
    -1.77388229844598e-06,
    5.17410391200879e-05,
    -0.000611673305111313,
    0.00961157461297032,
    -0.000239606630111893,
]
RHO_AIR = 1.225  # thesis eq. 3.5
KNOT = 1852.0 / 3600.0


@pytest.fixture(scope="module")
def boat():
    """The shipped boat in the thesis's model: its [air] holds Table A.1's fit."""
    return load_boat_config(BOATS_DIR / "test_boat_thesis.toml")


def table_boat(boat):
    """The Test boat with Isherwood's 1972 table carrying all its air loads (no panel drag)."""
    air = dataclasses.replace(
        boat.air,
        isherwood_model="table",
        C_air=0.0,
        isherwood_cx=(),
        isherwood_cy=(),
        isherwood_cn=(),
        isherwood_side_range_deg=(),
    )
    return dataclasses.replace(boat, air=air)


@pytest.fixture(scope="module", params=["polynomial", "table"])
def either_boat(request, boat):
    return boat if request.param == "polynomial" else table_boat(boat)


def _hand(boat, speed, gamma_from_deg, side):
    """eq. 3.17 by hand: side = +1 wind from starboard (pushes to port, +y), -1 from port."""
    q = 0.5 * RHO_AIR * speed**2
    a = abs(gamma_from_deg)
    inside = 10.0 <= a <= 170.0
    return (
        -q * boat.air.A_T * np.polyval(P_X, a),  # Isherwood C_X > 0 pushes aft
        side * q * boat.air.A_L * np.polyval(P_Y, a) * inside,
        side * q * boat.air.A_L * boat.loa_m * np.polyval(P_N, a) * inside,
    )


def test_table_a1_in_the_config_is_the_thesis_table(boat):
    np.testing.assert_array_equal(boat.air.isherwood_cx, P_X)
    np.testing.assert_array_equal(boat.air.isherwood_cy, P_Y)
    np.testing.assert_array_equal(boat.air.isherwood_cn, P_N)


def test_head_wind_pushes_the_boat_aft(boat):
    heading = 0.3
    loads = wind_loads(boat, 10.0, heading + math.pi, heading, 0.0, 0.0)
    np.testing.assert_allclose(loads, _hand(boat, 10.0, 0.0, 1), rtol=1e-12, atol=1e-9)
    assert loads[0] < 0.0


def test_beam_wind_from_starboard_pushes_to_port_and_turns_the_bow_to_leeward(boat):
    heading = -1.1
    # The wind blows toward port (+y of the boat), i.e. it comes from starboard.
    loads = wind_loads(boat, 12.0, heading + math.pi / 2, heading, 0.0, 0.0)
    np.testing.assert_allclose(loads, _hand(boat, 12.0, 90.0, 1), rtol=1e-12)
    assert loads[1] > 0.0 and loads[2] > 0.0
    mirrored = wind_loads(boat, 12.0, heading - math.pi / 2, heading, 0.0, 0.0)
    np.testing.assert_allclose(mirrored, _hand(boat, 12.0, 90.0, -1), rtol=1e-12)


def test_following_wind_pushes_forward(boat):
    loads = wind_loads(boat, 8.0, 0.0, 0.0, 0.0, 0.0)
    np.testing.assert_allclose(loads, _hand(boat, 8.0, 180.0, 1), rtol=1e-12, atol=1e-9)
    assert loads[0] > 0.0


def test_boat_speed_and_current_make_apparent_wind(boat):
    # Calm air, boat making 6 m/s through water with 0.5 m/s of following current: a head wind of
    # 6.5 m/s over the boat.
    loads = wind_loads(boat, 0.0, 0.0, 0.0, 6.0, 0.0, u_c=0.5)
    np.testing.assert_allclose(loads, _hand(boat, 6.5, 0.0, 1), rtol=1e-12, atol=1e-9)


def test_oblique_wind_with_motion_by_hand(boat):
    speed, direction, heading = 8.0, math.radians(200.0), math.radians(100.0)
    u, v, u_c, v_c = 3.0, 0.5, 0.2, -0.1
    g = direction - heading  # eq. 3.16 by hand
    u_r = speed * math.cos(g) - (u + u_c)
    v_r = speed * math.sin(g) - (v + v_c)
    v_rel = math.hypot(u_r, v_r)  # eq. 3.15
    from_deg = math.degrees(math.atan2(-v_r, -u_r))  # where the apparent wind comes from
    assert -170.0 < from_deg < -10.0  # from the starboard bow
    loads = wind_loads(boat, speed, direction, heading, u, v, u_c, v_c)
    np.testing.assert_allclose(loads, _hand(boat, v_rel, from_deg, 1), rtol=1e-12)
    np.testing.assert_allclose(
        relative_wind(speed, direction, heading, u, v, u_c, v_c), (u_r, v_r, v_rel), rtol=1e-12
    )


def test_coefficients_fold_and_vanish_outside_the_tabulated_range(boat):
    deg = np.array([0.0, 5.0, 9.9, 10.0, 45.0, 90.0, 135.0, 170.0, 170.1, 175.0, 180.0])
    c_x, c_y, c_n = isherwood_coefficients(np.radians(deg), boat)
    cx_m, cy_m, cn_m = isherwood_coefficients(np.radians(-deg), boat)
    np.testing.assert_allclose(c_x, -np.polyval(P_X, deg), rtol=1e-12)
    np.testing.assert_allclose(cx_m, c_x, rtol=1e-12)
    outside = (deg < 10.0) | (deg > 170.0)
    assert np.all(c_y[outside] == 0.0) and np.all(c_n[outside] == 0.0)
    # Positive angles are winds from port: they push to starboard (-y).
    np.testing.assert_allclose(c_y[~outside], -np.polyval(P_Y, deg[~outside]), rtol=1e-12)
    np.testing.assert_allclose(cy_m, -c_y, rtol=1e-12)
    np.testing.assert_allclose(cn_m, -c_n, rtol=1e-12)
    # Angles wrap: 350 deg is -10 deg.
    np.testing.assert_allclose(
        isherwood_coefficients(np.radians(350.0), boat),
        isherwood_coefficients(np.radians(-10.0), boat),
        rtol=1e-9,
    )


def test_taichi_body_loads_equal_the_numpy_reference(either_boat):
    boat = either_boat
    n = 512
    gen = np.random.default_rng(42)
    model = WindModel(n, boat, seed=5)
    state = np.stack(
        [
            gen.uniform(0.0, 15.0, n),
            gen.uniform(-2.0, 2.0, n),
            gen.uniform(0.0, 2 * np.pi, n),
            gen.uniform(-0.3, 0.3, n),
        ],
        axis=1,
    )
    cap = np.where(gen.random(n) < 0.2, 5.0, np.inf)
    model.state.from_numpy(state.astype(np.float32))
    model.max_speed.from_numpy(cap.astype(np.float32))
    heading = gen.uniform(-np.pi, np.pi, n)
    u, v = gen.uniform(-3.0, 15.0, n), gen.uniform(-2.0, 2.0, n)
    got = model.loads(heading, u, v)
    s32 = state.astype(np.float32).astype(np.float64)
    speed = np.clip(s32[:, 0] + s32[:, 1], 0.0, cap)
    ref = np.stack(
        wind_loads(
            boat,
            speed,
            s32[:, 2] + s32[:, 3],
            heading.astype(np.float32),
            u.astype(np.float32),
            v.astype(np.float32),
        ),
        axis=1,
    )
    scale = np.abs(ref).max(axis=0)
    np.testing.assert_allclose(got, ref, rtol=1e-4, atol=1e-5 * scale.max())
    np.testing.assert_allclose(model.speed_ms(), speed, rtol=1e-6)


# Isherwood (1972), three rows typed again from MSS isherwood72.m for the hand computation below:
# (A_0..A_6), (B_0..B_6), (C_0..C_5) at 0, 90 and 180 deg.
ROWS_1972 = {
    0: ((2.152, -5.00, 0.243, -0.164, 0.0, 0.0, 0.0), (0.0,) * 7, (0.0,) * 6),
    9: (
        (0.355, 0.0, 0.0, 0.0, -0.247, 0.0, 0.018),
        (0.889, 0.0, 0.138, 0.0, 0.0, -0.66, 0.0),
        (0.2627, 0.0, 0.0, 0.0, 0.0, -0.508),
    ),
    18: ((-2.529, 3.76, -0.174, 0.128, 0.0, 1.55, 0.0), (0.0,) * 7, (0.0,) * 6),
}


def test_1972_regression_by_hand_at_head_beam_and_following_wind(boat):
    air, length, beam = boat.air, boat.loa_m, boat.beam_m
    lateral, frontal = 2.0 * air.A_L / length**2, 2.0 * air.A_T / beam**2
    slender, perimeter, centroid = length / beam, air.S / length, air.C / length
    nodes = isherwood_1972_nodes(boat)
    for row, (a, b, c) in ROWS_1972.items():
        c_x = a[0] + a[1] * lateral + a[2] * frontal + a[3] * slender + a[4] * perimeter
        c_x += a[5] * centroid + a[6] * air.M
        c_y = b[0] + b[1] * lateral + b[2] * frontal + b[3] * slender + b[4] * perimeter
        c_y += b[5] * centroid + b[6] * air.A_SS / air.A_L
        c_n = c[0] + c[1] * lateral + c[2] * frontal + c[3] * slender + c[4] * perimeter
        c_n += c[5] * centroid
        np.testing.assert_allclose(nodes[:, row], (c_x, c_y, c_n), rtol=1e-12, atol=1e-15)
    # Isherwood's signs: a head wind pushes aft (C_X > 0), a following one ahead, a beam wind to
    # leeward (C_Y > 0).
    assert nodes[0, 0] > 0.0 > nodes[0, 18] and nodes[1, 9] > 0.0


def test_table_reproduces_the_thesis_polynomial_at_mid_angles(boat):
    """Table A.1 is a 9th-order fit of the 1972 regression for the Test boat with another centroid
    distance C than this config's: fitting that one number (closed form: the regression is linear
    in C/L) makes the table follow the polynomial where the fit is trustworthy, 20-160 deg. C_N
    (to 0.03) and C_Y (to 0.15, the fit's ripple) depend on C; C_X does not below 160 deg, and
    0.3 is the depth of the table's dip at 40-50 deg that the polynomial smooths over. A slipped
    sign or parameter breaks it (with C_X's sign flipped the rms misfit is 0.46)."""
    air = boat.air
    deg = np.degrees(ISHERWOOD_1972_ANGLES_RAD)
    mid = (deg >= 20.0) & (deg <= 160.0)
    poly = np.stack([np.polyval(p, deg[mid]) for p in (P_X, P_Y, P_N)])

    def nodes(centroid_m):
        other = dataclasses.replace(boat, air=dataclasses.replace(air, C=centroid_m))
        return isherwood_1972_nodes(other)[:, mid]

    slope = nodes(2.0) - nodes(1.0)  # per metre of C
    base = nodes(1.0) - slope
    centroid = np.sum(slope * (poly - base)) / np.sum(slope * slope)
    misfit = np.abs(nodes(centroid) - poly).max(axis=1)
    assert 1.5 < centroid < 3.0  # m from the bow (this config: 6.5 m)
    np.testing.assert_array_less(misfit, [0.3, 0.15, 0.03])


def test_table_interpolation_meets_the_nodes_and_stays_between_them(boat):
    ship = table_boat(boat)
    nodes = isherwood_1972_nodes(ship)
    c_x, c_y, c_n = isherwood_coefficients(ISHERWOOD_1972_ANGLES_RAD, ship)
    # Body signs of positive angles (from port): C_X = -C_X(table), the side ones to starboard.
    np.testing.assert_allclose(np.stack([-c_x, -c_y, -c_n]), nodes, rtol=1e-12, atol=1e-12)
    mirrored = isherwood_coefficients(-ISHERWOOD_1972_ANGLES_RAD[1:-1], ship)
    np.testing.assert_allclose(mirrored[0], c_x[1:-1], rtol=1e-12)
    np.testing.assert_allclose(mirrored[1:], [-c_y[1:-1], -c_n[1:-1]], rtol=1e-12)
    # Near head and following wind every value lies between its two neighbouring nodes.
    step = ISHERWOOD_1972_ANGLES_RAD[1]
    for first in (0, 1, 16, 17):
        gamma = np.linspace(first * step, (first + 1) * step, 41)
        for got, node in zip(isherwood_coefficients(gamma, ship), nodes):
            lo, hi = sorted((-node[first], -node[first + 1]))
            assert np.all((got >= lo - 1e-12) & (got <= hi + 1e-12))


def test_table_drift_changes_head_wind_drag_no_more_than_the_table(boat):
    """With a few degrees of drift the table's C_X moves by at most its own change from 0 to
    10 deg, pro rata; the polynomial's rises by 0.12 at 3.4 deg, a fit artefact."""
    drift = np.radians(np.linspace(0.0, 10.0, 51))
    table_x = -isherwood_coefficients(drift, table_boat(boat))[0]
    nodes = isherwood_1972_nodes(boat)[0]
    np.testing.assert_allclose(
        table_x, nodes[0] + (nodes[1] - nodes[0]) * drift / drift[-1], rtol=1e-12
    )
    poly_x = -isherwood_coefficients(np.radians([0.0, 3.4]), boat)[0]
    assert poly_x[1] - poly_x[0] > 0.1


def test_table_loads_by_hand_and_mirrored(boat):
    ship = table_boat(boat)
    nodes = isherwood_1972_nodes(ship)
    speed, heading = 11.0, 0.4
    q = 0.5 * RHO_AIR * speed**2
    head = wind_loads(ship, speed, heading + math.pi, heading, 0.0, 0.0)
    np.testing.assert_allclose(head, (-q * boat.air.A_T * nodes[0, 0], 0.0, 0.0), atol=1e-9)
    # From starboard: pushed to port (+y), bow to port (+z), as the polynomial model.
    beam = wind_loads(ship, speed, heading + math.pi / 2, heading, 0.0, 0.0)
    expected = q * np.array([-boat.air.A_T, boat.air.A_L, boat.air.A_L * boat.loa_m]) * nodes[:, 9]
    np.testing.assert_allclose(beam, expected, rtol=1e-12)
    port = wind_loads(ship, speed, heading - math.pi / 2, heading, 0.0, 0.0)
    np.testing.assert_allclose(port, expected * [1.0, -1.0, -1.0], rtol=1e-12)


def test_taichi_table_loads_equal_the_numpy_reference_at_every_angle(boat):
    """A sweep of apparent-wind angles over both sides, the tabulated ones (and +-pi) included."""
    ship = table_boat(boat)
    from_deg = np.concatenate([np.arange(-180.0, 180.0, 10.0), np.linspace(-179.5, 179.5, 479)])
    n = len(from_deg)
    model = WindModel(n, ship, seed=0)
    speed = 9.0
    heading = np.linspace(-3.0, 3.0, n)
    direction = heading + np.radians(from_deg) + math.pi  # blows toward where it does not come from
    state = np.zeros((n, 4), np.float32)
    state[:, 0], state[:, 2] = speed, direction
    model.state.from_numpy(state)
    model.max_speed.from_numpy(np.full(n, np.inf, np.float32))
    got = model.loads(heading, 0.0, 0.0)
    s32 = state.astype(np.float64)
    ref = np.stack(wind_loads(ship, s32[:, 0], s32[:, 2], heading.astype(np.float32), 0.0, 0.0), 1)
    for k in range(3):  # float32 against float64, relative to each load's largest value
        np.testing.assert_allclose(
            got[:, k], ref[:, k], rtol=1e-4, atol=1e-5 * np.abs(ref[:, k]).max()
        )


@pytest.mark.parametrize(
    "changes, field",
    [
        ({"isherwood_model": "tabel"}, "isherwood_model"),
        ({"isherwood_model": "table"}, "isherwood_cx"),  # the polynomial left in
        ({"isherwood_cx": ()}, "isherwood_cx"),  # the polynomial model without its fit
        ({"isherwood_side_range_deg": (10.0,)}, "isherwood_side_range_deg"),
        ({"isherwood_side_range_deg": (170.0, 10.0)}, "isherwood_side_range_deg"),
    ],
)
def test_bad_isherwood_fields_are_refused_by_name(boat, changes, field):
    with pytest.raises(ValueError, match=field):
        dataclasses.replace(boat.air, **changes)


def test_the_table_model_refuses_the_panel_air_drag(boat):
    with pytest.raises(ValueError, match="C_air must be 0"):
        dataclasses.replace(table_boat(boat).air, C_air=0.85)


def test_gust_process_statistics(boat):
    n, dt = 4096, 0.05
    v0 = 10.0 * KNOT
    model = WindModel(n, boat, seed=11)
    model.reset(np.ones(n, bool), mean_speed_ms=v0, initial_gust_ms=0.0)
    t_const, gain = math.sqrt(286.0 / 10.0), math.sqrt(5286.0 * 0.05 * 10.0)  # eq. 3.14 by hand
    np.testing.assert_allclose(model.time_constant.to_numpy(), t_const, rtol=1e-5)
    np.testing.assert_allclose(model.gain.to_numpy(), gain, rtol=1e-5)
    # White-noise intensity: the thesis's per-frame std (0.5 kn, 2 deg) times sqrt(0.02 s).
    sig_v = 0.5 * KNOT * math.sqrt(0.02)
    sig_d = math.radians(2.0) * math.sqrt(0.02)
    start = model.state.to_numpy().astype(np.float64)
    warm = round(6 * t_const / dt)
    for _ in range(warm):
        model.step(dt)
    x = model.state.to_numpy().astype(np.float64)
    elapsed = warm * dt
    # Random walks x_1, x_3: zero-mean increments with std sigma sqrt(t).
    for k, sig in ((0, sig_v), (2, sig_d)):
        inc = x[:, k] - start[:, k]
        assert inc.std() == pytest.approx(sig * math.sqrt(elapsed), rel=0.05)
        assert abs(inc.mean()) < 4 * sig * math.sqrt(elapsed / n)
    # Gusts x_2, x_4: Ornstein-Uhlenbeck with stationary std K sigma / sqrt(2 T).
    for k, sig in ((1, sig_v), (3, sig_d)):
        assert x[:, k].std() == pytest.approx(gain * sig / math.sqrt(2 * t_const), rel=0.05)
    lag = round(0.5 * t_const / dt)
    for _ in range(lag):
        model.step(dt)
    later = model.state.to_numpy().astype(np.float64)
    for k in (1, 3):
        corr = np.corrcoef(x[:, k], later[:, k])[0, 1]
        assert corr == pytest.approx(math.exp(-lag * dt / t_const), abs=0.04)


def test_reset_defaults_random_directions_and_determinism(boat):
    n = 4096
    a, b, other = WindModel(n, boat, seed=1), WindModel(n, boat, seed=1), WindModel(n, boat, seed=2)
    for model in (a, b, other):
        model.reset(np.arange(n))
        model.step(0.1)
    np.testing.assert_array_equal(a.state.to_numpy(), b.state.to_numpy())
    assert not np.array_equal(a.state.to_numpy(), other.state.to_numpy())
    model = WindModel(n, boat, seed=3)
    model.reset(np.ones(n, bool))
    # Thesis: x_1(0) = 5 kn, x_2(0) = 0.5 kn, psi_w(0) uniform in [0, 360) deg.
    np.testing.assert_allclose(model.speed_ms(), 5.5 * KNOT, rtol=1e-6)
    direction = model.direction_rad()
    assert direction.min() >= 0.0 and direction.max() < 2 * np.pi
    from scipy import stats

    assert stats.kstest(direction / (2 * np.pi), "uniform").pvalue > 1e-3


@pytest.mark.parametrize("kind", ["numpy-mask", "numpy-index", "torch-mask", "torch-index"])
def test_reset_of_a_subset_leaves_the_others_untouched(boat, kind):
    n = 64
    model = WindModel(n, boat, seed=9)
    model.reset(np.ones(n, bool))
    for _ in range(5):
        model.step(0.1)
    before = model.state.to_numpy()
    t_before = model.time_constant.to_numpy()
    chosen = np.zeros(n, bool)
    chosen[[3, 17, 40]] = True
    boats = {
        "numpy-mask": chosen,
        "numpy-index": np.flatnonzero(chosen),
        "torch-mask": torch.from_numpy(chosen),
        "torch-index": torch.from_numpy(np.flatnonzero(chosen)),
    }[kind]
    model.reset(boats, mean_speed_ms=7.0, initial_gust_ms=0.0, max_speed_ms=6.0, direction_rad=1.25)
    after = model.state.to_numpy()
    np.testing.assert_array_equal(after[~chosen], before[~chosen])
    np.testing.assert_array_equal(model.time_constant.to_numpy()[~chosen], t_before[~chosen])
    np.testing.assert_allclose(after[chosen], [[7.0, 0.0, 1.25, 0.0]] * 3, rtol=1e-6)
    np.testing.assert_allclose(model.speed_ms()[chosen], 6.0)  # capped


def test_keyed_draws_follow_the_key_not_the_slot_or_its_history(boat):
    """A boat reset with key k draws what key k draws in any other slot of any other batch size,
    whatever ran in that slot before; unkeyed resets keep drawing from the slot."""
    keys = np.array([5, 123456, 7, 2**31 - 1])
    big, small = WindModel(16, boat, seed=4), WindModel(4, boat, seed=4)
    big.reset(np.ones(16, bool))
    for _ in range(7):  # a history in the big model's slots
        big.step(0.05)
    slots = np.array([9, 2, 15, 0])
    per_big = np.zeros(16, np.int64)
    per_big[slots] = keys
    big.reset(slots, mean_speed_ms=3.0, keys=per_big)
    small.reset(np.arange(4), mean_speed_ms=3.0, keys=keys)
    for _ in range(11):
        big.step(0.05)
        small.step(0.05)
    np.testing.assert_array_equal(big.state.to_numpy()[slots], small.state.to_numpy())
    np.testing.assert_array_equal(big.direction_rad()[slots], small.direction_rad())
    # Without keys the same boats in other slots draw other numbers.
    plain = WindModel(16, boat, seed=4)
    plain.reset(slots, mean_speed_ms=3.0)
    for _ in range(11):
        plain.step(0.05)
    assert not np.array_equal(plain.state.to_numpy()[slots], small.state.to_numpy())
    with pytest.raises(ValueError, match="keys"):
        small.reset(np.arange(4), keys=np.array([0, 1, 2, -1]))


def test_thesis_direction_split_is_available(boat):
    thesis = dataclasses.replace(
        boat, wind=dataclasses.replace(boat.wind, direction_gust_fraction=0.1)
    )
    model = WindModel(4, thesis, seed=0)
    model.reset(np.ones(4, bool), direction_rad=2.0)
    np.testing.assert_allclose(model.state.to_numpy()[:, 2:], [[1.8, 0.2]] * 4, rtol=1e-6)


def test_bad_reset_arguments_are_refused(boat):
    model = WindModel(8, boat, seed=0)
    with pytest.raises(ValueError, match="mean_speed_ms"):
        model.reset(np.ones(8, bool), mean_speed_ms=-1.0)
    with pytest.raises(ValueError, match="shape"):
        model.reset(np.ones(5, bool))
    with pytest.raises(ValueError, match="indices"):
        model.reset(np.array([9]))
    with pytest.raises(ValueError, match="num_boats"):
        WindModel(0, boat, seed=0)
