"""Tests of the exogenous inputs: fault, arm, disturbance and noise profiles (core.faults, core.arm,
core.disturbance, core.noise, bundled by core.exogenous)."""

import math
import pathlib
import re
import subprocess
import sys

import numpy as np
import pytest

from aerial_ftc.core.arm import SwingingLink
from aerial_ftc.core.config import ConfigError
from aerial_ftc.core.exogenous import Exogenous
from aerial_ftc.core.faults import Intermittent
from aerial_ftc.core.streams import rng_for

MASS, INERTIA, GRAVITY, LIFT_MAX = 1.121, (0.010, 0.008, 0.015), 9.8, 15.0
EQ32 = {"channel": "roll", "profile": "step", "schedule": [[0, 0], [5, 0.5], [10, 0.2], [15, 0.5]]}
EQ33 = {"channel": "yaw", "profile": "offset_cosine", "start": 5, "offset": 0.4,
        "amplitude": 0.15, "frequency_hz": 0.15}
EPS = 1e-9
DOCS = pathlib.Path(__file__).resolve().parents[1] / "docs" / "profiles.md"


def build(faults=None, arm=None, disturbance=None, noise=None, *, seed=7, duration=30.0,
          path=""):
    return Exogenous.from_config(faults, arm, disturbance, noise, seed=seed, duration=duration,
                                 mass=MASS, inertia=INERTIA, gravity=GRAVITY,
                                 lift_max=LIFT_MAX, path=path)


def rho(faults, t, **kwargs):
    return build(faults, **kwargs).block(np.asarray(t, dtype=float))["rho"]


def link(**kwargs):
    return SwingingLink(MASS, INERTIA, GRAVITY, **kwargs)


def derivative(f, t, h=1e-5):
    return (f(t + h) - f(t - h)) / (2 * h)


# ------------------------------------------------------------------------- fault profiles

def test_eq32_step_profile_matches_paper():
    t = np.array([0, 1, 5 - EPS, 5, 5 + EPS, 7, 10 - EPS, 10, 12, 15 - EPS, 15, 20, 29.9])
    expected = np.select([t < 5, t < 10, t < 15], [0.0, 0.5, 0.2], 0.5)  # eq. (32)
    out = rho([EQ32], t)
    np.testing.assert_array_equal(out[:, 0], expected)
    np.testing.assert_array_equal(out[:, 1:], 0.0)


def test_eq33_offset_cosine_matches_paper():
    t = np.array([0, 4, 5 - EPS, 5, 5 + EPS, 6.3, 8, 11.1, 20, 29.9])
    expected = np.where(t >= 5, 0.4 + 0.15 * np.cos(0.3 * np.pi * t), 0.0)  # eq. (33)
    out = rho([EQ33], t)
    np.testing.assert_allclose(out[:, 2], expected, rtol=0, atol=1e-15)
    assert out[3, 2] == pytest.approx(0.4)  # cos(1.5π) = 0 at the onset
    np.testing.assert_array_equal(out[:, :2], 0.0)


def test_step_equal_times_last_pair_wins_and_events_only_on_change():
    ex = build([{"channel": "pitch", "profile": "step",
                 "schedule": [[0, 0], [2, 0.3], [2, 0.6], [4, 0.6], [6, 0]]}])
    np.testing.assert_array_equal(ex.block(np.array([1.9, 2.0, 3.0, 5.0, 6.0]))["rho"][:, 1],
                                  [0, 0.6, 0.6, 0.6, 0])
    assert ex.events() == [(2.0, "pitch ρ=0.60"), (6.0, "pitch ρ=0.00")]
    assert ex.windows() == [(2.0, 6.0, "fault", "pitch step")]


def test_ramp_values_at_hand_computed_times():
    fault = {"channel": "pitch", "profile": "ramp", "start": 2, "stop": 6, "from": 0.1, "to": 0.5}
    out = rho([fault], [0.0, 2 - EPS, 2.0, 3.0, 4.0, 6.0, 9.0])[:, 1]
    np.testing.assert_allclose(out, [0, 0, 0.1, 0.2, 0.3, 0.5, 0.5], atol=1e-8)


