"""A plant closer to a real vehicle (docs/model.md, "On a real vehicle"): motor lag, drag, a
nominal model apart from the truth, measurement delay; the controller's bound on what a fault
estimate can do; fly-aways reported as such."""

import math
from pathlib import Path

import numpy as np
import pytest

from aerial_ftc.core.backend import ARRAY, SCALAR
from aerial_ftc.core.config import ConfigError
from aerial_ftc.core.loop import Status
from aerial_ftc.core.model import PlantConfig, PlantParams, QuadrotorPlant
from aerial_ftc.core.scenario import load_scenario
from aerial_ftc.core.simulate import simulate, simulate_batch
from aerial_ftc.core.smc import SlidingModeController

ROOT = Path(__file__).resolve().parent.parent
CONTROLLER = ROOT / "config" / "scenarios" / "paper_controller.yaml"
HOVER = [0.0, 0.0, 1.0] + [0.0] * 9


def test_each_rotor_lift_follows_its_command_as_a_first_order_lag():
    tau, dt = 0.02, 0.001
    params = PlantParams.of(PlantConfig(motor_tau=tau))
    plant = QuadrotorPlant(params, dt, SCALAR)
    x = plant.from_output(HOVER)
    assert len(x) == 16 and x[12:] == [params.hover_lift] * 4        # lifts start at hover
    command = [5.0, 1.0, 3.0, 6.5]
    held = plant.held_inputs(command, [0.0] * 3, [0.0] * 6)
    for _ in range(50):
        x = plant.step(x, held)
    z = dt / tau                    # RK4 on L' = (c - L) / tau multiplies c - L by r a step
    r = 1 - z + z ** 2 / 2 - z ** 3 / 6 + z ** 4 / 24
    rk4 = [c + (params.hover_lift - c) * r ** 50 for c in command]
    np.testing.assert_allclose(x[12:], rk4, rtol=0, atol=1e-12)
    exact = [c + (params.hover_lift - c) * math.exp(-0.05 / tau) for c in command]
    np.testing.assert_allclose(x[12:], exact, rtol=0, atol=1e-7)        # the analytic response
    # the lift acts through its state, not through the command: at once, nothing has changed
    plain = QuadrotorPlant(PlantParams.of(PlantConfig()), dt, SCALAR)
    assert plant.derivative(plant.from_output(HOVER), held)[6:12] == pytest.approx(
        plain.derivative(plain.from_output(HOVER), plain.held_inputs([params.hover_lift] * 4,
                                                                     [0.0] * 3, [0.0] * 6))[6:12])


def test_with_motor_lag_speed_the_rotor_speed_follows_its_command_as_a_first_order_lag():
    """motor_lag: speed, as a real motor (and RotorPy): the speed s = sqrt(L) is the lagging
    state, s(t) = s_c + (s0 - s_c) e^(-t/tau), and the lift is s^2 -- not a first-order lift."""
    tau, dt = 0.02, 0.001
    params = PlantParams.of(PlantConfig(motor_tau=tau, motor_lag="speed"))
    plant = QuadrotorPlant(params, dt, SCALAR)
    x = plant.from_output(HOVER)
    assert x[12:] == pytest.approx([math.sqrt(params.hover_lift)] * 4, abs=1e-15)
    command = [5.0, 1.0, 3.0, 6.5]
    held = plant.held_inputs(command, [0.0] * 3, [0.0] * 6)
    for _ in range(50):
        x = plant.step(x, held)
    s0 = math.sqrt(params.hover_lift)
    speed = [math.sqrt(c) + (s0 - math.sqrt(c)) * math.exp(-0.05 / tau) for c in command]
    np.testing.assert_allclose(x[12:], speed, rtol=0, atol=1e-7)        # the analytic response
    lift_lag = [c + (params.hover_lift - c) * math.exp(-0.05 / tau) for c in command]
    assert np.abs(np.square(x[12:]) - lift_lag).max() > 0.05             # not the lift's lag
    # the default is the lift; a nominal model may believe either; a word is checked
    assert PlantConfig.parse({}).motor_lag == "lift"
    assert load_scenario(CONTROLLER, plant={"motor_tau": tau, "motor_lag": "speed"}
                         ).nominal.motor_lag == "speed"                    # believed as it is
    with pytest.raises(ConfigError, match=r"plant\.motor_lag: must be one of lift, speed"):
        load_scenario(CONTROLLER, plant={"motor_lag": "torque"})


