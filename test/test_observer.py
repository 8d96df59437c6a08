"""The fault observer of eq. (7)-(10) and the [40] baseline: eq. (8), convergence, bounds."""

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from aerial_ftc.core.backend import SCALAR
from aerial_ftc.core.config import ConfigError
from aerial_ftc.core.model import Mixer, PlantConfig, PlantParams, QuadrotorPlant
from aerial_ftc.core.observer import OBSERVER_DEFAULTS, FaultObserver, eq8_residual, parse_observer

#: the shipped scenarios
SCENARIOS = Path(__file__).resolve().parents[1] / "config" / "scenarios"
#: s, how long after a restart the band settles it, as shipped
RESETTLE = OBSERVER_DEFAULTS["adaptive"]["band_resettle_s"]

H = np.array(OBSERVER_DEFAULTS["adaptive"]["H"], float)
PARAMS = PlantParams.of(PlantConfig())


def test_eq8_holds_for_the_printed_numbers_within_5_percent():
    # (A - HC)^T P + P (A - HC) + PP/o + o chi^2 I = -Q with P = 15.07 I, Q = I, o = 1.6, chi = 3.8
    residual = eq8_residual(H, 15.07, 1.0, 1.6, 3.8)
    assert np.abs(residual).max() <= 0.05
    np.testing.assert_allclose(np.diag(residual), -0.027, atol=0.002)   # LHS = -1.027 I
    # and G = B^T P: g_i e_y = 15.07 * (rate error of channel i)
    b = np.zeros((6, 3))
    b[3:] = np.eye(3)
    np.testing.assert_array_equal(b.T @ (15.07 * np.eye(6)),
                                  np.hstack([np.zeros((3, 3)), 15.07 * np.eye(3)]))


def observe(kind, rho_true, seconds=6.0, noise=0.0, amplitude=6.0, seed=0, **overrides):
    """Quadrotor at hover with sinusoidal roll/pitch/yaw excitation (no controller), a constant
    fault rho_true from the start, the observer fed the (noisy) state and the commanded
    accelerations. No healthy start (calibration_s 0) unless asked: the fault is there from
    t = 0, which a calibration would take for the vehicle's own gain."""
    dt = 0.001
    plant = QuadrotorPlant(PARAMS, dt, SCALAR)
    mixer = Mixer(PARAMS, SCALAR)
    if kind == "adaptive":
        overrides = {"calibration_s": 0.0, **overrides}
    cfg = parse_observer({"type": kind, **overrides}, "observer")
    obs = FaultObserver(cfg, PARAMS, dt)
    rng = np.random.default_rng(seed)
    x = plant.from_output([0.0, 0.0, 1.0] + [0.0] * 9)
    lifts, hist = None, []
    for k in range(int(seconds / dt)):
        t = k * dt
        u = (amplitude * math.sin(2 * math.pi * 1.0 * t),
             amplitude * math.sin(2 * math.pi * 1.3 * t),
             0.5 * amplitude * math.sin(2 * math.pi * 0.7 * t))
        y = plant.output(x)
        y = [v + n for v, n in zip(y, rng.uniform(-noise, noise, 12))] if noise else y
        rho_hat, d_hat = obs.update(y, lifts)      # the command that acted over the last step
        hist.append(list(rho_hat))
        lifts, _ = mixer.allocate(PARAMS.mass * PARAMS.gravity, *u)
        x = plant.step(x, plant.held_inputs(lifts, rho_true, [0.0] * 6))
    return np.array(hist)


@pytest.mark.parametrize("kind", ["adaptive", "baseline"])
def test_rho_hat_converges_to_a_constant_fault_under_excitation(kind):
    rho = [0.3, 0.0, 0.2]
    hist = observe(kind, rho)
    np.testing.assert_allclose(hist[-1000:].mean(axis=0), rho, atol=0.01)
    assert np.abs(hist[-1000:] - rho).max() < 0.03


def test_rho_hat_converges_under_the_paper_noise():
    rho = [0.3, 0.0, 0.2]
    hist = observe("adaptive", rho, seconds=8.0, noise=0.015, seed=3)
    np.testing.assert_allclose(hist[-2000:].mean(axis=0), rho, atol=0.03)


def test_projection_keeps_one_over_one_minus_rho_hat_bounded():
    # a fault far beyond what the projection allows, and huge excitation: rho_hat stops at rho_max
    cfg = parse_observer({"type": "adaptive", "rho_max": 0.8}, "observer")
    hist = observe("adaptive", [0.97, 0.97, 0.97], amplitude=40.0, rho_max=0.8)
    assert hist.max() <= cfg.rho_max and hist.min() >= 0.0
    assert (1.0 / (1.0 - hist)).max() <= 1.0 / (1.0 - 0.8) + 1e-12
    assert hist[-1].tolist() == pytest.approx([0.8, 0.8, 0.8])


def test_a_fault_present_from_the_start_is_taken_for_the_vehicle_by_the_calibration():
    # the documented assumption of calibration_s: the start is healthy. A fault already there is
    # learned as the input's gain, and rho_hat, held at 0 meanwhile, stays near 0 after it
    hist = observe("adaptive", [0.3, 0.0, 0.2], calibration_s=2.0)
    assert np.all(hist[:2000] == 0.0)
    assert np.abs(hist[3000:]).max() < 0.05


def test_adaptation_is_gated_at_hover():
    # no excitation: |u| stays below u_min, so rho_hat does not move, whatever the noise does
    hist = observe("adaptive", [0.5, 0.5, 0.5], amplitude=0.0, noise=0.015, seed=1)
    assert np.abs(hist).max() == 0.0


