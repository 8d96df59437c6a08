"""ANFTSM-FTC (eq. 17-26) and the SMC baseline: reaching, convergence, bounds, the paper's
numbers, bad gains."""

from pathlib import Path

import numpy as np
import pytest

from aerial_ftc.core.backend import ARRAY, SCALAR
from aerial_ftc.core.config import ConfigError
from aerial_ftc.core.metrics import estimation_after_steps
from aerial_ftc.core.scenario import load_scenario
from aerial_ftc.core.simulate import Status, simulate
from aerial_ftc.core.smc import reaching

ROOT = Path(__file__).resolve().parent.parent
CONTROLLER = ROOT / "config" / "scenarios" / "paper_controller.yaml"
OBSERVER = ROOT / "config" / "scenarios" / "paper_observer.yaml"
XYZ, ATT = ("x", "y", "z"), ("roll", "pitch", "yaw")


@pytest.mark.parametrize("literal", [False, True])
def test_reaching_laws_stay_finite_up_to_1e3(literal):
    # symmetric
    s = np.concatenate([-np.logspace(-6, 3, 400)[::-1], [0.0], np.logspace(-6, 3, 400)])
    with np.errstate(over="raise", invalid="raise", divide="raise"):
        values = reaching(ARRAY, s, literal)
        scalar = [reaching(SCALAR, float(v), literal) for v in s]
    assert np.isfinite(values).all()
    np.testing.assert_array_equal(values, scalar)
    positive = s >= 0
    # eq. (20) for s >= 0
    np.testing.assert_allclose(values[positive], 1.0 - np.exp(-s[positive]))
    if literal:
        assert values[0] < -1e300          # 1 - e^700 at s = -1e3: enormous, finite (unusable)
    else:
        assert np.abs(values).max() <= 1.0
        np.testing.assert_allclose(values[::-1], -values)                     # odd


def test_literal_reaching_law_is_unusable_as_the_paper_prints_it():
    """A measured fact of the paper's equations: in its y channel at t = 0, e = -0.5 gives
    s = -23.9 and a
    control of order 1e10 N; the closed loop with the literal law diverges at once."""
    e = -0.5
    s0 = 10 * e + 50 * abs(e) ** 1.4 * np.sign(e)
    assert s0 == pytest.approx(-23.9, abs=0.05)
    assert 1.121 * 0.6 * (1 - np.exp(-s0)) < -1e10
    s = load_scenario(CONTROLLER, duration=1.0, noise={"type": "none"}).with_overrides(
        plant={"model": "decoupled"}, controller={"type": "anftsm", "reaching": "literal"})
    r = simulate(s)
    assert r.status is Status.DIVERGED and r.metrics["diverged_at_s"] <= 0.05


def test_sliding_variable_reaches_zero_in_finite_time_then_the_error_converges():
    """Nominal decoupled plant, no noise, the pure eq. (23)/(26) with Table 2 gains and sgn(s)."""
    s = load_scenario(CONTROLLER, duration=4.0, noise={"type": "none"}, faults=[],
                      arm=None).with_overrides(plant={"model": "decoupled"},
                                               controller={"type": "anftsm", "adaptation": "pure"})
    r = simulate(s)
    sig, t = r.series["sliding_surface"], r.t
    err = r.series["state"][:, :6] - np.column_stack([r.series["reference"][:, :3],
                                                      np.zeros((len(t), 2)),
                                                      r.series["reference"][:, 3]])
    assert np.abs(sig[0]).min() > 1.0                       # starts off the surface
    for i in range(6):
        reached = np.flatnonzero(np.abs(sig[:, i]) <= 0.05)
        assert reached.size and t[reached[0]] < 1.5, i     # |s| <= eps in finite time
        after = t >= t[reached[0]]
        assert np.abs(sig[after, i]).max() < 0.1            # and stays near the surface
        assert np.abs(err[-1, i]) < 1e-3                    # the tracking error then converges
        assert np.abs(err[t > 3.0, i]).max() < np.abs(err[reached[0], i]) + 1e-9


def test_decoupled_plant_with_table_2_gains_reproduces_the_measured_facts():
    """A measured fact of the paper's equations: all six channels settle in 0.6-1.2 s, D-hat
    reaches about 66, the
    peak virtual force about 130 N (odd reaching law, noise on)."""
    s = load_scenario(CONTROLLER, duration=10.0).with_overrides(plant={"model": "decoupled"},
                                                                controller={"type": "anftsm"})
    r = simulate(s)
    settle = r.metrics["settling_time_s"]
    assert r.status is Status.OK
    assert all(0.4 <= settle[c] <= 1.3 for c in XYZ + ATT), settle
    assert 50.0 < r.series["adaptive_gain"][:, :2].max() < 80.0
    assert 110.0 < np.abs(r.series["u"][:, :3]).max() < 150.0


@pytest.mark.slow
def test_adaptive_gain_stays_bounded_under_noise_for_60s():
    # the controller alone (no observer: with no fault its rho-hat is about 0 and costs half a step)
    s = load_scenario(CONTROLLER, duration=60.0, faults=[], arm=None, controller={"type": "anftsm"},
                      observer={"type": "none"})
    r = simulate(s)
    d = r.series["adaptive_gain"]
    limits = np.array(s.controller.position.D_max + s.controller.attitude.D_max)
    assert r.status is Status.OK and np.isfinite(d).all()
    assert (d <= limits + 1e-12).all() and (d >= 0).all()
    # the leakage brings it back down once the transient is over: no drift under noise
    assert (d[-1] <= d[int(10 / s.dt)] + 1e-9).all()


