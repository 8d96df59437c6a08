"""Plant and mixer: eq. (1), (2), (5), the kinematics, RK4, desaturation, both backends."""

import math

import numpy as np
import pytest

from aerial_ftc.core.backend import ARRAY, SCALAR
from aerial_ftc.core.model import DecoupledPlant, Mixer, PlantConfig, PlantParams, QuadrotorPlant
from aerial_ftc.core.rotations import (
    body_from_world,
    body_rates,
    euler_from_quaternion,
    euler_rates,
    quaternion_from_euler,
    world_from_body,
    wrap_angle,
)

P = PlantParams.of(PlantConfig())
M, L, (IX, IY, IZ), G, C, LMAX = 1.121, 0.54, (0.010, 0.008, 0.015), 9.8, 0.016, 7.0
ZERO3, ZERO6 = [0.0] * 3, [0.0] * 6


def quad(dt=0.001):
    return QuadrotorPlant(P, dt, SCALAR)


def test_eq1_rows_by_hand():
    u0, u4, u5, u6 = Mixer(P).inputs([1.0, 2.0, 3.0, 4.0])
    assert u0 == pytest.approx(10.0)
    assert u4 == pytest.approx(L / IX * (4.0 - 2.0))
    assert u5 == pytest.approx(L / IY * (3.0 - 1.0))
    assert u6 == pytest.approx(C / IZ * (-1.0 + 2.0 - 3.0 + 4.0))


@pytest.mark.parametrize("u", [(11.0, 0.0, 0.0, 0.0), (12.3, 40.0, -25.0, 3.0),
                               (5.0, -80.0, 60.0, -9.0)])
def test_mixer_inverse_is_exact(u):
    mixer = Mixer(P)
    np.testing.assert_allclose(mixer.inputs(mixer.lifts(*u)), u, rtol=1e-13, atol=1e-12)
    lifts = [0.7, 3.1, 2.2, 5.9]
    np.testing.assert_allclose(mixer.lifts(*mixer.inputs(lifts)), lifts, rtol=1e-13)


def test_hover_lifts_are_mg_over_4_and_hold_the_vehicle():
    mixer = Mixer(P)
    lifts, saturated = mixer.allocate(M * G, 0.0, 0.0, 0.0)
    np.testing.assert_allclose(lifts, [M * G / 4] * 4, rtol=1e-15)
    assert not saturated
    plant = quad()
    x = plant.from_output([0.0, 0.0, 1.0] + [0.0] * 9)
    dx = plant.derivative(x, plant.held_inputs(lifts, ZERO3, ZERO6))
    np.testing.assert_allclose(dx, 0.0, atol=1e-14)


def test_zero_lift_is_free_fall_at_g():
    plant = quad()
    x = plant.from_output([0.0, 0.0, 10.0, 0.3, -0.2, 1.0] + [0.0] * 6)
    for _ in range(1000):
        x = plant.step(x, plant.held_inputs([0.0] * 4, ZERO3, ZERO6))
    y = plant.output(x)
    assert y[2] == pytest.approx(10.0 - 0.5 * G, abs=1e-10)
    assert y[8] == pytest.approx(-G, abs=1e-10)
    np.testing.assert_allclose(y[:2] + y[3:8], [0.0, 0.0, 0.3, -0.2, 1.0, 0.0, 0.0], atol=1e-12)


def test_gyroscopic_terms_hand_computed():
    # level attitude, so Euler rates = body rates: p' = (Iy - Iz)/Ix q r etc.
    p, q, r = 0.7, -1.3, 2.1
    plant = quad()
    lifts = [M * G / 4] * 4
    x = plant.from_output([0.0] * 9 + [p, q, r])
    dx = plant.derivative(x, plant.held_inputs(lifts, ZERO3, ZERO6))
    np.testing.assert_allclose(dx[9:12], [(IY - IZ) / IX * q * r, (IZ - IX) / IY * p * r,
                                          (IX - IY) / IZ * p * q], rtol=1e-14)
    # the decoupled plant of eq. (5): the same terms, in Euler-angle rates, at any attitude
    dec = DecoupledPlant(P, 0.001, SCALAR)
    y = [0.0, 0.0, 0.0, 0.4, -0.3, 1.0, 0.0, 0.0, 0.0, p, q, r]
    dy = dec.derivative(y, dec.held_inputs([0.0, 0.0, M * G, 0.0, 0.0, 0.0], ZERO3, ZERO6))
    np.testing.assert_allclose(dy[9:12], [(IY - IZ) / IX * q * r, (IZ - IX) / IY * p * r,
                                          (IX - IY) / IZ * p * q], rtol=1e-14)