@pytest.mark.parametrize("section, message", [
    ({"rho_max": 1.0}, r"observer\.rho_max: must be < 1"),
    ({"alpha": 0.0}, r"observer\.alpha: must be > 0"),
    ({"H": np.eye(6).tolist()}, r"observer\.H: with this P, o and chi, eq\. \(8\) has no Q > 0"),
    ({"H": [[1.0] * 6] * 6}, r"observer\.H: may couple a channel's angle and rate only"),
    ({"u_min": -1.0}, r"observer\.u_min\[0\]: must be >= 0"),
    ({"nu": 3.0, "type": "baseline"}, r"observer\.nu: unknown key"),
    ({"band_channels": ["roll", "z"]}, r"observer\.band_channels\[1\]: .*roll, pitch, yaw"),
    ({"band_channels": "roll"}, r"observer\.band_channels: .*list"),
])
def test_bad_observer_parameters_are_refused(section, message):
    with pytest.raises(ConfigError, match=message):
        parse_observer({"type": "adaptive", **section}, "observer")


def test_the_observer_says_how_much_its_estimate_can_be_trusted():
    """Excited past the gate the channel is identifiable (confidence near 1); at hover it is not
    (confidence near 0), whatever rho_hat then shows."""
    def confidence(amplitude):
        dt = 0.001
        plant = QuadrotorPlant(PARAMS, dt, SCALAR)
        mixer = Mixer(PARAMS, SCALAR)
        obs = FaultObserver(parse_observer({"type": "adaptive"}, "observer"), PARAMS, dt)
        x, lifts = plant.from_output([0.0, 0.0, 1.0] + [0.0] * 9), None
        for k in range(3000):
            t = k * dt
            u = (amplitude * math.sin(2 * math.pi * t), amplitude * math.cos(2 * math.pi * t), 0.0)
            obs.update(plant.output(x), lifts)
            lifts, _ = mixer.allocate(PARAMS.mass * PARAMS.gravity, *u)
            x = plant.step(x, plant.held_inputs(lifts, [0.0] * 3, [0.0] * 6))
        return obs.confidence
    excited, hover = confidence(8.0), confidence(0.5)
    assert min(excited[:2]) > 0.7 and excited[2] < 0.05        # yaw never excited
    assert max(hover) < 0.05


def test_a_damping_the_observer_is_told_of_is_not_read_as_a_disturbance():
    # a roll rate decaying as w' = -D w (rotor drag at the hubs), no input: told of D the
    # observer's model follows it; not told, d-hat has to explain the deceleration
    d, dt = 1.5, 0.001
    told, blind = (FaultObserver(parse_observer({"type": "adaptive", "calibration_s": 0.0,
                                                 "rate_damping": [damping, 0.0, 0.0]},
                                                "observer"), PARAMS, dt)
                   for damping in (d, 0.0))
    for k in range(1000):
        p = 1.0 * math.exp(-d * k * dt)
        y = [0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, p, 0.0, 0.0]   # level: rates = body
        told.update(y, None)
        blind.update(y, None)
    assert blind.d_hat[0] < -0.1                  # the deceleration, read as a disturbance
    assert abs(told.d_hat[0]) < abs(blind.d_hat[0]) / 3


@pytest.mark.parametrize("lift_share", [0.4, 1.6])
def test_the_told_damping_scales_with_the_speeds_of_the_rotors_that_damp_the_axis(lift_share):
    # rotor drag at the hubs (RotorPy's H = -k w v) damps roll by rotors 2 and 4 in proportion to
    # their speed sqrt(L / k): with the rotors at lift_share x hover, told D at hover, the
    # observer's model is that of a constant damping D sqrt(lift_share); taken as constant, D
    # is the wrong damping and d-hat has to explain the difference
    d, dt = 1.5, 0.001
    scale = math.sqrt(lift_share)
    lifts = [lift_share * PARAMS.hover_lift] * 4                       # u4 = u5 = u6 = 0

    def observer(damping, scaling):
        return FaultObserver(parse_observer(
            {"type": "adaptive", "calibration_s": 0.0, "rate_damping": [damping, 0.0, 0.0],
             "rate_damping_scaling": scaling}, "observer"), PARAMS, dt)
    scaled, constant = observer(d, "rotor_speed"), observer(d, "constant")
    exact = observer(d * scale, "constant")
    for k in range(1000):
        p = math.exp(-d * scale * k * dt)
        y = [0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, p, 0.0, 0.0]   # level: rates = body
        for obs in (scaled, constant, exact):
            obs.update(y, lifts)
    assert scaled.d_hat[0] == pytest.approx(exact.d_hat[0], abs=1e-9)
    assert scaled.x_hat[1][0] == pytest.approx(exact.x_hat[1][0], abs=1e-12)
    # constant: the model decays faster (0.4) or slower (1.6) than the rate; d-hat makes it up
    gap = constant.d_hat[0] - exact.d_hat[0]
    assert abs(gap) > 0.05 and (gap > 0) == (lift_share < 1.0)


def test_a_damping_scaling_that_is_neither_rotor_speed_nor_constant_is_refused():
    with pytest.raises(ConfigError, match="rate_damping_scaling"):
        parse_observer({"type": "adaptive", "rate_damping_scaling": "thrust"}, "observer")


def test_without_a_told_damping_the_observer_takes_the_nominal_models():
    # RotorPy's rotor drag damps the rotation (rotorpy_plant.rate_damping of the nominal drag),
    # the quadrotor plant's drag acts at the centre of mass and damps none; a told value wins
    from aerial_ftc.core.observer import make_observer
    from aerial_ftc.core.rotorpy_plant import rate_damping
    adaptive = parse_observer({"type": "adaptive"}, "observer")
    assert adaptive.rate_damping is None
    for drag in ((0.1, 0.1, 0.1), (0.2, 0.0, 0.05)):
        nominal = PlantParams.of(PlantConfig(model="rotorpy", drag=drag))
        obs = make_observer([adaptive], nominal, 0.001, "rotorpy")
        assert obs.damped and tuple(obs.rate_damping) == rate_damping(nominal)
        assert not make_observer([adaptive], PlantParams.of(PlantConfig(drag=drag)), 0.001,
                                 "quadrotor").damped
    assert not make_observer([adaptive], PlantParams.of(PlantConfig(model="rotorpy")), 0.001,
                             "rotorpy").damped              # no drag, no damping
    told = parse_observer({"type": "adaptive", "rate_damping": [0.5, 0.0, 0.0]}, "observer")
    obs = make_observer([told], PlantParams.of(PlantConfig(model="rotorpy", drag=(0.1,) * 3)),
                        0.001, "rotorpy")
    assert tuple(obs.rate_damping) == (0.5, 0.0, 0.0)


