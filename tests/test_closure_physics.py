"""Eqs. 1-4 and the layer algebra of docs/design.md section 1 against hand-computed values."""
import numpy as np
import pytest
from hypothesis import example, given, settings, strategies as st

from bedsorting.closure import physics


def test_saturation_eq3_4_hand_value():
    # p_g = p_f = 0.4: (0.6 * 0.4) / (1 - 0.16) = 0.24 / 0.84
    assert physics.saturation_fine_fraction(0.4, 0.4) == pytest.approx(0.24 / 0.84, rel=1e-15)
    assert physics.saturation_fine_fraction(0.4, 0.4, 0.5) == pytest.approx(0.12 / 0.84, rel=1e-15)


@pytest.mark.parametrize("p_g,p_f", [(0.3, 0.35), (0.45, 0.4), (0.5, 0.25)])
def test_saturation_with_fn_1_is_voids_filled_by_fine_deposit(p_g, p_f):
    # independent derivation per unit bed volume: gravel solids 1 - p_g, the voids p_g hold
    # fines at porosity p_f, i.e. fine solids p_g (1 - p_f)
    fine = p_g * (1 - p_f)
    assert physics.saturation_fine_fraction(p_g, p_f) == pytest.approx(fine / (fine + 1 - p_g), rel=1e-14)


def test_trapping_eq1_2_hand_values():
    beta_sat = 0.3
    assert physics.trapping_coefficient(0.0, beta_sat, 2.0, 1.5) == pytest.approx(2.0)
    # x = 1/2: zeta0 * exp(phi * 0.5 / 0.5) = zeta0 * e^phi
    assert physics.trapping_coefficient(0.15, beta_sat, 2.0, 1.5) == pytest.approx(2.0 * np.exp(1.5), rel=1e-14)
    # x = 0.75: exp(phi * 3)
    assert physics.trapping_coefficient(0.225, beta_sat, 0.1, 0.5) == pytest.approx(0.1 * np.exp(1.5), rel=1e-14)
    z = physics.trapping_coefficient([0.3, 0.31, 0.0], [0.3, 0.3, 0.0], 1.0, 1.0)
    assert np.all(np.isinf(z)), "saturated layers (and beta_sat = 0) trap at an infinite rate"


def test_trapping_phi_zero_is_constant():
    z = physics.trapping_coefficient(np.linspace(0, 0.29, 7), 0.3, 0.7, 0.0)
    np.testing.assert_allclose(z, 0.7, rtol=1e-15)


def test_layer_algebra_round_trip_and_capacity():
    L, p_g, p_f = 0.05, 0.4, 0.35
    beta = np.array([0.0, 0.05, 0.2])
    v_f = physics.fine_volume_from_fraction(beta, L, p_g)
    np.testing.assert_allclose(physics.fine_fraction_from_volume(v_f, L, p_g), beta, rtol=1e-14, atol=1e-16)
    # porosity: p = p_g - V_f / L, by hand for beta = 0.2: V_g = 0.03, V_f = 0.0075
    assert v_f[2] == pytest.approx(0.03 * 0.2 / 0.8)
    assert physics.porosity_from_volume(v_f[2], L, p_g) == pytest.approx(0.4 - 0.0075 / 0.05)
    # capacity with f_n = 1 equals docs/design.md's L p_g (1 - p_f), and fills the pores down to p_g p_f
    beta_sat = physics.saturation_fine_fraction(p_g, p_f)
    cap = physics.fine_capacity(L, p_g, beta_sat)
    assert cap == pytest.approx(L * p_g * (1 - p_f), rel=1e-14)
    assert physics.porosity_from_volume(cap, L, p_g) == pytest.approx(p_g * p_f, rel=1e-14)
    # with f_n < 1 the capacity is exactly where beta reaches beta_sat
    beta_sat_b = physics.saturation_fine_fraction(p_g, p_f, 0.4)
    cap_b = physics.fine_capacity(L, p_g, beta_sat_b)
    assert physics.fine_fraction_from_volume(cap_b, L, p_g) == pytest.approx(beta_sat_b, rel=1e-14)


def test_exchange_rates_eq9_11_conversion():
    tau_a, tau_s = physics.exchange_rates_to_trapping(0.5, 0.25)
    assert tau_a == pytest.approx(np.log(2.0))
    assert tau_s == pytest.approx(np.log(2.0))  # E_sub / (1 - E_sur) = 0.5
    e_sur, e_sub = physics.trapping_to_exchange_rates(tau_a, tau_s)
    assert (e_sur, e_sub) == (pytest.approx(0.5), pytest.approx(0.25))