def test_an_observer_told_of_a_speed_lag_invents_no_fault_where_a_lift_lag_model_does():
    """The paper's observer scenario (large attitude excitation, roll fault steps) on rotors whose
    speed lags 20 ms: the observer that models the speed's lag finds the roll fault and no pitch
    fault; believing the lift lags instead (the same tau) reads a pitch fault that is not there."""
    s = load_scenario(ROOT / "config" / "scenarios" / "paper_observer.yaml", duration=21.0,
                      plant={"motor_tau": 0.02, "motor_lag": "speed"}, nominal={"motor_tau": 0.02})
    told = simulate(s)
    wrong = simulate(s.with_overrides(nominal={"motor_tau": 0.02, "motor_lag": "lift"}))
    t = told.t
    for run in (told, wrong):
        assert run.status.value == "ok"
    err = np.abs(told.series["rho_hat"][:, 0] - told.series["rho"][:, 0])
    assert err[((t >= 6.0) & (t < 10.0)) | ((t >= 11.0) & (t < 15.0))].max() < 0.06
    assert told.series["rho_hat"][:, 1].max() < 0.05
    # measured: 0.27 (0.37 with band_holds_restart false: the band keeps some of it away)
    assert wrong.series["rho_hat"][:, 1].max() > 0.2


def test_linear_drag_damps_the_body_velocity():
    params = PlantParams.of(PlantConfig(drag=(0.2, 0.4, 0.0)))
    plant = QuadrotorPlant(params, 0.001, SCALAR)
    yaw = math.pi / 2              # body x is world y: a world-y velocity is drag on body x
    x = plant.from_output([0, 0, 1, 0, 0, yaw, 0.0, 1.0, 0.0, 0, 0, 0])
    dx = plant.derivative(x, plant.held_inputs([params.hover_lift] * 4, [0.0] * 3, [0.0] * 6))
    np.testing.assert_allclose(dx[6:9], [0.0, -0.2 / params.mass, 0.0], atol=1e-12)


def test_motor_lag_and_drag_run_the_same_in_a_batch():
    s = load_scenario(CONTROLLER, duration=1.0, plant={"motor_tau": 0.02, "drag": [0.1] * 3},
                      nominal={"motor_tau": 0.02})
    single = simulate(s)
    batch = simulate_batch([s, s.with_overrides(seed=4)], workers=1, vectorize=True)
    assert batch[0]["settling_time_s"] == single.metrics["settling_time_s"]
    np.testing.assert_allclose(batch[0]["rmse"]["x"], single.metrics["rmse"]["x"], rtol=1e-12)
    with pytest.raises(ConfigError, match="plant.motor_tau"):
        simulate_batch([s, s.with_overrides(plant={"motor_tau": 0.0})], workers=1)
    with pytest.raises(ConfigError, match="controller.allocation: must be the same"):
        simulate_batch([s, s.with_overrides(controller={"type": "anftsm",
                                                        "allocation": "airmode"})], workers=1)


def test_the_nominal_model_is_the_truth_unless_the_scenario_says_otherwise():
    s = load_scenario(CONTROLLER)
    assert s.nominal == s.plant and "nominal" not in s.sections()
    e = load_scenario(CONTROLLER, nominal={"mass": 1.3, "inertia": [0.0125, 0.01, 0.0187]})
    assert e.plant.mass == 1.121 and e.nominal.mass == 1.3
    assert e.nominal.arm_length == e.plant.arm_length
    assert e.sections()["nominal"]["inertia"] == [0.0125, 0.01, 0.0187]
    # the controller flies with what it believes: another run than with the truth
    a, b = simulate(s.with_overrides(duration=1.0)), simulate(e.with_overrides(duration=1.0))
    assert not np.array_equal(a.series["command"], b.series["command"])
    with pytest.raises(ConfigError, match=r"nominal\.mass: must be > 0"):
        load_scenario(CONTROLLER, nominal={"mass": -1.0})
    with pytest.raises(ConfigError, match=r"nominal\.model: unknown key"):
        load_scenario(CONTROLLER, nominal={"model": "decoupled"})


def test_a_measurement_delay_hands_the_controller_an_older_state():
    s = load_scenario(CONTROLLER, duration=0.5, noise={"type": "none"})
    late = simulate(s.with_overrides(sensor={"delay_s": 0.01}))
    truth = late.series["state"]
    np.testing.assert_array_equal(late.series["measured"][10:], truth[:-10])
    np.testing.assert_array_equal(late.series["measured"][:10], np.repeat(truth[:1], 10, axis=0))
    with pytest.raises(ConfigError, match="sensor.delay_s: must be a whole number of steps"):
        load_scenario(CONTROLLER, sensor={"delay_s": 0.0015})