def test_the_baseline_observer_has_no_damping_to_take_from_the_nominal_model():
    # [40]'s observer has no rate_damping: make_observer builds it on RotorPy with drag as is
    from aerial_ftc.core.observer import make_observer
    baseline = parse_observer({"type": "baseline"}, "observer")
    for model in ("quadrotor", "rotorpy"):
        obs = make_observer([baseline], PlantParams.of(PlantConfig(model=model, drag=(0.1,) * 3)),
                            0.001, model)
        assert not obs.damped and not obs.estimate_disturbance


def test_the_input_gain_the_healthy_start_learned_applies_to_the_told_damping():
    # a vehicle whose inertia is 3/4 of the nominal: its inputs act 4/3 as modelled (what the
    # healthy start learns), and so does the rotor drag's torque: the told damping, a torque over
    # the nominal inertia, is 4/3 times as fast as told
    d, dt, gain = 1.5, 0.001, 4.0 / 3.0
    lifts = [PARAMS.hover_lift] * 4

    def observer(damping, calibration_s):
        return FaultObserver(parse_observer(
            {"type": "adaptive", "calibration_s": calibration_s,
             "rate_damping": [damping, 0.0, 0.0]}, "observer"), PARAMS, dt)
    learned, exact = observer(d, 0.001), observer(d * gain, 0.0)
    learned.update([0.0, 0.0, 1.0] + [0.0] * 9, lifts)       # the healthy start's one sample
    learned.update([0.0, 0.0, 1.0] + [0.0] * 9, lifts)
    learned.input_gain = [gain, 1.0, 1.0]                    # as if learned
    exact.update([0.0, 0.0, 1.0] + [0.0] * 9, lifts)
    exact.update([0.0, 0.0, 1.0] + [0.0] * 9, lifts)
    for k in range(1000):
        p = math.exp(-d * gain * k * dt)
        y = [0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, p, 0.0, 0.0]
        learned.update(y, lifts)
        exact.update(y, lifts)
    assert learned.x_hat[1][0] == pytest.approx(exact.x_hat[1][0], abs=1e-12)
    assert learned.d_hat[0] == pytest.approx(exact.d_hat[0], abs=1e-9)


def band_check_fed(rho, chatter, seconds=3.0, seed=4):
    """A BandCheck fed w' = (1 - rho) u + d, exactly integrated: u a slow swing that follows the
    disturbance d (a step and a 1 Hz swing, as the arm's torque compensated) plus, where
    ``chatter``, a switching of +-chatter rad/s^2 that flips sign every 10 ms on average (a
    sliding mode's, answering noise); the noise of the paper on the rates."""
    from aerial_ftc.core.observer import BandCheck
    dt, rng = 0.001, np.random.default_rng(seed)
    band = BandCheck(SCALAR, dt, 20.0, 0.5, RESETTLE, 0.05, (0.08, 0.08, 0.08), 0.0)
    w, sign, lows, highs = np.zeros(3), np.ones(3), [], []
    for k in range(int(seconds / dt)):
        t = k * dt
        d = (1.0 if t > 1.0 else 0.0) + math.sin(2 * math.pi * t)
        sign = np.where(rng.random(3) < 0.1, -sign, sign)
        u = -d / (1.0 - rho) + chatter * sign
        w = w + dt * ((1.0 - rho) * u + d)
        band.update(list(w + rng.uniform(-0.015, 0.015, 3)), list(u), [0.0] * 3)
        bounds = band.bounds()
        if bounds is not None:
            lows.append(bounds[0]), highs.append(bounds[1])
    return np.array(lows), np.array(highs)


@pytest.mark.parametrize("rho", [0.15, 0.4])
def test_the_high_band_tells_the_loss_of_effectiveness_apart_from_a_compensated_disturbance(rho):
    # u moves with the compensated d, so a regression of the whole band reads d as a loss; the
    # band check's estimate, from the switching, follows rho and not d: within 0.1 from 0.5 s
    # after d's step on (the step itself leaks into the high band), its band informative
    low, high = band_check_fed(rho, chatter=3.0)
    after = slice(1500 - 150, None)         # bounds start after the 150-sample warm-up
    assert np.all(np.isfinite(low[after])) and np.all(high[after] - low[after] < 0.2)
    assert np.abs(0.5 * (low[after] + high[after]) - rho).max() < 0.1


def test_without_a_fast_part_of_the_input_the_band_is_open():
    # no switching: nothing in the high band tells rho, so the band does not hold rho-hat
    low, high = band_check_fed(0.15, chatter=0.0)
    assert np.all(np.isinf(low)) and np.all(np.isinf(high))


def test_the_band_check_is_the_default_on_a_plant_of_rotor_lifts_only():
    # the decoupled plant is eq. (5) as printed, its model exact: the paper's reproduction runs
    # eq. (9) alone there; on a plant of rotor lifts the check holds roll and pitch by default
    lifts = parse_observer({"type": "adaptive"}, "observer", "quadrotor")
    assert lifts.band_check_hz == 20.0 and lifts.band_channels == ("roll", "pitch")
    assert parse_observer({"type": "adaptive"}, "observer", "decoupled").band_check_hz == 0.0
    told = parse_observer({"type": "adaptive", "band_check_hz": 0.0}, "observer", "quadrotor")
    assert told.band_check_hz == 0.0