def test_several_items_on_a_channel_combine_multiplicatively():
    faults = [{"channel": "roll", "profile": "step", "schedule": [[1, 0.5]]},
              {"channel": "roll", "profile": "ramp", "start": 0, "stop": 2, "to": 0.4},
              {"channel": "rotor_2", "profile": "step", "schedule": [[0, 0.25]]},
              {"channel": "rotor_2", "profile": "step", "schedule": [[0, 0.5]]}]
    out = build(faults).block(np.array([0.5, 1.0, 3.0]))
    # roll: ρ = 1 − (1 − 0.5)(1 − ramp)
    np.testing.assert_allclose(out["rho"][:, 0], [0.1, 1 - 0.5 * 0.8, 1 - 0.5 * 0.6])
    np.testing.assert_allclose(out["rotor_gain"], [[1, 0.375, 1, 1]] * 3)
    assert np.isnan(out["rotor_stuck"]).all()


def test_stuck_rotor_delivers_its_lift_from_onset():
    ex = build([{"channel": "rotor_3", "profile": "stuck", "start": 4, "lift": 1.0}])
    out = ex.block(np.array([3.99, 4.0, 10.0]))
    assert ex.has_rotor_faults
    assert np.isnan(out["rotor_stuck"][0]).all()
    np.testing.assert_array_equal(out["rotor_stuck"][1:, 2], 1.0)
    assert np.isnan(out["rotor_stuck"][1:, [0, 1, 3]]).all()
    np.testing.assert_array_equal(out["rotor_gain"], 1.0)
    assert ex.events() == [(4.0, "rotor_3 stuck 1.0 N")]
    assert ex.windows() == [(4.0, 30.0, "fault", "rotor_3 stuck")]
    assert not build([EQ32]).has_rotor_faults


def intermittent(seed, noise=None, **extra):
    item = {"channel": "roll", "profile": "intermittent", "start": 2, "value": 0.3,
            "mean_on": 0.5, "mean_off": 1.5, **extra}
    return build([EQ33, item], noise=noise, seed=seed, duration=extra.get("stop", 30.0))


def test_intermittent_is_reproducible_per_seed_and_uses_its_stream():
    t = np.linspace(0, 30, 3001)
    a, b, c = (intermittent(s).block(t)["rho"][:, 0] for s in (7, 7, 8))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert set(np.unique(a)) == {0.0, 0.3}
    np.testing.assert_array_equal(a[t < 2], 0.0)
    assert a[t == 2][0] == 0.3  # on at start
    # faults[1] draws from stream 1 + 1 of the scenario seed
    direct = Intermittent(2, 0.3, 0.5, 1.5, stop=None, horizon=30.0, rng=rng_for(7, 2))
    np.testing.assert_array_equal(direct(t), a)
    # the noise (stream 0) does not disturb it
    noisy = intermittent(7, noise={"type": "uniform", "bound": 0.015})
    np.testing.assert_array_equal(noisy.block(t)["rho"][:, 0], a)
    assert (2.0, "roll ρ=0.30 intermittent") in intermittent(7).events()


def test_intermittent_on_fraction_and_stop():
    t = np.linspace(0, 20000, 2_000_001)
    on = intermittent(3, stop=20000.0).block(t)["rho"][:, 0] > 0
    assert on[t >= 2].mean() == pytest.approx(0.5 / (0.5 + 1.5), abs=0.02)
    stopped = intermittent(3, stop=10.0)
    assert not stopped.block(np.linspace(10, 30, 201))["rho"][:, 0].any()
    assert (2.0, 10.0, "fault", "roll intermittent") in stopped.windows()


# ------------------------------------------------------------------------ external disturbance