def test_two_layer_split_hand_values():
    # supply 1 mm, zeta_a L_a = ln 2 (half trapped), zeta_s L_s = ln 4 (3/4 of what passes)
    s = physics.two_layer_split(1e-3, np.log(2), np.log(4), 1.0, 1.0, base="open")
    assert s.trapped_surface == pytest.approx(0.5e-3)
    assert s.trapped_subsurface == pytest.approx(0.375e-3)
    assert s.passed_below == pytest.approx(0.125e-3)
    assert s.excess == pytest.approx(0.0)
    # impermeable base: what passes the subsurface fills it bottom-up
    s = physics.two_layer_split(1e-3, np.log(2), np.log(4), 1.0, 1.0, base="impermeable")
    assert s.trapped_subsurface == pytest.approx(0.5e-3) and s.passed_below == 0.0
    # surface room 0.1 mm: surplus 0.4 mm is excess (a full surface seals); subsurface room
    # 0.2 mm: 0.375 mm wanted, 0.2 trapped, 0.3 mm passes the open base
    s = physics.two_layer_split(1e-3, np.log(2), np.log(4), 1e-4, 2e-4, base="open")
    assert s.trapped_surface == pytest.approx(1e-4)
    assert s.excess == pytest.approx(4e-4)
    assert s.trapped_subsurface == pytest.approx(2e-4)
    assert s.passed_below == pytest.approx(3e-4)
    # impermeable base, full subsurface: what passes it fills the surface from below, up to
    # the surface's room; the rest is excess.  passed_a = 0.5, trapped_s = 0.2 (its room),
    # 0.3 mm back-fills a surface with 0.6 - 0.5 = 0.1 mm of room left -> excess 0.2 mm
    s = physics.two_layer_split(1e-3, np.log(2), np.log(4), 6e-4, 2e-4, base="impermeable")
    assert s.trapped_subsurface == pytest.approx(2e-4)
    assert s.trapped_surface == pytest.approx(6e-4)
    assert s.excess == pytest.approx(2e-4) and s.passed_below == 0.0
    # ... and with ample surface room everything stays in the bed
    s = physics.two_layer_split(1e-3, np.log(2), np.log(4), 1.0, 2e-4, base="impermeable")
    assert s.trapped_surface == pytest.approx(8e-4) and s.excess == pytest.approx(0.0, abs=1e-18)
    # a saturated surface (zeta = inf, no room) sends everything to excess
    s = physics.two_layer_split(1e-3, np.inf, 0.0, 0.0, 1.0)
    assert s.excess == pytest.approx(1e-3) and s.trapped_subsurface == 0.0


def test_two_layer_split_rejects_unknown_base():
    with pytest.raises(ValueError, match="base"):
        physics.two_layer_split(1.0, 1.0, 1.0, 1.0, 1.0, base="leaky")


finite = st.floats(0, 1e-2, allow_nan=False)
depth = st.one_of(st.floats(0, 50), st.just(np.inf))


@settings(max_examples=300, deadline=None)
@given(supply=finite, tau_a=depth, tau_s=depth, room_a=finite, room_s=finite,
       base=st.sampled_from(["open", "impermeable"]))
def test_two_layer_split_conserves_mass_and_respects_rooms(supply, tau_a, tau_s, room_a, room_s, base):
    s = physics.two_layer_split(supply, tau_a, tau_s, room_a, room_s, base=base)
    total = s.trapped_surface + s.trapped_subsurface + s.passed_below + s.excess
    assert abs(total - supply) <= 1e-15 * max(supply, 1e-300) + 1e-300
    for part in (s.trapped_surface, s.trapped_subsurface, s.passed_below, s.excess):
        assert part >= 0.0
    assert s.trapped_surface <= room_a and s.trapped_subsurface <= room_s