def band_fed(rho_of_t, d_of_t, informative=(0.08, 0.08, 0.08), seconds=3.0, seed=4,
             resettle=RESETTLE, hold=0.0):
    """band_check_fed's vehicle with the defaults' window (1 s) and width, rho and the extra
    disturbance functions of time: per step the bounds (None in the warm-up) and the long
    window's weight (its samples since the last restart, discounted). ``hold`` 1: the band
    before a restart until it settles (band_holds_restart)."""
    from aerial_ftc.core.observer import BandCheck
    dt, rng = 0.001, np.random.default_rng(seed)
    band = BandCheck(SCALAR, dt, 20.0, 1.0, resettle, 0.04, informative, 0.0, hold)
    w, sign, bounds, weight = np.zeros(3), np.ones(3), [], []
    for k in range(int(seconds / dt)):
        t, rho = k * dt, rho_of_t(k * dt)
        d = d_of_t(t) + math.sin(2 * math.pi * t)
        sign = np.where(rng.random(3) < 0.1, -sign, sign)
        u = -d / (1.0 - rho) + 3.0 * sign
        w = w + dt * ((1.0 - rho) * u + d)
        band.update(list(w + rng.uniform(-0.015, 0.015, 3)), list(u), [0.0] * 3)
        bounds.append(band.bounds())
        weight.append(float(band.sums[0][3][0]))
    return bounds, np.array(weight)


def restarts(weight):
    """The steps where the long window started again (its weight fell by half or more)."""
    return np.flatnonzero(weight[1:] < 0.5 * weight[:-1]) + 1


def centre(bounds, start):
    """The roll band's centre per step from ``start``, where it is closed."""
    return np.array([0.5 * (b[0][0] + b[1][0]) for b in bounds[start:] if np.isfinite(b[0][0])])


def test_only_the_channels_asked_for_are_checked_and_each_as_if_alone():
    # the three channels equally excited: a channel not checked has its band open, one checked
    # has it closed; roll's band does not depend on which others are checked
    all_three, _ = band_fed(lambda t: 0.15, lambda t: 0.0)
    roll_pitch, _ = band_fed(lambda t: 0.15, lambda t: 0.0, informative=(0.08, 0.08, 0.0))
    roll_only, _ = band_fed(lambda t: 0.15, lambda t: 0.0, informative=(0.08, 0.0, 0.0))
    after = [k for k, b in enumerate(all_three) if b is not None][500:]
    assert len(after) > 2000

    def closed(bounds, channel):
        return np.isfinite([(bounds[k][0][channel], bounds[k][1][channel]) for k in after])

    assert np.all(closed(all_three, 2)) and np.all(closed(roll_pitch, 1))
    assert not np.any(closed(roll_pitch, 2)) and not np.any(closed(roll_only, 1))
    assert not np.any(closed(roll_only, 2))
    for k in after:
        assert roll_only[k][0][0] == roll_pitch[k][0][0] == all_three[k][0][0]
        assert roll_only[k][1][0] == roll_pitch[k][1][0] == all_three[k][1][0]


def test_a_brief_leak_into_the_band_does_not_restart_its_window_and_a_lasting_loss_does(
        monkeypatch):
    import aerial_ftc.core.observer as observer
    # a disturbance's 10 ms burst, answered at once by u, leaks into the high band: the short
    # window parts from the long one for less than BAND_CONFIRM_S, so the long window keeps its
    # samples and its estimate, within 0.05 of rho throughout
    def burst(t):
        return 3.0 if 2.0 < t < 2.01 else 0.0
    bounds, weight = band_fed(lambda t: 0.15, burst)
    assert len(restarts(weight)) == 0 and weight[-1] > 900
    assert np.abs(centre(bounds, 500) - 0.15).max() < 0.05
    # where every sample apart counts as a change (the check before BAND_CONFIRM_S), the same
    # burst restarts the window from the short one's burst-pulled estimate
    # (every restart final: band_resettle_s 0, which would undo it)
    monkeypatch.setattr(observer, "BAND_CONFIRM_S", 0.0)
    bounds, weight = band_fed(lambda t: 0.15, burst, resettle=0.0)
    assert len(restarts(weight)) >= 1 and np.abs(centre(bounds, 500) - 0.15).max() > 0.1
    monkeypatch.undo()
    # a step of rho lasts: the window starts again within 0.2 s and follows it, within 0.05
    # from 0.3 s after the step (the issue asks rho-hat within 0.05 from 0.5 s)
    bounds, weight = band_fed(lambda t: 0.15 if t < 2.0 else 0.4, lambda t: 0.0)
    assert 2000 < restarts(weight)[0] < 2200
    assert np.abs(centre(bounds, 2300) - 0.4).max() < 0.05


def test_a_restart_of_the_band_is_settled_by_the_samples_after_it():
    """band_resettle_s after a restart of the band's window, the samples since decide. rho steps
    0.5 -> 0.2 at 2 s and the loop answers with a 30 ms burst of input (the controller's
    reaction): the restart took the burst from the short window, samples whose filters' memory
    spans both losses; the samples since tell the new loss, so the window keeps them alone.
    A burst with no change of rho that lasted past the confirmation restarted the window from
    its burst-pulled short one: the samples since tell the loss as before, so the restart is
    undone, the window the one before with the samples since."""
    for bad in (0.01, -1.0, 2.0):
        with pytest.raises(ConfigError, match=r"observer\.band_resettle_s: must be"):
            parse_observer({"type": "adaptive", "band_resettle_s": bad}, "observer")
    worst = {}
    for resettle in (RESETTLE, 0.0):
        bounds, _ = band_fed(lambda t: 0.5 if t < 2.0 else 0.2,
                             lambda t: 5.0 if 2.0 < t < 2.03 else 0.0, resettle=resettle)
        worst["step", resettle] = float(np.abs(centre(bounds, 2300) - 0.2).max())
        bounds, weight = band_fed(lambda t: 0.15, lambda t: 10.0 if 2.0 < t < 2.01 else 0.0,
                                  resettle=resettle)
        assert len(restarts(weight)) == 1                  # the burst restarted the window
        worst["leak", resettle] = float(np.abs(centre(bounds, 2300) - 0.15).max())
    # measured from 0.3 s after: step 0.107 against 0.197, leak 0.046 against 0.088
    assert worst["step", RESETTLE] < 0.6 * worst["step", 0.0], worst
    assert worst["leak", RESETTLE] < 0.6 * worst["leak", 0.0], worst