def test_gust_sinusoid_and_constant_at_hand_computed_times():
    items = [{"type": "gust", "linear": [2, 0, 0], "angular": [0, 0, 1], "start": 1,
              "duration": 2},
             {"type": "sinusoid", "linear": [0, 1, 0], "frequency_hz": 0.5,
              "phase": math.pi / 2, "start": 1, "stop": 5},
             {"type": "constant", "angular": [0.1, 0, 0], "start": 2, "stop": 4}]
    ex = build(disturbance=items)
    d = ex.block(np.array([0.9, 1.0, 1.5, 2.0, 3.0, 4.0, 5.0]))["external"]
    np.testing.assert_allclose(d[:, 0], [0, 0, 1.0, 2.0, 0, 0, 0], atol=1e-12)  # gust x
    np.testing.assert_allclose(d[:, 5], [0, 0, 0.5, 1.0, 0, 0, 0], atol=1e-12)  # gust yaw
    np.testing.assert_allclose(d[:, 1], [0, 1, 0, -1, 1, -1, 0], atol=1e-12)  # sin(π(t−1)+π/2)
    np.testing.assert_allclose(d[:, 3], [0, 0, 0, 0.1, 0.1, 0, 0])  # constant on [2, 4)
    np.testing.assert_array_equal(d[:, [2, 4]], 0.0)
    assert ex.events() == [(1.0, "gust disturbance"), (1.0, "sinusoid disturbance"),
                                        (2.0, "constant disturbance")]
    assert ex.windows() == [(1.0, 3.0, "disturbance", "gust disturbance"),
                            (1.0, 5.0, "disturbance", "sinusoid disturbance"),
                            (2.0, 4.0, "disturbance", "constant disturbance")]


# ----------------------------------------------------------------------- chunked evaluation

def test_chunked_block_equals_one_call():
    faults = [EQ32, EQ33,
              {"channel": "pitch", "profile": "intermittent", "start": 3, "value": 0.2,
               "mean_on": 0.3, "mean_off": 0.6},
              {"channel": "rotor_1", "profile": "ramp", "start": 8, "stop": 12, "to": 0.3},
              {"channel": "rotor_4", "profile": "stuck", "start": 25, "lift": 2.0}]
    ex = build(faults, {"model": "swinging_link"},
               [{"type": "gust", "linear": [0.5, 0, 0], "start": 6, "duration": 1.5},
                {"type": "sinusoid", "angular": [0, 0.2, 0], "frequency_hz": 2, "start": 18}])
    t = np.arange(0, 30, 0.001)
    whole = ex.block(t)
    parts = [ex.block(chunk) for chunk in np.array_split(t, [1, 977, 5000, 17001, 20500])]
    for key, value in whole.items():
        np.testing.assert_array_equal(np.concatenate([p[key] for p in parts]), value, key)
    assert whole["rho"].shape == (len(t), 3) and whole["arm"].shape == (len(t), 6)
    assert whole["arm_angle"].shape == (len(t),)
    assert np.abs(whole["arm"]).max() > 0 and np.abs(whole["external"]).max() > 0


# ------------------------------------------------------------------------------------ noise

@pytest.mark.parametrize("config", [{"type": "uniform", "bound": 0.015},
                                    {"type": "uniform", "bound": [0.01] * 6 + [0.02] * 6},
                                    {"type": "gaussian", "std": 0.01},
                                    {"type": "gaussian", "std": 0.01, "clip": 0.015}])
def test_noise_is_chunk_invariant_and_seeded(config):
    whole = build(noise=config).noise.stream().sample(5000)
    noise = build(noise=config).noise.stream()
    np.testing.assert_array_equal(np.vstack([noise.sample(n) for n in (1, 999, 0, 4000)]), whole)
    assert not np.array_equal(build(noise=config, seed=8).noise.stream().sample(5000), whole)
    assert whole.shape == (5000, 12)


def test_uniform_noise_bounds():
    bound = np.array([0.01] * 6 + [0.02] * 6)
    n = build(noise={"type": "uniform", "bound": bound.tolist()}).noise.stream().sample(20000)
    assert (np.abs(n) <= bound).all()
    np.testing.assert_allclose(np.abs(n).max(axis=0), bound, rtol=1e-2)
    np.testing.assert_allclose(n.std(axis=0), bound / math.sqrt(3), rtol=0.03)
    scalar = build(noise={"type": "uniform", "bound": 0.015}).noise.stream().sample(20000)
    assert np.abs(scalar).max() < 0.015  # the paper's |n| < 0.015