# ---------------------------------------------------------------- layer rearrangement
def rearrange_by_increments(v_a, v_s, dz, l_a, l_s, p_g, alpha, beta_d, beta_b):
    """The rule rearrange_layers replaces, written out increment by increment (the loop the
    component ran before): N = ceil(|dz| / min(L_a, L_s)) equal increments."""
    r = lambda beta: beta / (1 - beta)  # noqa: E731  fine over gravel solids of a mixture
    n = max(int(np.ceil(abs(dz) / min(l_a, l_s))), 1)
    h = abs(dz) / n
    deposited = eroded = below = 0.0
    for _ in range(n if dz != 0 else 0):
        if dz > 0:
            beta_a = v_a / (v_a + l_a * (1 - p_g))
            v_transfer = (1 - p_g) * h * r(alpha * beta_a + (1 - alpha) * beta_d)  # Toro-Escobar et al.
            v_deposit = (1 - p_g) * h * r(beta_d)
            v_buried = v_s * h / l_s
            v_a, v_s = v_a + v_deposit - v_transfer, v_s - v_buried + v_transfer
            deposited += v_deposit
            below += v_buried
        else:
            v_eroded, v_up = v_a * h / l_a, v_s * h / l_s
            v_substrate = v_up if beta_b == "subsurface" else (1 - p_g) * h * r(beta_b)
            v_a, v_s = v_a - v_eroded + v_up, v_s - v_up + v_substrate
            eroded += v_eroded
            below -= v_substrate
    return v_a, v_s, deposited, eroded, below


fraction = st.floats(0.0, 0.6)
thickness = st.floats(0.005, 0.2)


@settings(max_examples=300, deadline=None)
@example(beta_a=0.03125, beta_s=0.0, l_a=0.0234375, l_s=0.125, p_g=0.5, alpha=0.0, beta_d=0.0, beta_b=0.75,
         layers=-4.4865266321756185e-18)  # a tiny change far from the fixed point (was a cancellation)
@given(beta_a=fraction, beta_s=fraction, l_a=thickness, l_s=thickness, p_g=st.floats(0.2, 0.6),
       alpha=st.floats(0.0, 1.0), beta_d=st.floats(0.0, 0.9),
       beta_b=st.one_of(st.floats(0.0, 0.9), st.just("subsurface")), layers=st.floats(-60.0, 60.0))
def test_rearrange_layers_agrees_with_the_increments_and_conserves_fines(beta_a, beta_s, l_a, l_s, p_g, alpha,
                                                                         beta_d, beta_b, layers):
    """dz up to 60 thicknesses of the thinner layer (<= 60 increments); tolerance: the
    increments' own round-off, ~N eps of the column's solids (derivation in the docstring)."""
    dz = layers * min(l_a, l_s)
    v_a = physics.fine_volume_from_fraction(beta_a, l_a, p_g)
    v_s = physics.fine_volume_from_fraction(beta_s, l_s, p_g)
    out = physics.rearrange_layers(v_a, v_s, dz, l_a, l_s, p_g, alpha, beta_d, beta_b)
    expected = rearrange_by_increments(v_a, v_s, dz, l_a, l_s, p_g, alpha, beta_d, beta_b)
    n = max(np.ceil(abs(dz) / min(l_a, l_s)), 1)
    scale = (l_a + l_s) * (1 - p_g) * (1 + beta_a / (1 - beta_a) + beta_s / (1 - beta_s) + beta_d / (1 - beta_d))
    got = (out.surface_volume, out.subsurface_volume, out.deposited_with_gravel, out.eroded, out.transferred_below)
    for name, value, reference in zip(("surface", "subsurface", "deposited", "eroded", "below"), got, expected):
        term_scale = scale + abs(reference)
        assert abs(value - reference) <= 64 * n * np.finfo(float).eps * term_scale, name
    # conservation: fines before + deposited = fines after + eroded + transferred below
    before, after = v_a + v_s + out.deposited_with_gravel, out.surface_volume + out.subsurface_volume
    assert abs(before - after - out.eroded - out.transferred_below) <= 8 * np.finfo(float).eps * (
        before + abs(out.transferred_below) + out.eroded)
    assert out.surface_volume >= 0.0 and out.subsurface_volume >= 0.0 and out.eroded >= 0.0


@settings(max_examples=200, deadline=None)
@given(beta_a=fraction, beta_s=fraction, alpha=st.floats(0.05, 0.95), beta_d=st.floats(0.0, 0.9),
       exact=st.integers(1, 6), n=st.integers(10, 400))