def test_the_band_before_a_restart_holds_until_the_restart_settles():
    """band_holds_restart: a leak that lasts past the confirmation restarts the band's window
    from the short one, whose estimate is uncertain and pulled by the leak: without the hold the
    band opens, or centres off the loss, until the restart settles (rho-hat free to follow eq. 9,
    which reads the leak as a loss: 0.23 on pitch behind 40 ms of motor lag). With it, the band
    before the restart holds wherever the new estimate is not apart from it (by BAND_CHANGE_STD
    std of the two) or the new one is not informative (its std past band_informative: open, as
    behind 40 ms of lag at the arm's start 3 s after take-off). Once settled the two are the
    same, and a true step is followed as without the hold from 0.3 s after it."""
    def burst(t):
        return 5.0 if 2.0 < t < 2.01 else 0.0
    runs = {hold: band_fed(lambda t: 0.15, burst, hold=hold) for hold in (0.0, 1.0)}
    k = restarts(runs[0.0][1])[0]
    assert list(restarts(runs[1.0][1])) == [k]     # the hold moves the band, not the window
    settled = k + round(RESETTLE / 0.001)

    def opened_and_off(bounds):
        closed = [b for b in bounds[k:settled] if np.isfinite(b[1][0])]
        return (settled - k - len(closed),
                max(abs(0.5 * (b[0][0] + b[1][0]) - 0.15) for b in closed))
    # measured: open 48 samples, off by up to 0.135; held: open 0, off by 0.039
    opened, off = opened_and_off(runs[0.0][0])
    assert opened > 30 and off > 0.1
    opened, off = opened_and_off(runs[1.0][0])
    assert opened < 15 and off < 0.05
    assert runs[0.0][0][settled + 1:] == runs[1.0][0][settled + 1:]
    # a true step: held only while its estimate is not yet apart, or not yet informative
    # (the band within 0.05 of it 0.16 s after on seed 4, 0.11 s without the hold), the same from
    # 0.3 s after it
    for seed in (4, 1, 6):
        worst = [float(np.abs(centre(band_fed(lambda t: 0.15 if t < 2.0 else 0.4,
                                               lambda t: 0.0, seed=seed, hold=hold)[0], 2300)
                                 - 0.4).max()) for hold in (0.0, 1.0)]
        assert worst[1] <= worst[0] + 1e-9 and worst[1] < 0.06, (seed, worst)


def test_a_burst_of_high_leverage_samples_pulls_the_band_less_than_its_weight(monkeypatch):
    # a larger burst lasts past the confirmation and restarts the window: the samples it leaves
    # in the short window weigh at most BAND_LEVERAGE times the mean, so the band's centre is
    # pulled off rho by less than half as much as with every sample weighing its hu^2
    import aerial_ftc.core.observer as observer
    def burst(t):
        return 10.0 if 2.0 < t < 2.01 else 0.0
    bounded = np.abs(centre(band_fed(lambda t: 0.15, burst)[0], 500) - 0.15).max()
    monkeypatch.setattr(observer, "BAND_LEVERAGE", np.inf)
    unbounded = np.abs(centre(band_fed(lambda t: 0.15, burst)[0], 500) - 0.15).max()
    assert bounded < 0.3 and unbounded > 0.5


def paper_observer_roll(observer=None, seed=9, duration=15.0):
    """paper_observer.yaml's roll steps (5 s, 10 s), the observer as shipped but for
    ``observer``'s keys: (the scenario, the worst |rho_hat - rho| from 0.5 s after each step)."""
    from aerial_ftc.core.metrics import estimation_after_steps
    from aerial_ftc.core.scenario import load_scenario
    from aerial_ftc.core.simulate import simulate
    path = SCENARIOS / "paper_observer.yaml"
    s = load_scenario(path, seed=seed, duration=duration,
                      **({"observer": {"type": "adaptive", **observer}} if observer else {}))
    r = simulate(s)
    est = estimation_after_steps(s.dt, r.series["rho"], r.series["rho_hat"], rmse_from_s=6.0)
    assert est["roll"]["step_times_s"] == pytest.approx([5.0, 10.0])
    return s, est["roll"]["worst_after_settle"]


def test_where_the_band_holds_rho_hat_back_d_hat_does_not_take_the_loss_up():
    # seed 9 (the worst of seeds 1-12 before): at the 10 s step the band keeps rho-hat near the
    # old loss until the change is confirmed; had eq. (10) taken the innovation up as d
    # meanwhile, rho-hat would overshoot once let go and be 0.054 off 0.5 s after the step.
    # Holding d-hat's step where the band held rho-hat's keeps it within the 0.05
    s, worst = paper_observer_roll()
    assert s.observer.band_check_hz > 0 and s.observer.band_holds_d_hat   # the defaults
    assert worst <= 0.05


def test_band_holds_d_hat_is_a_boolean_and_false_lets_d_hat_take_the_loss_up():
    """A band that holds roll's rho-hat at 0 through paper_observer's 50 % loss from 5 s: with
    band_holds_d_hat, d-hat's roll takes no step on the samples held (only on those where eq. 9
    would go below 0), and moves about a quarter as far as without it, where it takes the
    loss up as a disturbance (measured: 1.44 against 5.27 rad/s^2)."""
    from aerial_ftc.core.observer import make_observer
    from aerial_ftc.core.scenario import load_scenario
    from aerial_ftc.core.simulate import simulate
    with pytest.raises(ConfigError, match=r"observer\.band_holds_d_hat: must be true or false"):
        parse_observer({"type": "adaptive", "band_holds_d_hat": 1}, "observer")
    path = SCENARIOS / "paper_observer.yaml"
    s = load_scenario(path, seed=9, duration=6.0)
    run = simulate(s)
    states, commands = run.series["state"], run.series["command"]
    moved = {}
    for hold in (True, False):
        obs = make_observer([replace(s.observer, band_holds_d_hat=hold)],
                            PlantParams.of(s.nominal), s.dt, s.plant.model)
        d_roll = []
        for k in range(len(states)):
            obs.update(states[k], commands[k - 1] if k else None)
            if obs.band.bounds() is not None:       # roll's band: 0 alone, from now on
                low, high = obs.band.bounds()
                obs.band.bounds = (lambda low=low, high=high:
                                   ([0.0, *low[1:]], [0.0, *high[1:]]))
            d_roll.append(obs.d_hat[0])
        after = np.array(d_roll[int(5.0 / s.dt):])
        assert max(abs(v) for v in obs.rho_hat[:1]) == 0.0        # held at 0 throughout
        moved[hold] = float(np.abs(after - after[0]).max())
    assert moved[True] < 0.4 * moved[False], moved