def test_euler_body_rate_round_trip():
    rng = np.random.default_rng(3)
    for _ in range(200):
        phi, theta = rng.uniform(-1.2, 1.2), rng.uniform(-1.3, 1.3)
        rates = rng.normal(size=3)
        back = euler_rates(SCALAR, phi, theta, *body_rates(SCALAR, phi, theta, *rates))
        np.testing.assert_allclose(back, rates, rtol=1e-12, atol=1e-12)
    # by hand: pure yaw rate seen from a pitched body
    p, q, r = body_rates(SCALAR, 0.0, 0.5, 0.0, 0.0, 1.0)
    np.testing.assert_allclose([p, q, r], [-math.sin(0.5), 0.0, math.cos(0.5)], atol=1e-15)


@pytest.mark.parametrize("rho", [0.15, 0.5, 0.9])
def test_fault_scales_the_angular_acceleration_by_one_minus_rho(rho):
    plant = quad()
    x = plant.from_output([0.0] * 12)
    lifts = [2.0, 2.5, 3.5, 3.0]        # roll, pitch and yaw torque at once
    healthy = plant.derivative(x, plant.held_inputs(lifts, ZERO3, ZERO6))
    for ch in range(3):
        faulty_rho = [0.0] * 3
        faulty_rho[ch] = rho
        faulty = plant.derivative(x, plant.held_inputs(lifts, faulty_rho, ZERO6))
        assert faulty[9 + ch] == (1.0 - rho) * healthy[9 + ch]
        others = [i for i in range(12) if i != 9 + ch]
        np.testing.assert_array_equal(np.array(faulty)[others], np.array(healthy)[others])


def test_rotor_fault_gain_and_stuck():
    plant = quad()
    lifts = [3.0, 3.0, 3.0, 3.0]
    out = plant.applied_lifts(lifts, [1.0, 0.5, 1.0, 1.0],
                              [float("nan"), float("nan"), 1.2, float("nan")])
    assert out == [3.0, 1.5, 1.2, 3.0]
    assert plant.applied_lifts([9.0, -1.0, 3.0, 3.0]) == [LMAX, 0.0, 3.0, 3.0]   # rotors saturate


def test_rk4_is_fourth_order():
    """Halving the step cuts the error about 16x (against a much finer RK4 solution)."""
    lifts = [2.6, 3.1, 2.9, 2.4]
    y0 = [0.1, -0.2, 1.0, 0.3, -0.4, 0.5, 0.2, 0.1, -0.3, 1.5, -1.0, 0.8]

    def solve(h, t_end=0.5):
        plant = quad(h)
        x = plant.from_output(y0)
        held = plant.held_inputs(lifts, [0.1, 0.0, 0.2], ZERO6)
        for _ in range(int(round(t_end / h))):
            x = plant.step(x, held)
        return np.array(x)

    exact = solve(1e-4)
    errors = [np.abs(solve(h) - exact).max() for h in (0.02, 0.01, 0.005)]
    ratios = [errors[0] / errors[1], errors[1] / errors[2]]
    assert all(13.0 < r < 19.0 for r in ratios), (errors, ratios)


def test_desaturation_keeps_roll_pitch_when_thrust_is_cut():
    mixer = Mixer(P)
    u4, u5 = 300.0, -150.0
    for thrust in (0.0, 2.0):       # thrust cut below what the torques need
        lifts, saturated = mixer.allocate(thrust, u4, u5, 0.0)
        assert saturated
        assert min(lifts) == pytest.approx(0.0, abs=1e-12)
        assert max(lifts) <= LMAX + 1e-12
        _, a4, a5, _ = mixer.inputs(lifts)
        assert a4 == pytest.approx(u4, rel=1e-12) and a5 == pytest.approx(u5, rel=1e-12)