@pytest.mark.parametrize("rho_hat", [0.95, 1.0, 1.2, 5.0, -0.5, float("nan"), float("inf")])
def test_the_controller_bounds_what_any_fault_estimate_does_to_it(rho_hat):
    s = load_scenario(CONTROLLER)
    params = PlantParams.of(s.plant)
    y = [0.3, -0.2, 0.5, 0.2, -0.15, 0.1, 0.3, 0.1, -0.2, 0.5, -0.4, 0.2]
    ref = (-0.1, 0.5, 0.3, 0.0, 0.0, 0.0, 0.0, 0.0)

    def attitude_inputs(estimate):
        c = SlidingModeController(s.controller, params, s.dt)
        c.update(0.0, y, ref, estimate)
        return np.array(c.u[3:])
    healthy = attitude_inputs([0.0] * 3)
    got = attitude_inputs([rho_hat] * 3)
    assert np.isfinite(got).all()
    gain = s.controller.fault_gain_max
    assert gain == 3.0
    assert (np.abs(got) <= gain * np.abs(healthy) + 1e-12).all()
    if rho_hat >= 1.0 - 1.0 / gain:
        np.testing.assert_allclose(got, gain * healthy, rtol=1e-12)


def test_a_fly_away_ends_the_run_as_lost_where_it_leaves_the_geofence():
    s = load_scenario(CONTROLLER, duration=6.0, observer={"type": "none"}, faults=[],
                      disturbance=[{"type": "constant", "start": 1.0, "linear": [15.0, 0.0, 0.0]}],
                      safety={"geofence_m": 2.0})
    r = simulate(s)
    assert r.status is Status.LOST and r.metrics["status"] == "lost"
    err = np.linalg.norm(r.series["state"][:, :3] - r.series["reference"][:, :3], axis=1)
    assert err.max() < 2.0 and len(r.t) == round(r.metrics["diverged_at_s"] / s.dt)
    # with no geofence to speak of, the same run flies on until it diverges (100 m)
    batch = simulate_batch([s, s.with_overrides(safety={"geofence_m": 1000.0})], workers=1,
                           vectorize=True)
    assert [m["status"] for m in batch] == ["lost", "diverged"]
    assert batch[0]["diverged_at_s"] == r.metrics["diverged_at_s"]


def test_an_observer_told_of_the_motor_lag_invents_no_fault_on_a_healthy_vehicle():
    """tau_m = 20 ms, drag on, no fault, no arm motion: rho_hat <= 0.05 after 2 s; an observer
    that assumes instant rotors reads the lag as a loss of effectiveness (measured: 0.48; 0.13
    where the band lowers the gain the start learned too high, observer item 17)."""
    s = load_scenario(CONTROLLER, duration=6.0, faults=[], arm=None,
                      plant={"motor_tau": 0.02, "drag": [0.1] * 3}, nominal={"motor_tau": 0.02})
    told = simulate(s)
    after = told.t > 2.0
    assert told.status is Status.OK
    assert told.series["rho_hat"][after].max() <= 0.05
    blind = simulate(s.with_overrides(nominal={"motor_tau": 0.0}))
    assert blind.series["rho_hat"][after].max() > 0.1
    unlowered = simulate(s.with_overrides(nominal={"motor_tau": 0.0}, observer={
        **(s.raw.get("observer") or {}), "band_lowers_gain": False}))
    assert unlowered.series["rho_hat"][after].max() > 0.3


def test_array_backend_lag_equals_scalar_bit_for_bit():
    params = PlantParams.batch([PlantConfig(motor_tau=0.03, drag=(0.1, 0.2, 0.3))] * 3)
    batch = QuadrotorPlant(params, 0.001, ARRAY)
    rng = np.random.default_rng(3)
    y0 = rng.normal(scale=0.2, size=(12, 3))
    lifts = rng.uniform(1.0, 5.0, size=(4, 3))
    xb = batch.from_output(y0)
    for _ in range(20):
        xb = batch.step(xb, batch.held_inputs(lifts, np.zeros((3, 3)), np.zeros((6, 3))))
    one = QuadrotorPlant(PlantParams.of(PlantConfig(motor_tau=0.03, drag=(0.1, 0.2, 0.3))), 0.001)
    for j in range(3):
        x = one.from_output(y0[:, j])
        for _ in range(20):
            x = one.step(x, one.held_inputs(lifts[:, j].tolist(), [0.0] * 3, [0.0] * 6))
        np.testing.assert_array_equal(np.array(x), xb[:, j])


def test_the_cascade_controllers_take_their_safety_options_from_the_file():
    for kind in ("anftsm", "smc", "pid"):
        s = load_scenario(CONTROLLER, controller={"type": kind, "reference_filter": None,
                                                  "allocation": "airmode"})
        assert s.controller.reference_filter is None and s.controller.allocation == "airmode"
        shaped = load_scenario(CONTROLLER, controller={"type": kind,
                                                       "reference_filter": {"max_speed": 0.5}})
        assert shaped.controller.reference_filter.max_speed == 0.5
        with pytest.raises(ConfigError, match="reference_filter.max_accel: must be > 0"):
            load_scenario(CONTROLLER, controller={"type": kind,
                                                  "reference_filter": {"max_accel": 0}})
    decoupled = load_scenario(CONTROLLER, plant={"model": "decoupled"})
    assert decoupled.controller.reference_filter is None       # eq. (23) as written