def test_rearrange_layers_remainder_within_the_derived_bound(beta_a, beta_s, alpha, beta_d, exact, n):
    """Past max_exact_increments the surface follows its linearisation about the fixed point
    u* = r(beta_d): the error of u = V_a / (L_a (1 - p_g)) is <= rho w_K^2 / (1 - (1 - alpha) beta_d),
    rho = (1 - alpha)(1 - beta_d), w_K the deviation u - u* after the exact increments."""
    l_a, l_s, p_g = 0.02, 0.05, 0.4
    dz = n * l_a
    g_a = l_a * (1 - p_g)
    v_a = physics.fine_volume_from_fraction(beta_a, l_a, p_g)
    v_s = physics.fine_volume_from_fraction(beta_s, l_s, p_g)
    out = physics.rearrange_layers(v_a, v_s, dz, l_a, l_s, p_g, alpha, beta_d, max_exact_increments=exact)
    w_k = rearrange_by_increments(v_a, v_s, exact * l_a, l_a, l_s, p_g, alpha, beta_d, 0.0)[0] / g_a \
        - beta_d / (1 - beta_d)
    bound = (1 - alpha) * (1 - beta_d) * w_k ** 2 / (1 - (1 - alpha) * beta_d)
    reference = rearrange_by_increments(v_a, v_s, dz, l_a, l_s, p_g, alpha, beta_d, 0.0)
    assert abs(out.surface_volume - reference[0]) / g_a <= bound + 1e-14
    # the subsurface receives what the surface passes on: an error of the same order
    assert abs(out.subsurface_volume - reference[1]) / g_a <= 2 * bound + 1e-14
    total = out.surface_volume + out.subsurface_volume + out.transferred_below
    assert total == pytest.approx(v_a + v_s + out.deposited_with_gravel, rel=1e-13)


def test_rearrange_layers_degradation_closed_form_by_hand():
    """One increment by hand (h = 0.004 m < L_a): V_a (1 - h/L_a) + V_s h/L_s, V_s (1 - h/L_s)."""
    out = physics.rearrange_layers(0.002, 0.003, -0.004, 0.02, 0.05, 0.4)
    assert out.surface_volume == pytest.approx(0.002 * 0.8 + 0.003 * 0.08, rel=1e-14)
    assert out.subsurface_volume == pytest.approx(0.003 * 0.92, rel=1e-14)
    assert out.eroded == pytest.approx(0.002 * 0.2, rel=1e-14)
    assert out.transferred_below == 0.0 and out.deposited_with_gravel == 0.0


@pytest.mark.parametrize("dz", [1e3, 1e20, -1e3, -1e20])
def test_rearrange_layers_huge_change_returns_at_once_at_the_fixed_point(dz):
    """issue 13 item 8: 1e20 m used to loop forever. Far beyond the layer thicknesses both
    layers take the composition of what keeps arriving: the deposit (aggradation) or the
    substrate (degradation)."""
    import time

    l_a, l_s, p_g, beta_d, beta_b = 0.02, 0.05, 0.4, 0.04, 0.07
    v_a = np.full(8, physics.fine_volume_from_fraction(0.2, l_a, p_g))
    v_s = np.full(8, physics.fine_volume_from_fraction(0.1, l_s, p_g))
    start = time.process_time()
    out = physics.rearrange_layers(v_a, v_s, dz, l_a, l_s, p_g, 0.3, beta_d, beta_b)
    assert time.process_time() - start < 0.5
    target = beta_d if dz > 0 else beta_b
    np.testing.assert_allclose(physics.fine_fraction_from_volume(out.surface_volume, l_a, p_g), target, rtol=1e-12)
    np.testing.assert_allclose(physics.fine_fraction_from_volume(out.subsurface_volume, l_s, p_g), target,
                               rtol=1e-12)
    moved = (1 - p_g) * abs(dz) * (beta_d / (1 - beta_d) if dz > 0 else beta_b / (1 - beta_b))
    np.testing.assert_allclose(out.deposited_with_gravel if dz > 0 else -out.transferred_below, moved, rtol=1e-12)
    residual = v_a + v_s + out.deposited_with_gravel - out.surface_volume - out.subsurface_volume - out.eroded \
        - out.transferred_below
    assert np.all(np.abs(residual) <= 1e-15 * (moved + v_a + v_s))


def test_power_difference_quotient_near_equal_and_huge_powers():
    q = physics._power_difference_quotient
    # sum_{j<3} x^(2-j) y^j = x^2 + x y + y^2
    assert q(0.5, 0.25, 0.25, 3.0) == pytest.approx(0.25 + 0.125 + 0.0625, rel=1e-15)
    assert q(0.5, 0.5, 0.0, 3.0) == pytest.approx(3 * 0.25, rel=1e-15)
    x, gap = 0.7, 1e-13  # nearly equal: no cancellation
    assert q(x, x - gap, gap, 40.0) == pytest.approx(40 * x ** 39, rel=1e-11)
    assert q(0.9, 0.0, 0.9, 5.0) == pytest.approx(0.9 ** 4, rel=1e-15)
    assert q(0.9, 0.3, 0.6, 1e22) == 0.0 and q(0.9, 0.3, 0.6, 0.0) == 0.0