def test_the_allocation_tells_a_torque_given_up_from_a_thrust_given_up():
    """What the attitude loop's estimates freeze on (torque) is told apart from what only the
    position loop's do (thrust): a lost rotor's partner pinned at lift_max cuts the thrust, not
    the torque the attitude loop asked for."""
    for keep_thrust in (False, True):
        mixer = Mixer(P, keep_thrust=keep_thrust)
        lifts, torque, thrust = mixer.allocation(4 * LMAX, 0.0, 100.0, 0.0)   # thrust only
        assert thrust and not torque
        assert mixer.inputs(lifts)[2] == pytest.approx(100.0)
        _, torque, thrust = mixer.allocation(M * G, 2000.0, 0.0, 0.0)         # roll beyond
        assert torque
        _, torque, thrust = mixer.allocation(M * G, 0.0, 0.0, 0.0)            # hover
        assert not torque and not thrust
        # roll that fits only above the commanded thrust: airmode raises it, keep-thrust
        # shrinks the roll; either way the torques did not fit the command
        lifts, torque, thrust = mixer.allocation(1.0, 300.0, 0.0, 0.0)
        assert torque and thrust == (not keep_thrust)
        assert (mixer.inputs(lifts)[0] > 1.0) == (not keep_thrust)
        for command in ((4 * LMAX, 0.0, 100.0, 0.0), (M * G, 2000.0, 0.0, 0.0),
                        (6.0, 300.0, 0.0, 5.0)):
            lifts, torque, thrust = mixer.allocation(*command)
            assert mixer.allocate(*command) == (lifts, torque | thrust)


def test_desaturation_order_thrust_then_yaw_then_roll_pitch():
    mixer = Mixer(P)
    # full thrust with a roll command: thrust is given up, roll kept
    lifts, sat = mixer.allocate(4 * LMAX, 200.0, 0.0, 0.0)
    assert sat and max(lifts) == pytest.approx(LMAX)
    assert mixer.inputs(lifts)[1] == pytest.approx(200.0)
    # roll plus yaw that fit only if thrust moves: roll and yaw kept, thrust given up
    lifts, sat = mixer.allocate(6.0, 300.0, 0.0, 5.0)
    u0, a4, _, a6 = mixer.inputs(lifts)
    assert sat and a4 == pytest.approx(300.0) and a6 == pytest.approx(5.0) and u0 > 6.0
    # a yaw demand too large for what roll leaves: roll kept, yaw cut
    lifts, sat = mixer.allocate(M * G, 300.0, 0.0, 40.0)
    u0, a4, _, a6 = mixer.inputs(lifts)
    assert sat and a4 == pytest.approx(300.0) and 0.0 < a6 < 40.0
    assert min(lifts) >= -1e-12 and max(lifts) <= LMAX + 1e-12
    # roll/pitch beyond the range: scaled together, axis kept
    lifts, sat = mixer.allocate(M * G, 2000.0, 1000.0, 0.0)
    _, a4, a5, _ = mixer.inputs(lifts)
    assert sat and a4 / a5 == pytest.approx(2.0) and a4 < 2000.0
    # feasible commands are left alone
    u = (M * G, 50.0, -40.0, 2.0)
    lifts, sat = mixer.allocate(*u)
    assert not sat
    np.testing.assert_allclose(mixer.inputs(lifts), u, rtol=1e-12)


def test_desaturated_lifts_always_in_range():
    rng = np.random.default_rng(7)
    params = PlantParams.batch([PlantConfig()] * 2000)
    mixer = Mixer(params, ARRAY)
    u = (rng.normal(size=(4, 2000)) * np.array([[10.0], [400.0], [400.0], [30.0]])
         + np.array([[11.0], [0], [0], [0]]))
    lifts, sat = mixer.allocate(*u)
    lifts = np.array(lifts)
    assert lifts.min() >= -1e-12 and lifts.max() <= LMAX + 1e-12
    exact = np.array(mixer.lifts(*u))
    inside = (exact.min(axis=0) >= 0) & (exact.max(axis=0) <= LMAX)
    np.testing.assert_array_equal(sat, ~inside)
    np.testing.assert_allclose(lifts[:, inside], exact[:, inside], rtol=1e-13)