def test_adaptive_gains_do_not_wind_up_while_the_mixer_saturates():
    s = load_scenario(CONTROLLER, controller={"type": "anftsm", "reference_filter": None})
    params = PlantParams.of(s.plant)
    y = [1.0, -1.0, 0.8, 0.3, -0.3, 0.2, 1.0, 1.0, -1.0, 2.0, -2.0, 1.0]   # far off: |s| large
    ref = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    def gains_after(thrust_limited, torque_limited):
        c = SlidingModeController(s.controller, params, s.dt)
        c.d_hat = [1.0] * 6
        c.desaturated, c.torque_limited = thrust_limited | torque_limited, torque_limited
        c.update(0.0, y, ref, None)
        return np.array(c.d_hat)
    grown, frozen = gains_after(False, False), gains_after(True, True)
    assert (grown > 1.0).all()
    assert (frozen <= 1.0).all() and (frozen > 0.99).all()     # only the leakage acts
    # only the thrust given up: the position loop's gains hold, the attitude loop's act
    thrust_only = gains_after(True, False)
    assert (thrust_only[:3] <= 1.0).all() and (thrust_only[3:] > 1.0).all()


def test_a_recorded_flight_that_left_the_geofence_is_reported_lost():
    """A report from a flight's bag has no plant to say so: the series themselves are checked."""
    from aerial_ftc.core.simulate import result_from_series
    s = load_scenario(CONTROLLER, duration=2.0)
    steps = s.steps
    state = np.zeros((steps, 12))
    state[:, 0:3] = [-0.1, 0.5, 0.3]                       # at the target ...
    state[1500:, 0] += np.linspace(0.0, 8.0, steps - 1500)  # ... then drifting off in x
    data = {"state": state, "measured": state.copy(), "command": np.full((steps, 4), 2.75),
            "rho": np.zeros((steps, 3))}
    r = result_from_series(s, data, steps, Status.OK, None, "", backend="ros")
    first = 1500 + int(np.argmax(np.linspace(0.0, 8.0, steps - 1500) >= s.safety.geofence_m))
    assert r.status is Status.LOST and r.metrics["status"] == "lost"
    assert r.metrics["diverged_at_s"] == pytest.approx(first * s.dt)
    assert "left the geofence" in r.metrics["status_reason"]
    calm = result_from_series(s, {**data, "state": np.tile(state[:1], (steps, 1))}, steps,
                              Status.OK, None, "", backend="ros")
    assert calm.status is Status.OK
    # a simulated plant that stopped the run as lost sent no state outside the geofence: it
    # ended where the series end, as a divergence does
    for said in (Status.LOST, Status.DIVERGED):
        stopped = result_from_series(s, {k: v[:first] for k, v in data.items()}, first, said,
                                     None, "the plant's reason", backend="ros")
        assert stopped.status is said
        assert stopped.metrics["diverged_at_s"] == pytest.approx(first * s.dt)


# --- the arm's joint state, the healthy start's calibration, the thrust the model lacks ------

ARM_EARLY = {"model": "swinging_link", "start": 2.5, "stop": 4.5}


def _max_rho_hat(result, t0, t1=math.inf):
    inside = (result.t >= t0) & (result.t < t1)
    return np.abs(result.series["rho_hat"][inside]).max(axis=0)


def test_the_arm_joint_state_keeps_the_arm_from_reading_as_a_fault():
    # a healthy vehicle whose arm swings: the compensated arm torque reads as a loss of
    # effectiveness unless the observer knows it from the joint state
    s = load_scenario(CONTROLLER, duration=4.5, faults=[], arm=ARM_EARLY,
                      plant={"motor_tau": 0.02, "drag": [0.1] * 3}, nominal={"motor_tau": 0.02})
    blind = simulate(s)
    told = simulate(s.with_overrides(sensor={"joint_states": True}))
    eq9_alone = simulate(s.with_overrides(observer={"type": "adaptive", "band_check_hz": 0.0}))
    assert _max_rho_hat(eq9_alone, 2.5)[:2].max() > 0.2        # the arm read as a fault
    assert _max_rho_hat(told, 2.5)[:2].max() < 0.05           # explained by the arm model
    # without the joint state the high band's check (the default, item 10) holds it: 0.032
    assert _max_rho_hat(blind, 2.5)[:2].max() < 0.08
    # before the arm moves the two runs are the same
    before = blind.t < 2.5
    np.testing.assert_array_equal(blind.series["rho_hat"][before], told.series["rho_hat"][before])


