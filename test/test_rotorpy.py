"""RotorPy as the plant (plant.model: rotorpy, docs/model.md "RotorPy as the plant"): with the
paper's assumptions (no motor lag, no aerodynamics) it flies the closed loop as the quadrotor plant
does, its rotors are those of eq. (1), its rotor speeds lag as RotorPy's first-order motor, its
aerodynamics act against the velocity, and the CLI runs it."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rotorpy", reason="the optional RotorPy plant is not installed: "
                    ".venv/bin/pip install 'aerial_ftc[rotorpy]' (requirements.txt has it)")

from aerial_ftc.core.config import ConfigError  # noqa: E402
from aerial_ftc.core.model import PLANTS, Mixer, PlantConfig, PlantParams  # noqa: E402
from aerial_ftc.core.rotations import quaternion_from_euler  # noqa: E402
from aerial_ftc.core.rotorpy_plant import K_ETA, RotorPyPlant  # noqa: E402
from aerial_ftc.core.scenario import load_scenario  # noqa: E402
from aerial_ftc.core.simulate import simulate, simulate_batch  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
CONTROLLER = ROOT / "config" / "scenarios" / "paper_controller.yaml"
DT = 0.001
#: the paper's fault (15 % on the attitude channels) and the arm motion, brought into 4 s
PAPER_EVENTS = {
    "faults": [{"channel": c, "profile": "step", "schedule": [[1.0, 0.15]]}
               for c in ("roll", "pitch", "yaw")],
    "arm": {"model": "swinging_link", "start": 1.5, "stop": 3.5},
}
ROTOR_FAULTS = {
    "faults": [{"channel": "rotor_1", "profile": "step", "schedule": [[1.0, 0.2]]},
               {"channel": "rotor_2", "profile": "stuck", "start": 2.0, "lift": 2.75}],
}


def plant(**values) -> RotorPyPlant:
    return RotorPyPlant(PlantParams.of(PlantConfig(model="rotorpy", **values)), DT)


@pytest.mark.parametrize("events", [PAPER_EVENTS, ROTOR_FAULTS], ids=["paper", "rotor faults"])
def test_without_lag_and_aero_it_flies_the_closed_loop_as_the_quadrotor_plant(events):
    """The same scenario (noise seeded by the scenario's seed) on both plants: RotorPy's
    quaternion rigid body and the project's Euler-angle one, both RK4 at 1 ms, agree to 1e-9 on
    all twelve outputs (measured: 6e-12 for the paper's events)."""
    quadrotor = simulate(load_scenario(CONTROLLER, duration=4.0, seed=3, **events))
    rotorpy = simulate(load_scenario(CONTROLLER, duration=4.0, seed=3, plant={"model": "rotorpy"},
                                     **events))
    assert quadrotor.status.value == rotorpy.status.value == "ok"
    assert rotorpy.metrics["plant"] == "rotorpy"
    a, b = quadrotor.series["state"], rotorpy.series["state"]
    assert a.shape == b.shape == (4000, 12)
    np.testing.assert_allclose(b, a, rtol=0, atol=1e-9)
    # the window held what it should: a fault, and the arm where the paper's events are
    block = quadrotor.scenario.exogenous.block(quadrotor.t)
    faulted = (quadrotor.series["rho"].any() or (block["rotor_gain"] < 1.0).any()
               or np.isfinite(block["rotor_stuck"]).any())
    assert faulted and not np.array_equal(a[1000], a[0])
    if "arm" in events:
        assert np.abs(quadrotor.series["arm_disturbance"][1500:3500]).max() > 1.0


@pytest.mark.parametrize("rotor, signs", [(1, (0, -1, -1)), (2, (-1, 0, 1)), (3, (0, 1, -1)),
                                          (4, (1, 0, 1))])
def test_one_rotor_raised_gives_the_angular_acceleration_of_eq1(rotor, signs):
    """Rotor 1 front (+x), 2 right (-y), 3 back (-x), 4 left (+y); 1 and 3 yaw negative. One rotor
    1 N above hover, level and at rest: RotorPy's angular acceleration is eq. (1), roll
    l/Ix (L4 - L2), pitch l/Iy (L3 - L1), yaw c/Iz (L2 + L4 - L1 - L3), and one step later the
    body rates are dt times it (but for the gyroscopic term, second order in dt)."""
    p = plant()
    params = p.params
    lifts = [params.hover_lift] * 4
    lifts[rotor - 1] += 1.0
    x0, held = p.from_output([0.0] * 12), p.held_inputs(lifts, [0.0] * 3, [0.0] * 6)
    x = p.step(x0, held)
    (ix, iy, iz), arm, c = params.inertia, params.arm_length, params.yaw_coefficient
    by_hand = np.multiply(signs, [arm / ix, arm / iy, c / iz])       # rad/s^2 per N
    at_command = x0.copy()
    at_command[16:20] = held[0]              # no motor lag: the rotors run at the commanded speed
    np.testing.assert_allclose(p.derivative(at_command, held)[10:13], by_hand, rtol=1e-12,
                               atol=1e-12)
    np.testing.assert_allclose(x[10:13] / DT, by_hand, rtol=1e-6, atol=1e-4)
    np.testing.assert_allclose(x[5] / DT, 1.0 / params.mass, rtol=1e-6)   # z up, m/s^2 per N
    np.testing.assert_allclose(Mixer(params).inputs(lifts)[1:], by_hand, rtol=1e-12)
    # RotorPy's own allocation matrix is eq. (1): thrust, then the roll, pitch, yaw torques
    np.testing.assert_allclose(p.vehicle.f_to_TM, [[1, 1, 1, 1], [0, -arm, 0, arm],
                                                   [-arm, 0, arm, 0], [-c, c, -c, c]], atol=1e-15)


def test_the_state_is_rotorpys_with_its_scalar_last_quaternion():
    from scipy.spatial.transform import Rotation

    p = plant()
    y = [0.4, 0.0, 0.6, -0.1, -0.2, 0.1, 0.3, -0.2, 0.1, 0.5, -0.4, 0.2]
    x = p.from_output(y)
    np.testing.assert_allclose(x[6:10], quaternion_from_euler(-0.1, -0.2, 0.1), rtol=0,
                               atol=1e-15)
    np.testing.assert_allclose(Rotation.from_quat(x[6:10]).as_euler("ZYX")[::-1],
                               [-0.1, -0.2, 0.1], atol=1e-14)      # [i, j, k, w], ZYX
    np.testing.assert_allclose(p.output(x), y, rtol=0, atol=1e-14)
    np.testing.assert_allclose(p.rotor_speeds(x), np.sqrt(p.params.hover_lift / K_ETA))
    # hovering at mg/4 with g of the plant (RotorPy's own is 9.81): no acceleration
    hover = p.held_inputs([p.params.hover_lift] * 4, [0.0] * 3, [0.0] * 6)
    np.testing.assert_allclose(p.derivative(p.from_output([0.0] * 12), hover)[3:6], 0.0,
                               atol=1e-12)


def test_the_rotor_speeds_follow_rotorpys_first_order_motor():
    """tau_m = 20 ms on the rotor speed: w(t) = w_cmd + (w0 - w_cmd) exp(-t / tau). The lift
    k_eta w^2 then lags as w^2 does, not as a first-order lift."""
    tau = 0.02
    p = plant(motor_tau=tau)
    x = p.from_output([0.0] * 12)
    w0 = np.sqrt(p.params.hover_lift / K_ETA)
    lifts = [4.0, p.params.hover_lift, 1.0, p.params.hover_lift]
    w_cmd = np.sqrt(np.array(lifts) / K_ETA)
    held = p.held_inputs(lifts, [0.0] * 3, [0.0] * 6)
    t, speeds = np.arange(1, 61) * DT, []
    for _ in t:
        x = p.step(x, held)
        speeds.append(p.rotor_speeds(x))
    analytic = w_cmd + (w0 - w_cmd) * np.exp(-t[:, None] / tau)
    # RK4's error at dt / tau = 0.05 is about (dt / tau)^4 / 120 = 5e-8 of the step per tau:
    # 6e-6 rad/s here
    np.testing.assert_allclose(speeds, analytic, rtol=0, atol=1e-5)
    lift = K_ETA * np.array(speeds)[19, 0]                                # at t = tau
    first_order_lift = lifts[0] + (p.params.hover_lift - lifts[0]) * np.exp(-1.0)
    assert abs(lift - first_order_lift) > 0.02                            # N: not the same lag


def test_with_lag_and_no_aero_it_flies_as_the_quadrotor_plant_with_a_speed_lag():
    """RotorPy's motors lag their speed: its plant takes motor_lag ``speed`` (and refuses
    ``lift`` with the reason), the nominal model believes it unless told otherwise, and with 20 ms
    of lag and no aerodynamics it flies the paper's events as the project's plant with
    ``motor_lag: speed`` does, to 1e-9 (measured 1.9e-11)."""
    lagged = {"motor_tau": 0.02, "motor_lag": "speed"}
    quadrotor = simulate(load_scenario(CONTROLLER, duration=4.0, seed=2, plant=lagged,
                                       nominal={"motor_tau": 0.02}, **PAPER_EVENTS))
    rotorpy = load_scenario(CONTROLLER, duration=4.0, seed=2, nominal={"motor_tau": 0.02},
                            plant={"model": "rotorpy", "motor_tau": 0.02}, **PAPER_EVENTS)
    assert rotorpy.plant.motor_lag == rotorpy.nominal.motor_lag == "speed"
    run = simulate(rotorpy)
    assert quadrotor.status.value == run.status.value == "ok"
    np.testing.assert_allclose(run.series["state"], quadrotor.series["state"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(run.series["rho_hat"], quadrotor.series["rho_hat"], rtol=0,
                               atol=1e-9)
    with pytest.raises(ConfigError, match=r"plant\.motor_lag: the rotorpy plant's rotors lag "
                       r"their speed only"):
        load_scenario(CONTROLLER, plant={"model": "rotorpy", "motor_lag": "lift"})
    assert load_scenario(CONTROLLER, plant={"model": "rotorpy"},
                         nominal={"motor_lag": "lift"}).nominal.motor_lag == "lift"


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_with_aerodynamics_a_moving_vehicle_decelerates(axis):
    """drag > 0: RotorPy's aerodynamics, the rotor drag at hover scaled to ``drag`` per body axis
    (N s/m), plus its Hummingbird parasitic drag c_D |v| v. At 1 m/s, level and at hover lifts the
    deceleration is (drag + c_D) / m; held there, the speed falls and does not reverse."""
    from rotorpy.vehicles.hummingbird_params import quad_params

    drag = (0.2, 0.1, 0.05)
    p = plant(drag=drag)
    v = [0.0, 0.0, 0.0]
    v[axis] = 1.0
    x = p.from_output([0.0] * 6 + v + [0.0] * 3)
    hover = p.held_inputs([p.params.hover_lift] * 4, [0.0] * 3, [0.0] * 6)
    c_d = quad_params[("c_Dx", "c_Dy", "c_Dz")[axis]]
    accel = p.derivative(x, hover)[3:6]
    np.testing.assert_allclose(accel[axis], -(drag[axis] + c_d) / p.params.mass, rtol=1e-9)
    speed = []
    for _ in range(500):
        x = p.step(x, hover)
        speed.append(x[3 + axis])
    assert 0.0 < speed[-1] < 1.0 + 0.9 * 0.5 * accel[axis] and np.all(np.diff(speed) < 0.0)
    # the same vehicle without drag coasts: RotorPy's aerodynamics are off
    still = plant()
    np.testing.assert_allclose(still.derivative(still.from_output([0.0] * 6 + v + [0.0] * 3),
                                                hover)[3:6], 0.0, atol=1e-12)


def test_a_batch_is_refused_with_what_to_do():
    s = load_scenario(CONTROLLER, duration=0.1, plant={"model": "rotorpy"})
    with pytest.raises(ConfigError, match="batches of the RotorPy plant are not supported.*"
                       "run the seeds one by one"):
        simulate_batch([s, s.with_overrides(seed=2)], workers=1)


def test_without_rotorpy_the_plant_is_refused_with_how_to_install_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "rotorpy", None)          # as if it were not installed
    monkeypatch.delitem(PLANTS, "rotorpy", raising=False)
    with pytest.raises(ConfigError) as err:
        load_scenario(CONTROLLER, plant={"model": "rotorpy"})
    assert str(err.value) == ("plant.model: rotorpy needs the optional RotorPy plant: "
                              ".venv/bin/pip install 'aerial_ftc[rotorpy]' (rotorpy==3.0.0)")


def test_rotorpy_is_imported_only_when_the_plant_is_built():
    code = ("import sys\n"
            "from aerial_ftc.core.scenario import load_scenario\n"
            "from aerial_ftc.core.loop import ClosedLoop\n"
            "s = load_scenario(sys.argv[1], duration=0.01, plant={'model': 'rotorpy'})\n"
            "print('rotorpy' in sys.modules)\n"
            "ClosedLoop([s])\n"
            "print('rotorpy' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code, str(CONTROLLER)], capture_output=True,
                         text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["False", "True"]


def test_the_cli_flies_a_scenario_on_rotorpy(tmp_path):
    scenario = tmp_path / "rotorpy.yaml"
    scenario.write_text(CONTROLLER.read_text().replace("model: quadrotor", "model: rotorpy"))
    cli = Path(sys.executable).with_name("aerial-ftc")
    command = [str(cli)] if cli.exists() else [sys.executable, "-m", "aerial_ftc"]
    out = subprocess.run([*command, "sim", "--scenario", str(scenario), "--backend", "core",
                          "--duration", "1.0", "--out", str(tmp_path / "run"), "--no-figures"],
                         capture_output=True, text=True, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["plant"] == "rotorpy" and metrics["status"] == "ok"
    assert metrics["steps"] == 1000 and metrics["config"]["plant"]["model"] == "rotorpy"


def test_its_rotor_drag_damps_the_rotation_as_rate_damping_says():
    """With aerodynamics on, the hubs' airspeed from a body rate meets the rotor drag: RotorPy
    damps the rotation by rate_damping() (what an observer told of it takes as
    observer.rate_damping), and not at all with aerodynamics off."""
    from aerial_ftc.core.rotorpy_plant import rate_damping
    for drag in ((0.0, 0.0, 0.0), (0.1, 0.1, 0.1)):
        p = plant(drag=drag)
        expected = rate_damping(p.params)
        for axis in range(3):
            rates = [0.0, 0.0, 0.0]
            rates[axis] = 1.0
            x = p.from_output([0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, *rates])
            x1 = p.step(x, p.held_inputs([p.params.hover_lift] * 4, [0.0] * 3, [0.0] * 6))
            accel = (x1[10 + axis] - x[10 + axis]) / DT
            assert accel == pytest.approx(-expected[axis], rel=0.01, abs=1e-9)
    from aerial_ftc.core.observer import parse_observer
    assert parse_observer({"type": "adaptive", "rate_damping": list(expected)},
                          "observer").rate_damping == expected


@pytest.mark.parametrize("lift_share", [0.3, 1.6])
def test_its_rotor_drag_damps_the_rotation_in_proportion_to_the_rotor_speeds(lift_share):
    """Rotor drag is -k w v at each hub: with the rotors at lift_share x hover lift (speeds
    sqrt(lift_share) x hover's) each axis is damped by rate_damping() x sqrt(lift_share), what
    the observer's rate_damping_scaling: rotor_speed (its default) assumes."""
    from aerial_ftc.core.rotorpy_plant import rate_damping
    p = plant(drag=(0.1, 0.1, 0.1))
    expected = [d * np.sqrt(lift_share) for d in rate_damping(p.params)]
    lifts = [lift_share * p.params.hover_lift] * 4
    for axis in range(3):
        rates = [0.0, 0.0, 0.0]
        x0 = p.from_output([0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, *rates])
        rates[axis] = 1.0
        x = p.from_output([0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, *rates])
        held = p.held_inputs(lifts, [0.0] * 3, [0.0] * 6)
        # the rate's change against that of the same rotors without it (their thrust changes)
        change = (p.step(x, held) - x) - (p.step(x0, held) - x0)
        accel = change[10 + axis] / DT
        assert accel == pytest.approx(-expected[axis], rel=0.01)


def test_an_observer_told_of_the_rotor_drag_finds_the_roll_fault_under_large_excitation():
    """paper_observer.yaml's roll loss of 0.5 from 5 s, on RotorPy with its aerodynamics: told
    of the damping at hover, scaled with the rotor speeds (the default), the estimate is within
    0.05 from 0.5 s after the step; taken as constant, the rotors' swing of speed in the large
    excitation reads as a fault error of about 0.1 (docs/method.md, observer item 9). Eq. (9)
    alone: the high band's check (item 10) holds even the constant one within 0.045."""
    from aerial_ftc.core.rotorpy_plant import rate_damping
    base = load_scenario(ROOT / "config" / "scenarios" / "paper_observer.yaml")
    plant_section = {"model": "rotorpy", "drag": [0.1, 0.1, 0.1]}
    damping = list(rate_damping(PlantParams.of(PlantConfig(**plant_section))))
    errors = {}
    for scaling in ("rotor_speed", "constant"):
        run = simulate(base.with_overrides(
            seed=1, duration=7.0, plant=plant_section,
            observer={"type": "adaptive", "rate_damping": damping,
                      "rate_damping_scaling": scaling, "band_check_hz": 0.0}))
        window = (run.t >= 5.5) & (run.t < 7.0)
        errors[scaling] = float(np.abs(run.series["rho_hat"][window, 0]
                                       - run.series["rho"][window, 0]).max())
    assert errors["rotor_speed"] < 0.05 < 0.08 < errors["constant"]