def test_measurement_delay_s_is_validated_and_defaults_to_the_scenarios_delay():
    for bad, why in ((-0.001, ">= 0"), (2.0, "<= 1"), ("x", "a number")):
        with pytest.raises(ConfigError, match=rf"observer\.measurement_delay_s: .*{why}"):
            parse_observer({"type": "adaptive", "measurement_delay_s": bad}, "observer")
    from aerial_ftc.core.observer import make_observer
    params = PlantParams.of(PlantConfig())
    told = parse_observer({"type": "adaptive", "measurement_delay_s": 0.0025}, "observer")
    untold = parse_observer({"type": "adaptive"}, "observer")
    assert untold.measurement_delay_s is None
    # (n + f) periods: the commands n + 1 and n periods back, weighed f and 1 - f
    obs = make_observer([told], params, 0.001, "quadrotor")
    assert (obs.delay_steps, obs.delay_share) == (2, pytest.approx(0.5))
    obs = make_observer([untold], params, 0.001, "quadrotor", delays=[0.004])
    assert (obs.delay_steps, obs.delay_share, obs.delayed) == (4, pytest.approx(0.0), True)
    assert not make_observer([untold], params, 0.001, "quadrotor").delayed
    with pytest.raises(ConfigError, match="measurement_delay_s: must be the same"):
        make_observer([untold, untold], PlantParams.of_runs([PlantConfig()] * 2, batch=True),
                      0.001, "quadrotor", delays=[0.0, 0.002])


def test_the_delayed_command_is_the_mean_of_those_that_acted_over_the_measured_step():
    from aerial_ftc.core.observer import make_observer
    obs = make_observer([parse_observer({"type": "adaptive", "measurement_delay_s": 0.0013},
                                        "observer")], PlantParams.of(PlantConfig()), 0.001,
                        "quadrotor")
    commands = [[float(k + i) for i in range(4)] for k in range(5)]
    seen = [obs._delayed(c) for c in commands]
    assert seen[0] == commands[0] and seen[1] == commands[0]    # the oldest known before
    for k in range(2, 5):       # 1.3 periods: 0.3 of the command 2 back, 0.7 of the one 1 back
        assert seen[k] == pytest.approx([0.3 * a + 0.7 * b for a, b in
                                         zip(commands[k - 2], commands[k - 1])])


def test_a_measurement_told_late_is_no_false_fault():
    """paper_controller with no fault, its measurement 5 ms late (sensor.delay_s): told of it
    (the default), the observer steps eq. (7) with the commands that acted over the measured
    interval and rho-hat stays below 0.05 after the 2 s start; stepping with the last command,
    as if the measurement were current, reads the lag as a loss (0.16 on roll, seed 3)."""
    from aerial_ftc.core.scenario import load_scenario
    from aerial_ftc.core.simulate import simulate
    path = SCENARIOS / "paper_controller.yaml"
    s = load_scenario(path, seed=3, duration=6.0, faults=[], sensor={"delay_s": 0.005})
    worst = {}
    for told in (None, 0.0):
        run = simulate(s.with_overrides(observer={"type": "adaptive", "measurement_delay_s": told}
                                        if told is not None else {"type": "adaptive"}))
        worst[told] = float(np.abs(run.series["rho_hat"][int(2.0 / s.dt):]).max())
    assert worst[None] < 0.05 and worst[0.0] > 0.1, worst


def test_after_a_gap_restart_starts_eq7_again_and_keeps_the_estimates():
    """States left out for 0.2 s while the vehicle turns (the start's attitude transient of
    paper_controller, seed 3): stepping eq. (7) on across the gap reads the whole gap's motion as
    one step's innovation, d-hat jumps past 0.5 rad/s^2; after restart() the prediction starts
    again from the next state and d-hat stays where a healthy vehicle has it."""
    from aerial_ftc.core.observer import make_observer
    from aerial_ftc.core.scenario import load_scenario
    from aerial_ftc.core.simulate import simulate
    s = load_scenario(SCENARIOS / "paper_controller.yaml", duration=1.5,
                      seed=3)
    run = simulate(s)
    states, commands = run.series["state"], run.series["command"]
    worst = {}
    for restart in (True, False):
        obs = make_observer([s.observer], PlantParams.of(s.nominal), s.dt, s.plant.model)
        after = []
        for k in range(len(states)):
            if 100 <= k < 300:
                continue
            if k == 300 and restart:
                kept = (list(obs.rho_hat), list(obs.d_hat), list(obs.input_gain))
                obs.restart()
                assert (list(obs.rho_hat), list(obs.d_hat), list(obs.input_gain)) == kept
            obs.update(states[k], commands[k - 1] if k else None)
            if k >= 300:
                after.append(list(obs.d_hat))
        worst[restart] = np.abs(np.array(after)).max()
    assert worst[True] < 0.15 and worst[False] > 0.5, worst