def test_gaussian_noise_std_and_clip():
    free = build(noise={"type": "gaussian", "std": 0.01}).noise.stream().sample(50000)
    np.testing.assert_allclose(free.std(axis=0), 0.01, rtol=0.03)
    clipped = build(noise={"type": "gaussian", "std": 0.01,
                           "clip": 0.015}).noise.stream().sample(50000)
    assert np.abs(clipped).max() == 0.015
    np.testing.assert_array_equal(clipped, np.clip(free, -0.015, 0.015))


@pytest.mark.parametrize("config", [None, {"type": "none"}])
def test_no_noise(config):
    noise = build(noise=config).noise
    assert not noise.enabled
    np.testing.assert_array_equal(noise.stream().sample(3), np.zeros((3, 12)))


# -------------------------------------------------------------------------------------- arm

def test_arm_angle_continuous_at_both_ends():
    arm = link()
    for t0 in (17.0, 21.0):
        q, q_dot, _ = arm.angle_rates(np.array([t0 - 1e-7, t0, t0 + 1e-7]))
        np.testing.assert_allclose(q, 0.0, atol=1e-12)
        np.testing.assert_allclose(q_dot, 0.0, atol=1e-5)
    q = arm.angle(np.array([16.0, 17.5, 19.0, 20.5, 22.0]))
    np.testing.assert_allclose(q, [0, math.radians(30), 0, math.radians(30), 0], atol=1e-12)
    np.testing.assert_array_equal(arm.evaluate(np.array([16.9, 21.1])), 0.0)


def test_arm_rates_and_kinematics_match_finite_differences():
    arm = link(azimuth_deg=30.0)
    t = np.linspace(17.05, 20.95, 40)
    q, q_dot, q_ddot = arm.angle_rates(t)
    np.testing.assert_allclose(q_dot, derivative(arm.angle, t), atol=1e-6)
    np.testing.assert_allclose(q_ddot, derivative(lambda s: arm.angle_rates(s)[1], t), atol=1e-5)
    r_c, v_c, a_c = arm.kinematics(t)
    np.testing.assert_allclose(v_c, derivative(lambda s: arm.kinematics(s)[0], t), atol=1e-8)
    np.testing.assert_allclose(a_c, derivative(lambda s: arm.kinematics(s)[1], t), atol=1e-7)
    # the link turns about â with rate q̇: ṙ_c = q̇·â × (r_c − joint)
    joint = np.array([0.0, 0.0, -0.08])
    np.testing.assert_allclose(v_c, np.cross(q_dot[:, None] * arm.axis, r_c - joint), atol=1e-15)


def test_arm_swings_towards_its_azimuth():
    r_c = link(azimuth_deg=30.0).kinematics(np.array([17.5]))[0][0]
    assert r_c[0] > 0 and r_c[1] > 0
    assert math.degrees(math.atan2(r_c[1], r_c[0])) == pytest.approx(30.0)


def test_arm_disturbance_from_momentum_balance():
    """τ = r_c × m_a·g_vec − dH/dt, H = m_a·r_c × ṙ_c + I_c·q̇·â; linear = −m_a·r̈_c/m."""
    arm = link(azimuth_deg=-60.0)
    t = np.linspace(17.05, 20.95, 40)

    def momentum(s):
        r_c, v_c, _ = arm.kinematics(s)
        spin = arm.link_inertia * arm.angle_rates(s)[1][:, None] * arm.axis
        return arm.mass * np.cross(r_c, v_c) + spin

    r_c, _, a_c = arm.kinematics(t)
    weight = np.array([0.0, 0.0, -arm.mass * GRAVITY])
    torque = np.cross(r_c, weight) - derivative(momentum, t)
    out = arm.evaluate(t)
    np.testing.assert_allclose(out[:, 3:] * INERTIA, torque, atol=1e-9)
    np.testing.assert_allclose(out[:, :3], -arm.mass * a_c / MASS, atol=1e-15)