def test_out_arrays_give_the_same_bits_and_impermeable_split_ignores_zeta_s():
    rng = np.random.default_rng(5)
    n = 500
    supply, tau_a, tau_s = rng.uniform(0, 1e-3, n), rng.uniform(0, 5, n), rng.uniform(0, 5, n)
    room_a, room_s = rng.uniform(-1e-4, 1e-3, n), rng.uniform(-1e-4, 1e-3, n)
    for base in ("open", "impermeable"):
        fresh = physics.two_layer_split(supply, tau_a, tau_s, room_a, room_s, base)
        into = physics.two_layer_split(supply, tau_a, tau_s, room_a, room_s, base,
                                       out=physics.LayerSplit(*(np.empty(n) for _ in range(4))), work=np.empty(n))
        for key in ("trapped_surface", "trapped_subsurface", "passed_below", "excess"):
            np.testing.assert_array_equal(getattr(into, key), getattr(fresh, key))
    # with an impermeable base what passes the surface stays in the subsurface until it is full
    blind = physics.two_layer_split(supply, tau_a, None, room_a, room_s, "impermeable")
    np.testing.assert_array_equal(blind.trapped_subsurface, fresh.trapped_subsurface)
    with pytest.raises(ValueError, match="open"):
        physics.two_layer_split(supply, tau_a, None, room_a, room_s, "open")
    beta = rng.uniform(0, 0.5, n)
    for func, args in ((physics.fine_volume_from_fraction, (beta, 0.04, 0.4)),
                       (physics.fine_capacity, (0.04, 0.4, beta)),
                       (physics.fine_fraction_from_volume, (beta * 1e-3, 0.04, 0.4)),
                       (physics.porosity_from_volume, (beta * 1e-3, 0.04, 0.4))):
        np.testing.assert_array_equal(func(*args, out=np.empty(n)), func(*args))


def test_surface_acceptance_hand_values():
    # A = 1 - x^kappa, x = beta / beta_sat clipped to [0, 1] (docs/design.md section 1)
    a = physics.surface_acceptance([0.0, 0.05, 0.1, 0.15, 0.05], [0.1, 0.1, 0.1, 0.1, 0.0], 4.0)
    np.testing.assert_allclose(a, [1.0, 1.0 - 0.5 ** 4, 0.0, 0.0, 0.0], rtol=1e-15)
    # kappa = inf: the hard cap (everything below saturation goes in)
    assert physics.surface_acceptance(0.099, 0.1, np.inf) == 1.0
    assert physics.surface_acceptance(0.1, 0.1, np.inf) == 0.0


def test_split_with_surface_acceptance_by_hand():
    # tau_a = ln 2: half the supply passes, half is stopped; A = 0.4 of the stopped half goes in
    split = physics.two_layer_split(1.0, np.log(2.0), None, 10.0, 10.0, acceptance=0.4)
    assert split.trapped_surface == pytest.approx(0.2)
    assert split.excess == pytest.approx(0.3)           # stopped, not taken in: on top
    assert split.trapped_subsurface == pytest.approx(0.5)
    # the room still caps what goes in, and a full subsurface fills the surface from below
    # regardless of A (those fines come from below)
    split = physics.two_layer_split(1.0, np.log(2.0), None, 0.35, 0.1, acceptance=0.4)
    assert split.trapped_surface == pytest.approx(0.35) and split.trapped_subsurface == pytest.approx(0.1)
    assert split.excess == pytest.approx(0.55)


@settings(max_examples=80, deadline=None)
@given(st.floats(0.0, 1.0), st.floats(0.0, 20.0), st.floats(0.0, 2.0), st.floats(0.0, 2.0), st.floats(0.0, 1.0))
def test_split_with_acceptance_conserves_mass(supply, tau, room_a, room_s, acceptance):
    split = physics.two_layer_split(supply, tau, None, room_a, room_s, acceptance=acceptance)
    total = split.trapped_surface + split.trapped_subsurface + split.passed_below + split.excess
    assert total == pytest.approx(supply, abs=1e-15)
    assert split.trapped_surface <= room_a + 1e-15 and split.trapped_subsurface <= room_s + 1e-15
    assert min(split.trapped_surface, split.trapped_subsurface, split.excess) >= -1e-15