def test_scalar_and_array_backends_agree_bit_for_bit():
    rng = np.random.default_rng(11)
    y0 = rng.normal(scale=0.3, size=(12, 5))
    lifts = rng.uniform(1.0, 5.0, size=(4, 5))
    batch = QuadrotorPlant(PlantParams.batch([PlantConfig()] * 5), 0.001, ARRAY)
    xb = batch.from_output(y0)
    for _ in range(50):
        xb = batch.step(xb, batch.held_inputs(lifts, np.full((3, 5), 0.1), np.zeros((6, 5))))
    for j in range(5):
        plant = quad()
        x = plant.from_output(y0[:, j])
        for _ in range(50):
            x = plant.step(x, plant.held_inputs(lifts[:, j].tolist(), [0.1] * 3, ZERO6))
        np.testing.assert_array_equal(np.array(x), xb[:, j])


def test_clip_gives_the_same_bits_on_both_backends_at_its_edges():
    """x equal to a bound is kept (the sign of a zero too), NaN passes through, and crossed
    bounds give the upper one: where a batch clips, a run alone gets the same bits."""
    values = [-0.0, 0.0, math.nan, math.inf, -math.inf, -1.5, 0.3, 1.0, -1.0]
    for lo, hi in ((0.0, 1.0), (-1.0, 1.0), (-0.0, 0.0), (0.0, -0.0), (1.0, 0.0)):
        alone = np.array([SCALAR.clip(v, lo, hi) for v in values])
        batch = ARRAY.clip(np.array(values), lo, hi)
        np.testing.assert_array_equal(batch, alone)
        np.testing.assert_array_equal(np.signbit(batch), np.signbit(alone))


def _bits(values):
    return np.asarray(values, dtype=float).view(np.int64)


NAN = math.nan
#: arguments at the edges: NaN of either sign, infinities, signed zeros, subnormals, overflow
EDGES = {"exp": [[NAN, -NAN, math.inf, -math.inf, 0.0, -0.0, 710.0, -746.0, 5e-324]],
         "power": [[NAN, -NAN, math.inf, -math.inf, 0.0, -0.0, -1.5, -2.0, 1.0, 5e-324, 1e308,
                    0.3, 7.0],
                   [NAN, 3.0, -3.0, 0.7, -0.4, 2.0, 0.5, 0.0, -1.0, math.inf, -math.inf]],
         "arctan2": [[NAN, -NAN, math.inf, -math.inf, 0.0, -0.0, 1.0, -1.0]] * 2,
         "arcsin": [[NAN, -NAN, 1.5, -1.5, 1.0, -1.0, 0.0, -0.0, math.inf]],
         "sin": [[NAN, -NAN, 0.0, -0.0, 1e300, 5e-324]],
         "cos": [[NAN, -NAN, 0.0, -0.0, 1e300, 5e-324]],
         "tanh": [[NAN, -NAN, math.inf, -math.inf, 0.0, -0.0, 50.0]]}


def _every_pair(columns):
    """Every combination of the columns' values, as one array per argument."""
    grids = np.meshgrid(*[np.array(c) for c in columns], indexing="ij")
    return tuple(g.ravel() for g in grids)