@pytest.mark.parametrize("lag", [0.0, 0.02])
def test_without_the_joint_state_the_high_band_keeps_the_arm_from_reading_as_a_fault(lag):
    # the 15 % fault learned at hover, then the arm swings, its joint state not measured: eq. (9)
    # alone reads the compensated arm torque as a loss (0.54 here); kept within the band the
    # input's fast switching tells (observer.band_check_hz, item 10, the default), rho-hat stays
    # within the 0.1 (0.054 with instant rotors, 0.048 with 20 ms of lag)
    s = load_scenario(CONTROLLER, duration=8.0, arm={"model": "swinging_link", "start": 6.0,
                                                     "stop": 8.0},
                      faults=[{"channel": c, "profile": "step", "schedule": [[3.0, 0.15]]}
                              for c in ("roll", "pitch", "yaw")],
                      plant={"motor_tau": lag, "drag": [0.1] * 3}, nominal={"motor_tau": lag})

    def arm_error(run):
        during = run.t >= 6.0
        return np.abs(run.series["rho_hat"][during, :2] - run.series["rho"][during, :2]).max()
    alone = s.with_overrides(observer={"type": "adaptive", "band_check_hz": 0.0})
    assert arm_error(simulate(alone)) > 0.3                  # eq. (9) alone
    assert arm_error(simulate(s)) < 0.1                      # with the check, the default