def test_throat_ratio_and_free_sifting_weight_by_hand():
    """d85/D15 = (d/D)(sigma_f sigma_g)^z85, z85 = Phi^-1(0.85); the weight is linear in ln t from
    0 at t = 0.1 (free sifting) to 1 at the data's edge (docs/design.md section 2)."""
    from statistics import NormalDist

    assert physics.THROAT_Z85 == pytest.approx(NormalDist().inv_cdf(0.85), rel=1e-12)
    assert physics.throat_ratio(0.2) == pytest.approx(0.2, rel=1e-15)
    assert physics.throat_ratio(0.047, 1.5, 1.2) == pytest.approx(0.047 * 1.8 ** 1.0364333894937898, rel=1e-12)
    edge = 0.15
    w = physics.free_sifting_weight(np.array([0.05, 0.1, np.sqrt(0.1 * edge), edge, 0.3]), edge)
    np.testing.assert_allclose(w, [0.0, 0.0, 0.5, 1.0, 1.0], atol=1e-12)
    # an edge at or below the free-sifting ratio: a step at 0.1
    np.testing.assert_array_equal(physics.free_sifting_weight(np.array([0.09, 0.1, 0.11]), 0.08), [0.0, 0.0, 1.0])


def test_surface_passage_weight_and_no_entry_by_hand():
    """g = ln(e2 / t) / ln(e2 / e1) clipped to [0, 1]: 1 at and below the entry edge e1, 0 at and
    above the no-entry edge e2; zeta*_a -> zeta*_a / g, inf at g = 0 (docs/design.md section 2)."""
    e1, e2 = 0.35, 0.4
    t = np.array([0.2, 0.35, np.sqrt(e1 * e2), 0.375, 0.4, 0.5])
    g = physics.surface_passage_weight(t, e1, e2)
    np.testing.assert_allclose(g, [1.0, 1.0, 0.5, np.log(0.4 / 0.375) / np.log(0.4 / 0.35), 0.0, 0.0], atol=1e-12)
    assert np.all(physics.surface_passage_weight(t, 0.0, 0.0) == 1.0)          # off
    np.testing.assert_array_equal(physics.surface_passage_weight(t, e2, e2), [1, 1, 1, 1, 0, 0])
    out = {"zeta_surface": np.array([0.4, 0.4, 0.4, np.inf]), "zeta_subsurface": np.array([0.3, 0.3, 0.3, 0.3]),
           "beta_sat_surface": np.full(4, 0.2), "beta_sat_subsurface": np.full(4, 0.1)}
    physics.toward_no_entry(out, np.array([1.0, 0.5, 0.0, 0.5]))
    np.testing.assert_array_equal(out["zeta_surface"], [0.4, 0.8, np.inf, np.inf])
    np.testing.assert_array_equal(out["zeta_subsurface"], [0.3] * 4)             # the subsurface keeps its own
    # what a surface of n_a = 2 passes: exp(-zeta* n_a), halved in the exponent's scale at g = 0.5
    assert np.exp(-out["zeta_surface"][1] * 2) == pytest.approx(np.exp(-0.4 * 2) ** 2, rel=1e-15)


def test_toward_free_sifting_blends_to_no_trapping_and_full_saturation():
    """w = 0: zeta* = 0 and beta_sat = Eq. 3 at f_n = 1; w = 1: unchanged; between: linear."""
    out = {"zeta_surface": np.array([2.0, 2.0, 2.0]), "zeta_subsurface": np.array([0.4, 0.4, 0.4]),
           "beta_sat_surface": np.array([0.1, 0.1, 0.1]), "beta_sat_subsurface": np.array([0.02, 0.02, 0.02])}
    full = (1 - 0.4) * 0.41 / (1 - 0.4 * 0.41)
    physics.toward_free_sifting(out, np.array([0.0, 0.25, 1.0]), 0.41, 0.4)
    np.testing.assert_allclose(out["zeta_surface"], [0.0, 0.5, 2.0], rtol=1e-15)
    np.testing.assert_allclose(out["zeta_subsurface"], [0.0, 0.1, 0.4], rtol=1e-15)
    np.testing.assert_allclose(out["beta_sat_surface"], [full, 0.25 * 0.1 + 0.75 * full, 0.1], rtol=1e-14)
    np.testing.assert_allclose(out["beta_sat_subsurface"], [full, 0.25 * 0.02 + 0.75 * full, 0.02], rtol=1e-14)