def test_the_bands_sums_rewritten_for_a_new_gain_are_those_of_the_samples_taken_with_it():
    """BandCheck.regain (the end of the healthy start, band_sets_gain): a band fed u and then
    told its gain is now r u holds what a band fed r u from the first sample holds -- sums,
    filters and estimate -- so its estimate is relative to the new gain at once; and a band
    whose true gain was 0.85 reads 0.15 before, 0 after its gain is set to 0.85."""
    from aerial_ftc.core.observer import BandCheck
    dt, rng = 0.001, np.random.default_rng(7)
    told, scaled = (BandCheck(SCALAR, dt, 20.0, 1.0, RESETTLE, 0.04, (0.08, 0.08, 0.0), 0.0)
                    for _ in range(2))
    ratio = [0.85, 1.2, 1.0]
    w, sign = np.zeros(3), np.ones(3)
    for k in range(1500):
        sign = np.where(rng.random(3) < 0.1, -sign, sign)
        u = 3.0 * sign + math.sin(2 * math.pi * k * dt)
        w = w + dt * (0.85 * u + 0.3)
        rates = list(w + rng.uniform(-0.015, 0.015, 3))
        told.update(rates, list(u), [0.0] * 3)
        scaled.update(rates, [r * v for r, v in zip(ratio, u)], [0.0] * 3)
    assert told.estimate[0][0] == pytest.approx(0.15, abs=0.01)
    told.regain(ratio)
    for window, other in zip(told.sums, scaled.sums):
        for mine, theirs in zip(window, other):
            assert mine == pytest.approx(theirs, rel=1e-9, abs=1e-12)
    for name in ("u_f", "y_low", "u_low"):
        assert getattr(told, name) == pytest.approx(getattr(scaled, name), rel=1e-9, abs=1e-12)
    assert told.estimate[0] == pytest.approx(scaled.estimate[0], abs=1e-9)
    assert told.estimate[0][0] == pytest.approx(0.0, abs=0.01)


def test_band_sets_gain_is_a_boolean_and_on_by_default():
    parsed = parse_observer({"type": "adaptive"}, "observer", "quadrotor")
    assert parsed.band_sets_gain is True
    assert parse_observer({"type": "adaptive", "band_sets_gain": False}, "observer",
                          "quadrotor").band_sets_gain is False
    with pytest.raises(ConfigError, match="band_sets_gain"):
        parse_observer({"type": "adaptive", "band_sets_gain": "yes"}, "observer", "quadrotor")


@pytest.mark.parametrize("sets", [True, False])
def test_the_band_takes_a_start_gain_back_to_the_model_and_no_further(monkeypatch, sets):
    """At the end of the healthy start: a roll gain learned 1.056 that the band's loss of 0.05
    puts at 1.003 is the model's (band_sets_gain), a pitch gain of 0.8 (an inertia really off)
    stays 0.8 whatever the band says, and without band_sets_gain only the dead band acts."""
    obs = FaultObserver(parse_observer({"type": "adaptive", "band_sets_gain": sets}, "observer"),
                        PARAMS, 0.001)
    obs.input_gain = [1.056, 0.8, 1.03]
    monkeypatch.setattr(obs.band, "informative_loss", lambda: [0.05, 0.05, 0.0])
    rewritten = []
    monkeypatch.setattr(obs.band, "regain", lambda ratios: rewritten.append(list(ratios)))
    obs._end_start(1.0)
    assert obs.input_gain == pytest.approx([1.0, 0.8, 1.0] if sets else [1.056, 0.8, 1.0])
    assert rewritten == ([pytest.approx([1 / 1.056, 1.0, 1 / 1.03])] if sets
                         else [[1.0, 1.0, 1.0]])


def _healthy_hover(duration: float):
    """``paper_controller.yaml`` without its faults, flown for ``duration`` s (seed 1): the
    scenario and the states and commands an observer can be fed again."""
    from aerial_ftc.core.scenario import load_scenario
    from aerial_ftc.core.simulate import simulate
    s = load_scenario(SCENARIOS / "paper_controller.yaml", seed=1,
                      duration=duration).with_overrides(faults=[])
    run = simulate(s)
    return s, run.series["state"], run.series["command"]


def test_a_rho_hat_left_above_the_band_returns_to_it_and_one_below_is_not_pulled_up():
    """band_return_s (observer item 16): at hover eq. (9) is gated, so a rho-hat the band let
    rise for a moment (the arm's stop leaking into it) stayed above the band, 0.069 on a healthy
    vehicle for 3 s. A rho-hat above the band returns into it with that time constant (to its
    centre by default, band_return_to; its upper edge with "edge"); one below it stays where
    eq. (9) has it (the band must not invent a fault either)."""
    from aerial_ftc.core.observer import make_observer
    for bad in (-0.1, "x"):
        with pytest.raises(ConfigError, match=r"observer\.band_return_s: "):
            parse_observer({"type": "adaptive", "band_return_s": bad}, "observer")
    assert parse_observer({"type": "adaptive"}, "observer").band_return_s == 0.3
    s, states, commands = _healthy_hover(5.0)
    planted = int(3.0 / s.dt)
    out = {}
    for tau in (0.3, 0.0):
        obs = make_observer([replace(s.observer, band_return_s=tau)], PlantParams.of(s.nominal),
                            s.dt, s.plant.model)
        rho, high, rho_pitch = [], [], []
        for k in range(len(states)):
            if k == planted:            # roll's rho-hat left at 0.3, far above the band
                obs.rho_hat = [obs.rho_hat[0] * 0.0 + 0.3, *obs.rho_hat[1:]]
            if k >= planted:            # pitch's band moved to (0.2, 0.3): rho-hat below it
                low_high = obs.band.bounds()
                obs.band.bounds = (lambda lh=low_high: (
                    [lh[0][0], 0.2, lh[0][2]], [lh[1][0], 0.3, lh[1][2]]))
            obs.update(states[k], commands[k - 1] if k else None)
            if k >= planted:
                del obs.band.bounds     # the band's own bounds again
                rho.append(float(obs.rho_hat[0]))
                rho_pitch.append(float(obs.rho_hat[1]))
                high.append(float(obs.band.bounds()[1][0]))
        out[tau] = np.array(rho), np.array(high), np.array(rho_pitch)
    rho, high, pitch = out[0.3]
    assert np.all(np.isfinite(high)) and high.max() < 0.1         # informative at hover
    one = int(1.0 / s.dt)
    assert rho[one:].max() <= high[one:].max() + 0.01             # back within the band
    assert rho[one] < 0.3 * np.exp(-1.0 / 0.3) + high.max()
    assert pitch.max() < 0.01                       # not pulled up into the moved band
    rho_off, _, pitch_off = out[0.0]
    # off: eq. (9) takes some of it back where the input passes the gate, then it stays
    # (measured: 0.122 at 5 s, the band's edge below 0.06)
    assert rho_off[-1] > high.max() + 0.04, (rho_off[-1], high.max())
    np.testing.assert_allclose(pitch, pitch_off, atol=1e-4)    # as if there were no return