def test_the_arm_model_from_the_joint_state_is_the_arm_that_moves_the_vehicle():
    from aerial_ftc.core.arm import ArmModel
    s = load_scenario(CONTROLLER, arm=ARM_EARLY, sensor={"joint_states": True})
    link = s.exogenous.arm
    t = np.linspace(2.4, 4.6, 401)
    q, q_dot, q_ddot = link.angle_rates(t)
    mine = np.stack(ArmModel([link], ARRAY).disturbance(ARRAY, q, q_dot, q_ddot), axis=1)
    # independently: F = -m_a a_c - m_a g z, tau = r_c x F - I_c q-ddot axis, from the kinematics
    r_c, _, a_c = link.kinematics(t)
    force = -link.mass * a_c
    weight = np.array([0.0, 0.0, -link.mass * link.gravity])
    torque = (np.cross(r_c, force + weight)
              - link.link_inertia * q_ddot[:, None] * link.axis[None, :])
    expected = np.hstack([force / link.vehicle_mass, torque / link.inertia])
    np.testing.assert_allclose(mine, expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(link.evaluate(t), expected, rtol=0, atol=1e-12)
    # the observer's arm is the same link on the vehicle it believes in
    heavy = s.with_overrides(nominal={"mass": 1.5, "inertia": [0.02, 0.016, 0.03]})
    believed = heavy.measured_arm()
    assert believed.vehicle_mass == 1.5 and list(believed.inertia) == [0.02, 0.016, 0.03]
    assert s.with_overrides(sensor={}).measured_arm() is None       # not measured: none
    with pytest.raises(ConfigError, match=r"sensor\.joint_states: must be true or false"):
        load_scenario(CONTROLLER, sensor={"joint_states": "yes"})
    from aerial_ftc.core.scenario import parse_scenario
    with pytest.raises(ConfigError, match=r"sensor\.joint_states: is true but the scenario has "
                                          r"no arm"):
        parse_scenario({k: v for k, v in s.raw.items() if k != "arm"})


def test_a_joint_state_slower_than_the_states_gives_the_same_arm_torque():
    # an encoder at a fifth of the state rate, stamped: q-ddot over the stamps' interval, held
    # between them, so the torque the observer adds stays the arm's
    from aerial_ftc.core.observer import FaultObserver
    s = load_scenario(CONTROLLER, arm=ARM_EARLY, sensor={"joint_states": True})
    link = s.measured_arm()
    every, fifth = (FaultObserver(s.observer, PlantParams.of(s.nominal), s.dt,
                                  arms=[link]) for _ in range(2))
    t = np.arange(2600, 2800) * s.dt
    q, q_dot, _ = link.angle_rates(t)
    truth = link.evaluate(t)[:, 3:]
    y = [0.0, 0.0, 0.5] + [0.0] * 9
    worst = 0.0
    for k in range(len(t)):
        every.update(y, None, (q[k], q_dot[k], t[k]))
        j = k - k % 5                      # the latest joint state of the slow encoder
        fifth.update(y, None, (q[j], q_dot[j], t[j]))
        if k >= 10:
            np.testing.assert_allclose(every.arm_disturbance, truth[k - 1], atol=5e-3)
            worst = max(worst, np.abs(np.array(fifth.arm_disturbance) - truth[k - 1]).max())
    assert worst < 0.05 * np.abs(truth).max()


def test_the_healthy_start_learns_an_inertia_the_model_gets_wrong():
    # the vehicle has 25 % more inertia than the observer believes: u acts 0.8 times as modelled,
    # which without calibration reads as a 20 % loss of effectiveness on a healthy vehicle
    s = load_scenario(CONTROLLER, duration=4.0, faults=[], arm=None,
                      plant={"inertia": [0.0125, 0.01, 0.01875]},
                      nominal={"inertia": [0.010, 0.008, 0.015]})
    off = simulate(s.with_overrides(observer={"type": "adaptive", "calibration_s": 0.0}))
    on = simulate(s)                                             # the default: 2 s
    assert _max_rho_hat(off, 2.0)[:2].min() > 0.15
    assert _max_rho_hat(on, 2.0).max() < 0.05
    assert np.all(on.series["rho_hat"][on.t < 2.0] == 0.0)       # held at 0 while it learns


def test_the_learned_gain_is_the_ratio_of_the_believed_to_the_true_inertia():
    from aerial_ftc.core.observer import FaultObserver
    s = load_scenario(CONTROLLER, duration=2.5, faults=[], arm=None, noise=None,
                      plant={"inertia": [0.0125, 0.01, 0.012]},
                      nominal={"inertia": [0.010, 0.008, 0.015]})
    gains = []
    original = FaultObserver.update

    def update(self, *args, **kwargs):
        out = original(self, *args, **kwargs)
        gains.append(list(self.input_gain))
        return out
    FaultObserver.update = update
    try:
        simulate(s)
    finally:
        FaultObserver.update = original
    np.testing.assert_allclose(gains[-1][:2], [0.8, 0.8], atol=0.02)
    # yaw is less excited by the start (0.1 rad to turn): learned part of the way, the right way
    assert 1.1 < gains[-1][2] <= 1.25 + 0.02
    # an exact model: whatever the noise made of the gain during the start, it is 1 after it
    gains.clear()
    FaultObserver.update = update
    try:
        simulate(s.with_overrides(plant={"inertia": [0.010, 0.008, 0.015]},
                                  noise={"type": "uniform", "bound": 0.015}))
    finally:
        FaultObserver.update = original
    assert gains[-1] == [1.0, 1.0, 1.0]


def test_a_vehicle_heavier_than_modelled_still_holds_its_altitude():
    s = load_scenario(CONTROLLER, duration=4.0, faults=[], arm=None,
                      plant={"mass": 1.121 * 1.15}, nominal={"mass": 1.121})
    for kind in ("anftsm", "smc"):
        with_bias = simulate(s.with_overrides(controller={"type": kind}))
        without = simulate(s.with_overrides(controller={
            "type": kind, "position": {"bias_gain": [0.0, 0.0, 0.0]}}))
        late = with_bias.t >= 2.5
        z_err = np.abs(with_bias.series["state"][late, 2] - with_bias.series["reference"][late, 2])
        assert z_err.max() < 0.02, kind
        z_off = np.abs(without.series["state"][late, 2] - without.series["reference"][late, 2])
        assert z_off.min() > 0.03, kind               # the sag the bias estimate removes


def test_the_fault_amplification_stays_while_only_the_thrust_is_given_up():
    """A collective thrust beyond the rotors (a lost rotor's partner at lift_max, a climb asked
    too fast) is not a torque the rotors cannot give: 1/(1 - rho_hat) keeps its bound."""
    s = load_scenario(CONTROLLER, controller={"type": "anftsm"})
    heavy = PlantParams.of(PlantConfig(model="quadrotor", mass=3.0))   # hover asks 29.4 N of 28
    c = SlidingModeController(s.controller, heavy, s.dt)
    hover = [0.0, 0.0, 1.0] + [0.0] * 9
    ref = (0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    for _ in range(50):
        lifts = c.update(0.0, hover, ref, [0.6] * 3)
    assert max(lifts) == pytest.approx(s.plant.lift_max)          # all four at their limit
    assert c.desaturated and not c.torque_limited
    assert c.fault_gain == s.controller.fault_gain_max


def test_a_rotor_that_lost_half_its_lift_is_held_by_the_attitude_bias_estimate():
    """Half of rotor 1's lift lost in hover asks the pitch loop for about 150 rad/s^2 of
    constant torque, beyond what the bounded switching gain of eq. (26) gives (Gamma + D_max =
    35): without the attitude bias estimate the paper's method loses the vehicle, with it
    (default) it stays within 0.5 m, a fault during the healthy start (1 s) included."""
    hover = {"position": [-0.1, 0.5, 0.3], "attitude": [0.0, 0.0, 0.0]}
    runs, labels = [], []
    for onset in (1.0, 3.0):
        base = load_scenario(CONTROLLER, duration=7.0, arm=None, initial_state=hover,
                             faults=[{"channel": "rotor_1", "profile": "step",
                                      "schedule": [[onset, 0.5]]}])
        for gain in (None, 0.0):
            attitude = {} if gain is None else {"attitude": {"bias_gain": [gain] * 3}}
            runs.append(base.with_overrides(controller={"type": "anftsm", **attitude}))
            labels.append((onset, gain))
    for (onset, gain), m in zip(labels, simulate_batch(runs, workers=1)):
        if gain is None:
            assert m["status"] == "ok", onset
            assert m["max_deviation_m"][0] < 0.5, (onset, m["max_deviation_m"])
        else:
            assert m["status"] in ("lost", "diverged"), (onset, m["status"])


def test_the_fault_amplification_falls_while_the_mixer_saturates_and_recovers_after():
    # the attitude bias estimate off: the states below are held, not flown, and would never
    # unwind what it integrated from the far one
    s = load_scenario(CONTROLLER, controller={"type": "anftsm",
                                              "attitude": {"bias_gain": [0.0] * 3}})
    params = PlantParams.of(s.plant)
    c = SlidingModeController(s.controller, params, s.dt)
    far = [3.0, -3.0, 0.0, 0.6, -0.6, 0.5, 0.0, 0.0, 0.0, 4.0, -4.0, 2.0]   # asks beyond the rotors
    ref = (0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    for _ in range(50):
        c.update(0.0, far, ref, [0.6] * 3)
    assert c.desaturated
    assert c.fault_gain == 1.0                      # 100/s: from 3 to 1 within 20 ms
    assert c.bounded(0.6) == 0.0                    # no amplification the rotors cannot give
    hover = [0.0, 0.0, 1.0] + [0.0] * 9
    for _ in range(1000):                           # 1 s unsaturated: back up at 0.5/s
        c.update(0.0, hover, ref, [0.6] * 3)
    assert not c.desaturated
    assert 1.3 < c.fault_gain <= 1.5                # (the filters take a few steps to settle)
    with pytest.raises(ConfigError, match=r"controller\.fault_gain_drop: must be >= 0"):
        load_scenario(CONTROLLER, controller={"type": "anftsm", "fault_gain_drop": -1})


def test_a_batch_mixes_runs_with_and_without_the_arm_joint_state_as_they_run_alone():
    arm = {"model": "swinging_link", "start": 1.0, "stop": 2.0}
    s = load_scenario(CONTROLLER, duration=2.5, arm=arm, sensor={"joint_states": True},
                      observer={"type": "adaptive", "calibration_s": 0.5})
    runs = [s, s.with_overrides(seed=2, sensor={}),
            s.with_overrides(seed=3, arm={**arm, "mass": 0.12, "azimuth_deg": 10.0})]
    batch = simulate_batch(runs, workers=1, vectorize=True)
    for one, metrics in zip(runs, batch):
        alone = simulate(one).metrics
        for ch in ("roll", "pitch", "yaw"):
            np.testing.assert_allclose(metrics["fault_estimation"][ch]["rmse"],
                                       alone["fault_estimation"][ch]["rmse"], rtol=1e-9)
        np.testing.assert_allclose(metrics["rmse"]["x"], alone["rmse"]["x"], rtol=1e-9)


def test_a_yaw_dither_past_the_gate_makes_the_yaw_fault_at_hover_identifiable():
    """At hover yaw's input stays below the observer's gate and the 7 s yaw fault is never
    learned; a yaw oscillation on the reference whose peak acceleration passes the gate (0.02 rad
    at 2 Hz: 3.2 rad/s² > u_min = 2) lets the observer learn it, one below it (1 Hz) does not."""
    base = load_scenario(CONTROLLER, duration=12.0)

    def yaw_error(amplitude, hz):
        reference = {**base.raw["reference"], "oscillation": {
            "amplitude": [0.0, 0.0, 0.0, amplitude], "frequency_hz": [0.0, 0.0, 0.0, hz]}}
        r = simulate(base.with_overrides(reference=reference))
        assert r.status is Status.OK
        late = r.t >= 10.0
        return float(np.abs(r.series["rho_hat"][late, 2] - r.series["rho"][late, 2]).max())
    assert yaw_error(0.02, 2.0) < 0.05
    assert yaw_error(0.02, 1.0) > 0.14          # below the gate: rho_hat stays 0 (rho = 0.15)


def test_the_high_band_check_runs_the_same_in_a_batch():
    s = load_scenario(CONTROLLER, duration=3.5, observer={"type": "adaptive",
                                                          "band_check_hz": 20.0})
    runs = [s.with_overrides(seed=k) for k in (1, 2)]
    batched_runs = simulate_batch(runs, vectorize=True)
    for alone, batched in zip((simulate(r).metrics for r in runs), batched_runs):
        for channel in ("roll", "pitch"):
            assert batched["fault_estimation"][channel]["rmse"] == pytest.approx(
                alone["fault_estimation"][channel]["rmse"], rel=1e-9)


# --------------------------------------------------------------------------- measurement delay

def _late_light_vehicle(**controller):
    """40 ms of motor lag, 10 ms of measurement delay and 25 % less inertia than the controller
    believes (its gains 1.33x what they were tuned for): past the attitude loop's phase margin
    unless it predicts the attitude over the delay (found by a sweep, docs/method.md)."""
    inertia = [0.010, 0.008, 0.015]
    nominal = {"inertia": inertia, "motor_tau": 0.04, "drag": [0.1] * 3}
    return load_scenario(CONTROLLER, duration=6.0, faults=[], arm=None,
                         plant={**nominal, "inertia": [0.75 * v for v in inertia]},
                         nominal=nominal, sensor={"delay_s": 0.01},
                         controller={"type": "anftsm", **controller})


def test_the_attitude_predicted_over_the_measurement_delay_keeps_a_lagging_vehicle_flying():
    predicted = simulate(_late_light_vehicle().with_overrides(duration=4.5))
    unpredicted = simulate(_late_light_vehicle(measurement_delay_s=0.0).with_overrides(
        duration=4.5))
    assert predicted.status.value == "ok"
    assert predicted.metrics["saturation_fraction"] < 0.02
    assert max(predicted.metrics["settling_time_s"][c] for c in "xyz") < 2.5
    late = predicted.t > 3.0
    assert np.abs(predicted.series["state"][late, 3:5]).max() < 0.03      # no limit cycle
    # told nothing, the same controller limit-cycles into its rotors' limits (with the paper's
    # fault and arm in a 16 s run: lost, docs/method.md)
    assert unpredicted.metrics["saturation_fraction"] > 0.2
    assert np.abs(unpredicted.series["state"][late, 3:5]).max() > 0.1
    # the prediction in a batch, through the approach (most of its work): as the single run
    short = _late_light_vehicle().with_overrides(duration=2.0)
    alone = simulate(short)
    batch = simulate_batch([short, short.with_overrides(seed=3)], workers=1, vectorize=True)
    assert batch[0]["settling_time_s"] == alone.metrics["settling_time_s"]
    np.testing.assert_allclose(batch[0]["rmse"]["roll"], alone.metrics["rmse"]["roll"],
                               rtol=1e-12)


def test_the_attitude_predictor_integrates_the_lagged_accelerations_over_the_delay():
    from aerial_ftc.core.cascade import AttitudePredictor
    dt, n, tau, accel = 0.001, 10, 0.04, 3.0
    predictor = AttitudePredictor(n, dt, tau)
    angles, rates = (0.1, -0.2, 0.3), (1.0, 0.0, -1.0)
    assert predictor(angles, rates) == (angles, rates)      # nothing asked yet: as measured
    for _ in range(n + 5):                                  # older asks have left the window
        predictor.asked((accel, -accel, 0.0))
    # the first ask acts at once, then the lag: a_k = accel (all equal), so exact here
    (roll, pitch, yaw), (p, q, r) = predictor(angles, rates)
    assert p == pytest.approx(1.0 + n * dt * accel) and q == pytest.approx(-n * dt * accel)
    assert roll == pytest.approx(0.1 + n * dt * 1.0 + dt * dt * accel * n * (n - 1) / 2)
    assert (yaw, r) == (pytest.approx(0.3 - n * dt), -1.0)
    # a step of the ask: the acting acceleration closes 1 - exp(-dt/tau) of the gap a step
    predictor.asked((0.0, 0.0, 0.0))
    follow = 1.0 - math.exp(-dt / tau)
    assert predictor.history[-1][0] == pytest.approx(accel * (1.0 - follow), rel=1e-12)
    batch = AttitudePredictor(n, dt, np.array([0.0, tau]))
    np.testing.assert_allclose(batch.follow, [1.0, follow])


def test_a_measurement_delay_the_controller_is_told_is_checked():
    with pytest.raises(ConfigError, match=r"controller\.measurement_delay_s"):
        load_scenario(CONTROLLER, controller={"type": "anftsm", "measurement_delay_s": -0.01})
    s = load_scenario(CONTROLLER, duration=0.1)
    with pytest.raises(ConfigError, match="measurement_delay_s: must be the same"):
        simulate_batch([s.with_overrides(controller={"type": "anftsm",
                                                     "measurement_delay_s": 0.01}), s],
                       workers=1)