def test_arm_torque_signs_from_gravity_in_flu():
    """Held towards +x the link pitches the nose down (+pitch); towards +y, left down (−roll)."""
    t = np.array([17.5])  # q = 30°, q̇ = 0
    for azimuth, axis, sign in ((0.0, 4, +1), (90.0, 3, -1)):
        gravity_part = link(azimuth_deg=azimuth).evaluate(t) - \
            SwingingLink(MASS, INERTIA, 0.0, azimuth_deg=azimuth).evaluate(t)
        expected = 0.08 * GRAVITY * 0.08 * math.sin(math.radians(30)) / INERTIA[axis - 3]
        assert gravity_part[0, axis] == pytest.approx(sign * expected)
        others = [k for k in (3, 4, 5) if k != axis]
        np.testing.assert_allclose(gravity_part[0, others], 0.0, atol=1e-12)


# Peaks of |value| over [17, 21] s for the default arm, m = 1.121, I = (0.010, 0.008, 0.015),
# g = 9.8, as written in docs/profiles.md.
ARM_PEAKS = {"x": 0.04172, "y": 0.04172, "z": 0.02950, "roll": 1.395, "pitch": 1.743,
             "yaw": 0.0}


def test_arm_peaks_match_docs():
    out = link().evaluate(np.linspace(17, 21, 400001))
    peaks = np.abs(out).max(axis=0)
    for k, (channel, documented) in enumerate(ARM_PEAKS.items()):
        assert peaks[k] == pytest.approx(documented, rel=1e-3, abs=1e-12), channel
        row = re.search(rf"^\| {channel} \| ([0-9.]+) \|", DOCS.read_text(), re.MULTILINE)
        assert row and float(row.group(1)) == documented, channel


def test_arm_from_config_events_and_window():
    ex = build(arm={"model": "swinging_link", "start": 5, "stop": 7, "frequency_hz": 1.5})
    assert ex.events() == [(5.0, "arm motion")]
    assert ex.windows() == [(5.0, 7.0, "arm", "arm motion")]
    np.testing.assert_allclose(ex.block(np.array([5 + 1 / 3]))["arm_angle"], math.radians(30))
    np.testing.assert_array_equal(build().block(np.array([18.0]))["arm"], 0.0)


# ------------------------------------------------------------------------------ error paths

def step(schedule, channel="roll"):
    return {"channel": channel, "profile": "step", "schedule": schedule}