def test_a_start_gain_the_band_tells_a_loss_against_beyond_two_std_is_lowered_never_raised(
        monkeypatch):
    """band_lowers_gain (observer item 17): at the end of the healthy start a gain the band's
    loss, where informative, tells is high beyond BAND_GAIN_STD of its std is lowered by that
    excess; a gain taken as the model's, one the band finds too low, and a loss within the
    band's noise are left alone; the band's sums are rewritten for the lowered gain."""
    from aerial_ftc.core.observer import BAND_GAIN_STD
    assert BAND_GAIN_STD == 2.0
    parsed = parse_observer({"type": "adaptive"}, "observer", "quadrotor")
    assert parsed.band_lowers_gain is True
    with pytest.raises(ConfigError, match=r"observer\.band_lowers_gain"):
        parse_observer({"type": "adaptive", "band_lowers_gain": "yes"}, "observer")
    for lowers in (True, False):
        obs = FaultObserver(parse_observer({"type": "adaptive", "band_lowers_gain": lowers},
                                           "observer"), PARAMS, 0.001)
        band = obs.band
        band.samples = band.warm_up + 1           # the short window has filled
        # roll: a loss of 0.05 +- 0.01 (informative); pitch: -0.06 (the gain too low)
        band.estimate = ([0.05, -0.06], [0.01 ** 2, 0.01 ** 2])
        assert band.informative_excess() == pytest.approx([0.03, 0.0, 0.0])
        band.estimate = ([0.05, 0.05], [0.03 ** 2, 0.1 ** 2])    # within 2 std; not informative
        assert band.informative_excess() == [0.0, 0.0, 0.0]
        monkeypatch.setattr(band, "informative_excess", lambda: [0.03, 0.0, 0.03])
        monkeypatch.setattr(band, "informative_loss", lambda: [0.0, 0.0, 0.0])
        rewritten = []
        monkeypatch.setattr(band, "regain",
                            lambda ratios, out=rewritten: out.append(list(ratios)))
        obs.input_gain = [0.8, 0.8, 1.03]       # yaw: within the dead band, the model's
        obs._end_start(1.0)
        if lowers:
            assert obs.input_gain == pytest.approx([0.8 * 0.97, 0.8, 1.0])
            assert rewritten == [pytest.approx([0.97, 1.0, 1 / 1.03])]
        else:
            assert obs.input_gain == pytest.approx([0.8, 0.8, 1.0])
        obs.input_gain = [0.8, 0.8, 0.8]
        obs._end_start(0.0)                      # no start ends here: nothing moves
        assert obs.input_gain == [0.8, 0.8, 0.8]


def test_band_return_to_centre_takes_a_rho_hat_above_the_band_to_its_centre():
    """band_return_to (observer item 18): with "centre", a rho-hat left above the band's centre
    where eq. (9) is gated returns to the centre, not only to the band's upper edge; a rho-hat
    below the centre is never pulled up; the key takes only its two values."""
    from aerial_ftc.core.observer import make_observer
    assert parse_observer({"type": "adaptive"}, "observer").band_return_to == "centre"
    with pytest.raises(ConfigError, match=r"observer\.band_return_to: .*edge.*centre"):
        parse_observer({"type": "adaptive", "band_return_to": "middle"}, "observer")
    mixed = [parse_observer({"type": "adaptive", "band_return_to": to}, "observer")
             for to in ("edge", "centre")]
    with pytest.raises(ConfigError, match=r"observer\.band_return_to: must be the same"):
        FaultObserver.batch(mixed, PlantParams.batch([PlantConfig()] * 2), 0.001)
    s, states, commands = _healthy_hover(4.5)
    planted = int(3.0 / s.dt)
    out = {}
    for to in ("centre", "edge"):
        obs = make_observer([replace(s.observer, band_return_to=to)], PlantParams.of(s.nominal),
                            s.dt, s.plant.model)
        rho, centre, high, pitch = [], [], [], []
        for k in range(len(states)):
            if k == planted:            # roll's rho-hat left at 0.3, far above the band
                obs.rho_hat = [obs.rho_hat[0] * 0.0 + 0.3, *obs.rho_hat[1:]]
            obs.update(states[k], commands[k - 1] if k else None)
            if k >= planted:
                low, top = obs.band.bounds()
                rho.append(float(obs.rho_hat[0]))
                pitch.append(float(obs.rho_hat[1]))
                centre.append(float(obs.band.centre[0]))
                high.append(float(top[0]))
        out[to] = tuple(np.array(v) for v in (rho, centre, high, pitch))
    rho, centre, high, pitch = out["centre"]
    assert np.all(np.isfinite(centre)) and np.all(centre < high - 0.02)   # informative
    one = int(1.0 / s.dt)
    # back toward the centre with band_return_s (0.3 s) where eq. (9) is gated
    assert rho[one:].max() <= centre[one:].max() + 0.3 * np.exp(-1.0 / 0.3)
    assert rho[-1] <= centre.max() + 0.005
    assert rho[-1] < out["edge"][2][-1] - 0.015                      # below the edge's return
    assert out["edge"][0][one:].min() > centre[one:].max()          # "edge" stops above it
    # pitch's rho-hat, below its centre, moves as eq. (9) has it either way
    np.testing.assert_allclose(pitch, out["edge"][3], atol=1e-4)