def test_the_scalar_transcendental_functions_give_the_batchs_bits():
    """Whichever the backend chose here (math's, where it gives numpy's bits; else numpy's),
    a run alone computes exp, pow, atan2, asin, sin, cos and tanh to the batch's bits (every bit:
    signed zeros and the sign of a NaN too), on arguments other than the import's sample and at
    the edges; where math raises, numpy's nan or inf comes back. A power's exponent per run
    (a batch whose runs differ in it) or shared (numpy's square, sqrt and reciprocal for 2, 0.5
    and -1, whose bits differ from pow's on some arguments)."""
    rng = np.random.default_rng(5)
    n = 4000
    x, y = np.exp(rng.uniform(-15.0, 6.0, n)), rng.uniform(-1.5, 2.5, n)
    a, b, u = rng.normal(size=n), rng.normal(size=n), rng.uniform(-1.0, 1.0, n)
    cases = {"exp": (rng.uniform(-80.0, 8.0, n),), "power": (x, y), "arctan2": (a, b),
             "arcsin": (u,), "sin": (10.0 * a,), "cos": (10.0 * a,), "tanh": (3.0 * a,)}
    with np.errstate(all="ignore"):
        for name, args in cases.items():
            for sample in (args, _every_pair(EDGES[name])):
                batch = getattr(ARRAY, name)(*sample)
                alone = [getattr(SCALAR, name)(*v) for v in zip(*(s.tolist() for s in sample))]
                assert all(type(v) is float for v in alone), name
                mismatch = np.flatnonzero(_bits(alone) != _bits(batch))
                assert mismatch.size == 0, (name, [tuple(s[i] for s in sample) for i in mismatch])
        # an exponent shared by the batch takes numpy's fast paths (2, 0.5, -1): so does one alone
        bases = np.concatenate([np.array(EDGES["power"][0]), x[:200], -x[:50]])
        for e in (2.0, 0.5, -1.0, 0.7, -0.4, 3.0, 1.0, 0.0, NAN, math.inf, -math.inf):
            alone = [SCALAR.power(v, e) for v in bases.tolist()]
            mismatch = np.flatnonzero(_bits(alone) != _bits(ARRAY.power(bases, e)))
            assert mismatch.size == 0, (e, bases[mismatch])
        assert math.isnan(SCALAR.power(-1.5, 0.7)) and math.isnan(SCALAR.arcsin(1.5))
        assert SCALAR.power(0.0, -0.4) == math.inf and SCALAR.exp(1000.0) == math.inf


def test_where_math_disagrees_the_scalar_backend_takes_numpys_function(monkeypatch):
    """The branch a machine with AVX-512 takes: numpy's function on a float, as a float."""
    from aerial_ftc.core import backend
    monkeypatch.setitem(backend.MATH_AGREES, "exp", False)
    chosen = backend._chosen("exp", np.exp, lambda v: 0.0)
    args = np.random.default_rng(7).uniform(-30.0, 5.0, 500)
    alone = [chosen(v) for v in args.tolist()]
    assert all(type(v) is float for v in alone)
    np.testing.assert_array_equal(_bits(alone), _bits(np.exp(args)))
    monkeypatch.setitem(backend.MATH_AGREES, "exp", True)
    assert backend._chosen("exp", np.exp, math.exp) is math.exp


def test_the_agreement_check_sees_a_function_one_bit_off():
    from aerial_ftc.core.backend import _math_agrees
    args = np.random.default_rng(6).uniform(-5.0, 5.0, 256)
    assert _math_agrees(np.exp, math.exp, args) == bool(np.array_equal(
        _bits([math.exp(v) for v in args.tolist()]), _bits(np.exp(args))))
    assert not _math_agrees(np.exp, lambda v: math.nextafter(math.exp(v), math.inf), args)
    assert not _math_agrees(np.exp, lambda v: math.exp(v) if v < 4.9 else 0.0, args)
    # bits, not values: a zero of the other sign is another answer
    assert not _math_agrees(np.negative, lambda v: 0.0 if v == 0.0 else -v, np.zeros(4))


def test_wrap_angle():
    np.testing.assert_allclose(wrap_angle(np.array([0.0, 3.5, -3.5, 2 * np.pi])),
                               [0.0, 3.5 - 2 * np.pi, -3.5 + 2 * np.pi, 0.0], atol=1e-15)


def test_quaternion_and_frames_round_trip():
    rng = np.random.default_rng(5)
    for _ in range(200):
        phi, theta, psi = rng.uniform(-3.0, 3.0), rng.uniform(-1.4, 1.4), rng.uniform(-3.1, 3.1)
        q = quaternion_from_euler(phi, theta, psi)
        assert sum(v * v for v in q) == pytest.approx(1.0)
        np.testing.assert_allclose(euler_from_quaternion(*q), [phi, theta, psi], atol=1e-9)
        state = [1.0, 2.0, 3.0, phi, theta, psi, *rng.normal(size=6)]
        v_body, rates = body_from_world(state)
        np.testing.assert_allclose(world_from_body(state[:3], q, v_body, rates), state, atol=1e-9)
    # by hand: yawed 90 deg, a world +x velocity is a body -y velocity (FLU)
    v_body, _ = body_from_world([0, 0, 0, 0, 0, math.pi / 2, 1.0, 0, 0, 0, 0, 0])
    np.testing.assert_allclose(v_body, [0.0, -1.0, 0.0], atol=1e-15)