def test_paper_controller_numbers_one_seed():
    """The issue's numbers on the quadrotor plant, seed 1, observer in the loop."""
    s = load_scenario(CONTROLLER, seed=1, controller={"type": "anftsm"},
                      observer={"type": "adaptive"})
    r = simulate(s)
    m = r.metrics
    assert r.status is Status.OK
    assert max(m["settling_time_s"][c] for c in XYZ) <= 2.0
    fault, arm = 0, 1
    assert [e["t"] for e in m["events"]] == [7.0, 17.0]
    assert all(m["fault_recovery_time_s"][c][fault] <= 1.0 for c in XYZ + ATT)
    assert m["max_deviation_m"][arm] <= 0.03
    assert m["saturation_fraction"] <= 0.02
    limits = np.array(s.controller.position.D_max + s.controller.attitude.D_max)
    assert (r.series["adaptive_gain"] <= limits).all()
    assert r.series["rho_hat"].max() <= s.observer.rho_max


def test_paper_observer_numbers_one_seed():
    s = load_scenario(OBSERVER, seed=1)
    r = simulate(s)
    assert r.status is Status.OK and s.observer.type == "adaptive" and s.controller.type == "anftsm"
    est = estimation_after_steps(s.dt, r.series["rho"], r.series["rho_hat"], rmse_from_s=6.0)
    assert est["roll"]["step_times_s"] == pytest.approx([5.0, 10.0, 15.0])
    assert est["roll"]["worst_after_settle"] <= 0.05           # within 0.05, 0.5 s after each step
    assert est["yaw"]["rmse_from"] <= 0.03                     # eq. (33) tracked after 6 s
    assert est["pitch"]["max_error"] <= 0.05                   # no fault, no false alarm
    assert all(d <= 0.5 for d in r.metrics["fault_estimation"]["roll"]["delay_s"])


@pytest.mark.parametrize("loop, gain, value, message", [
    ("position", "h", 0.0, r"controller\.position\.h\[0\]: must be >= 1, got 0 .*singular"),
    ("attitude", "h", 0.5, r"controller\.attitude\.h\[0\]: must be >= 1"),
    ("position", "xi1", 1.0, r"controller\.position\.xi1\[0\]: must be < 1, got 1 .*0 < xi1 < 1"),
    ("position", "xi1", 0.0, r"controller\.position\.xi1\[0\]: must be > 0"),
    ("attitude", "xi2", 1.0, r"controller\.attitude\.xi2\[0\]: must be > 1, got 1 .*xi2 > 1"),
    ("position", "lambda", 0.0, r"controller\.position\.lambda\[0\]: must be > 0"),
    ("position", "mu", -1.0, r"controller\.position\.mu\[0\]: must be > 0"),
    ("attitude", "Gamma", 0.0, r"controller\.attitude\.Gamma\[0\]: must be > 0"),
    ("attitude", "eta1", 0.0, r"controller\.attitude\.eta1\[0\]: must be > 0"),
    ("position", "eta2", -0.5, r"controller\.position\.eta2\[0\]: must be > 0"),
])
def test_bad_gains_are_refused_at_load_time(loop, gain, value, message):
    with pytest.raises(ConfigError, match=message):
        load_scenario(CONTROLLER, controller={"type": "anftsm", loop: {gain: value}})


def test_smc_gains_are_checked_and_unknown_keys_refused():
    with pytest.raises(ConfigError, match=r"controller\.position\.k\[0\]: must be > 0"):
        load_scenario(CONTROLLER, controller={"type": "smc", "position": {"k": 0}})
    with pytest.raises(ConfigError, match=r"controller\.position\.mu: unknown key"):
        load_scenario(CONTROLLER, controller={"type": "smc", "position": {"mu": 5}})


@pytest.mark.parametrize("kind", ["anftsm", "smc", "pid"])
def test_restart_takes_the_vehicle_on_where_it_is_and_keeps_what_was_learned(kind):
    """After a failsafe the node restarts the law: the reference path starts at the vehicle
    (here 0.4 m below the target it had reached, falling at 0.5 m/s), not a 0.4 m step from
    where the path had got to, and the sliding-mode laws' attitude command at the vehicle's
    attitude; D-hat and the bias estimate are kept."""
    from aerial_ftc.core.controllers import make_controller
    from aerial_ftc.core.model import PlantParams
    s = load_scenario(CONTROLLER, controller={"type": kind})
    law = make_controller([s.controller], PlantParams.of(s.nominal), s.dt, s.plant.model)
    target = [-0.1, 0.5, 0.3, 0.0, 0.0, 0.0, 0.0, 0.0]
    at_target = [-0.1, 0.5, 0.3] + [0.0] * 9
    for k in range(2000):
        law.update(k * s.dt, at_target, target)
    fallen = [-0.1, 0.5, -0.1, 0.1, -0.05, 0.0, 0.0, 0.0, -0.5, 0.2, 0.0, 0.0]
    for restart in (False, True):
        if restart:
            learned = [list(getattr(law, n)) for n in ("d_hat", "bias") if hasattr(law, n)]
            assert any(any(v) for v in learned) or kind == "pid"
            law.restart()
            assert [list(getattr(law, n)) for n in ("d_hat", "bias") if hasattr(law, n)] == \
                learned
        law.update(2.0, fallen, target)
        path_z = law.shaper.p[2]
        if restart:
            assert path_z == pytest.approx(-0.1 - 0.5 * s.dt, abs=1e-4)
            if kind != "pid":
                # the command filter starts at the vehicle's roll and pitch, one step on
                assert law.command_filter.c[0] == pytest.approx(0.1, abs=0.01)
                assert law.command_filter.c[1] == pytest.approx(-0.05, abs=0.01)
        else:
            assert path_z == pytest.approx(0.3, abs=1e-3)