@pytest.mark.parametrize("kwargs, match", [
    ({"faults": [EQ32, step([[0, 0], [1, 0.5], [2, 1.2]])]},
     "faults[1].schedule[2][1]: must be <= 1, got 1.2"),
    ({"faults": [step([[0, float("nan")]])]}, "faults[0].schedule[0][1]: must be finite"),
    ({"faults": [{**EQ33, "phase": float("inf")}]}, "faults[0].phase: must be finite"),
    ({"faults": [{**EQ32, "gain": 1}]}, "faults[0].gain: unknown key"),
    ({"faults": [{**EQ33, "start": "five"}]}, "faults[0].start: must be a number, got str"),
    ({"faults": [{"channel": "roll", "profile": "stuck", "start": 1, "lift": 1}]},
     "faults[0].profile: stuck applies to rotors only"),
    ({"faults": [step([[0, 0.1]], channel="rotor_5")]}, "faults[0].channel: must be one of"),
    ({"faults": [step([[0, 0], [5, 0.5], [4, 0.2]])]},
     "faults[0].schedule[2][0]: schedule times must be non-decreasing, got 4 after 5"),
    ({"faults": [step([[0, 0], [5]])]}, "faults[0].schedule[1]: must be a [t, rho] pair"),
    ({"faults": [step([])]}, "faults[0].schedule: must hold at least one"),
    ({"faults": [{"channel": "pitch", "profile": "ramp", "start": 3, "stop": 3, "to": 0.2}]},
     "faults[0].stop: must be > start (3 s), got 3"),
    ({"faults": [{"channel": "roll", "profile": "intermittent", "start": 3, "stop": 1,
                  "value": 0.2, "mean_on": 1, "mean_off": 1}]},
     "faults[0].stop: must be > start (3 s), got 1"),
    ({"faults": [{"channel": "roll", "profile": "intermittent", "start": 3, "value": 0.2,
                  "mean_on": 0, "mean_off": 1}]}, "faults[0].mean_on: must be > 0"),
    ({"faults": [{**EQ33, "amplitude": 0.7}]},
     "faults[0].amplitude: offset ± |amplitude| must stay in [0, 1], got [-0.3, 1.1]"),
    ({"faults": [{"channel": "rotor_1", "profile": "stuck", "start": 1, "lift": 16}]},
     "faults[0].lift: must be <= 15 (N)"),
    ({"faults": [{"channel": "rotor_1", "profile": "stuck", "start": 1, "lift": 1}] * 2},
     "faults[1].profile: rotor_1 is already stuck by faults[0]"),
    ({"faults": [{"channel": "roll", "profile": "spike"}]}, "faults[0].profile: must be one of"),
    ({"faults": [{"profile": "step"}]}, "faults[0].channel: is required"),
    ({"faults": [{"channel": "roll", "profile": "ramp", "start": 1, "stop": 2}]},
     "faults[0].to: is required"),
    ({"faults": {"channel": "roll"}}, "faults: must be a list"),
    ({"arm": {"model": "swinging_link", "start": 21}}, "arm.stop: must be > start (21 s), got 21"),
    ({"arm": {"model": "swinging_link", "frequency_hz": 0.9}},
     "arm.frequency_hz: frequency_hz·(stop − start) must be a whole number of swings"),
    ({"arm": {"model": "swinging_link", "amplitude_deg": 120}},
     "arm.amplitude_deg: must be <= 90"),
    ({"arm": {"model": "telescope"}}, "arm.model: must be one of swinging_link"),
    ({"arm": {"mass": 0.1}}, "arm.model: is required"),
    ({"arm": {"model": "swinging_link", "lenght": 0.2}}, "arm.lenght: unknown key"),
    ({"disturbance": [{"type": "gust", "linear": [1, 0], "start": 1, "duration": 1}]},
     "disturbance[0].linear: must have 3 elements"),
    ({"disturbance": [{"type": "gust", "start": 1, "duration": 0}]},
     "disturbance[0].duration: must be > 0"),
    ({"disturbance": [{"type": "constant", "start": 2, "stop": 1}]},
     "disturbance[0].stop: must be > start (2 s), got 1"),
    ({"disturbance": [{"type": "sinusoid", "angular": [0, "x", 0], "frequency_hz": 1}]},
     "disturbance[0].angular[1]: must be a number"),
    ({"disturbance": [{"type": "gust", "start": 1, "duration": 1, "stop": 3}]},
     "disturbance[0].stop: unknown key"),
    ({"noise": {"type": "uniform", "bound": [0.01] * 11}}, "noise.bound: must have 12 elements"),
    ({"noise": {"type": "uniform", "bound": -0.1}}, "noise.bound: must be >= 0"),
    ({"noise": {"type": "uniform", "std": 0.1}}, "noise.std: unknown key"),
    ({"noise": {"type": "gaussian", "std": 0.01, "clip": float("nan")}},
     "noise.clip: must be finite"),
    ({"noise": {"type": "pink"}}, "noise.type: must be one of none, uniform, gaussian"),
])
def test_config_errors_name_the_field(kwargs, match):
    with pytest.raises(ConfigError, match=re.escape(match)):
        build(**kwargs)


def test_error_paths_carry_the_prefix():
    with pytest.raises(ConfigError, match=re.escape("scenario.faults[0].schedule[0][1]")) as err:
        build([step([[0, 2]])], path="scenario")
    assert err.value.field == "scenario.faults[0].schedule[0][1]"


def test_module_imports_no_ros():
    code = ("import sys, aerial_ftc.core.faults; "
            "bad = [m for m in sys.modules if m.split('.')[0] in ('rclpy', 'rosidl_runtime_py') "
            "or m.split('.')[0].endswith('_msgs')]; assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True)
