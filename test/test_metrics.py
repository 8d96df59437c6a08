"""Metrics on signals whose answers are known by hand, and the streaming contract."""

import json
import math

import numpy as np
import pytest

from aerial_ftc.core.metrics import (
    CHANNELS,
    FAULT_CHANNELS,
    MetricsAccumulator,
    metrics_from_series,
)

DT = 0.001
BANDS = np.array([0.02, 0.02, 0.02, 0.01, 0.01, 0.01])


def assert_same_metrics(actual, expected, path="result"):
    """Equal structure, equal None, numbers equal to rounding of differently ordered sums."""
    if isinstance(expected, dict):
        assert isinstance(actual, dict) and actual.keys() == expected.keys(), path
        for key in expected:
            assert_same_metrics(actual[key], expected[key], f"{path}.{key}")
    elif isinstance(expected, list):
        assert isinstance(actual, list) and len(actual) == len(expected), path
        for i, (a, e) in enumerate(zip(actual, expected)):
            assert_same_metrics(a, e, f"{path}[{i}]")
    elif expected is None or isinstance(expected, str):
        assert actual == expected, path
    else:
        np.testing.assert_allclose(actual, expected, rtol=1e-12, atol=1e-15, err_msg=path)


def feed(accumulator, sizes, **series):
    """Feed batch series (T, ..., N) to ``accumulator`` in blocks of the given sizes."""
    k = 0
    for size in sizes:
        accumulator.update(k, **{name: None if x is None else x[k:k + size]
                                 for name, x in series.items()})
        k += size
    assert k == len(series["error"])
    return accumulator.result()


def test_exponential_decay_settles_at_tau_log_ratio():
    tau, t = 0.4, np.arange(5000) * DT
    e0 = np.array([0.3, -0.2, 0.05, 0.1, -0.5, 0.02])
    error = e0 * np.exp(-t / tau)[:, None]
    settling = metrics_from_series(DT, [], error)["settling_time_s"]
    expected = tau * np.log(np.abs(e0) / BANDS)
    got = np.array([settling[ch] for ch in CHANNELS])
    # First sample inside the band for good comes within one step after the exact crossing.
    assert np.all(got > expected) and np.all(got <= expected + DT)
    np.testing.assert_allclose(got, expected, atol=DT)


def test_step_deviation_after_event_recovers_at_known_time():
    error = np.zeros((4000, 6))
    error[2000:2300, 0] = 0.03  # x and y out for 0.3 s after the event at 2 s
    error[2000:2300, 1] = -0.04
    error[3500:3700, 5] = 0.02  # yaw out for 0.2 s after the event at 3.5 s
    m = metrics_from_series(DT, [(2.0, "fault"), (3.5, "arm")], error)
    assert m["events"] == [{"t": 2.0, "label": "fault"}, {"t": 3.5, "label": "arm"}]
    rec = m["fault_recovery_time_s"]
    np.testing.assert_allclose(rec["x"], [0.3, 0.0], rtol=1e-12)
    np.testing.assert_allclose(rec["y"], [0.3, 0.0], rtol=1e-12)
    np.testing.assert_allclose(rec["yaw"], [0.0, 0.2], rtol=1e-12)
    for ch in ("z", "roll", "pitch"):
        assert rec[ch] == [0.0, 0.0]
    assert m["settling_time_s"] == {ch: 0.0 for ch in CHANNELS}
    np.testing.assert_allclose(m["max_deviation_m"], [0.05, 0.0], rtol=1e-12)


def test_never_out_gives_zero_times():
    error = np.full((1000, 6), 0.005)
    m = metrics_from_series(DT, [(0.5, "fault")], error)
    assert m["settling_time_s"] == {ch: 0.0 for ch in CHANNELS}
    assert m["fault_recovery_time_s"] == {ch: [0.0] for ch in CHANNELS}


def test_not_recovered_and_not_settled_give_none():
    error = np.zeros((3000, 6))
    error[999, 0] = 0.1  # out at the last sample before the first event: never settled
    error[1500:2000, 1] = 0.1  # out up to the end of the first event window
    error[2990:, 3] = 0.1  # out at the very end
    m = metrics_from_series(DT, [(1.0, "fault"), (2.0, "arm")], error)
    assert m["settling_time_s"]["x"] is None
    assert m["settling_time_s"]["y"] == 0.0
    assert m["fault_recovery_time_s"]["y"] == [None, 0.0]
    assert m["fault_recovery_time_s"]["roll"] == [0.0, None]
    assert m["fault_recovery_time_s"]["x"] == [0.0, 0.0]


def test_event_time_maps_to_its_sample_despite_rounding():
    # 0.07 / 0.01 = 7.000000000000001: the event belongs to sample 7, not 8.
    error = np.zeros((20, 6))
    error[7, 2] = 0.1
    m = metrics_from_series(0.01, [(0.07, "fault")], error)
    assert m["settling_time_s"]["z"] == 0.0
    np.testing.assert_allclose(m["fault_recovery_time_s"]["z"], [0.01], rtol=1e-9)


def test_rmse_of_sine_and_iae_of_constant():
    amplitude, t = 0.3, np.arange(2000) * DT  # four whole periods of 2 Hz
    error = np.zeros((2000, 6))
    error[:, 0] = amplitude * np.sin(2 * np.pi * 2.0 * t)
    error[:, 4] = -0.01
    m = metrics_from_series(DT, [], error)
    np.testing.assert_allclose(m["rmse"]["x"], amplitude / math.sqrt(2), rtol=1e-12)
    np.testing.assert_allclose(m["rmse"]["pitch"], 0.01, rtol=1e-12)
    np.testing.assert_allclose(m["iae"]["pitch"], 0.01 * 2000 * DT, rtol=1e-12)
    assert m["rmse"]["y"] == 0.0 and m["iae"]["y"] == 0.0


@pytest.mark.parametrize("lifts, expected", [
    # ramps of 0.01, 0.02, 0.03, 0.04 N per step: 0.1 N per step in all
    (5.0 + 0.01 * np.arange(1, 5) * np.arange(500)[:, None], 0.1 / DT),
    # every lift alternates by ±0.1 N: 4 × 0.2 N per step
    (5.0 + 0.1 * (-1.0) ** np.arange(500)[:, None] * np.ones(4), 0.8 / DT),
])
def test_chattering_is_lift_total_variation_per_second(lifts, expected):
    m = metrics_from_series(DT, [], np.zeros((500, 6)), lifts=lifts)
    np.testing.assert_allclose(m["chattering_N_per_s"], expected, rtol=1e-9)


def test_saturation_fraction_and_absent_inputs():
    saturated = np.arange(1000) < 250
    m = metrics_from_series(DT, [], np.zeros((1000, 6)), saturated=saturated)
    assert m["saturation_fraction"] == 0.25
    assert m["chattering_N_per_s"] is None
    assert m["fault_estimation"] is None
    assert metrics_from_series(DT, [], np.zeros((10, 6)))["saturation_fraction"] is None


def lagged_estimate(t, steps, tau):
    """Piecewise-constant ρ with the given (time, value) steps and a first-order-lag ρ̂."""
    rho, rho_hat = np.zeros_like(t), np.zeros_like(t)
    value = 0.0
    for t_step, new in steps:
        after = t >= t_step
        rho[after] = new
        rho_hat[after] = new + (value - new) * np.exp(-(t[after] - t_step) / tau)
        value = new
    return rho, rho_hat


def test_estimation_delay_of_first_order_lag():
    tau, t = 0.2, np.arange(8000) * DT
    rho = np.zeros((8000, 3))
    rho_hat = np.zeros((8000, 3))
    # roll: 0 -> 0.3 at 2 s and 0.3 -> 0.1 at 5 s (ρ̂ has converged by then)
    rho[:, 0], rho_hat[:, 0] = lagged_estimate(t, [(2.0, 0.3), (5.0, 0.1)], tau)
    # pitch: a 0.03 step is already within 0.05 at its sample
    rho[:, 1], rho_hat[:, 1] = lagged_estimate(t, [(1.0, 0.03)], tau)
    # yaw: ρ̂ frozen at 0 never follows the 0.2 step, nor the 0.4 one after it
    rho[3000:, 2], rho[6000:, 2] = 0.2, 0.4
    m = metrics_from_series(DT, [], np.zeros((8000, 6)), rho=rho, rho_hat=rho_hat)
    fe = m["fault_estimation"]
    assert list(fe) == list(FAULT_CHANNELS)
    np.testing.assert_allclose(fe["roll"]["step_times_s"], [2.0, 5.0], rtol=1e-12)
    np.testing.assert_allclose(fe["roll"]["delay_s"], [tau * np.log(0.3 / 0.05),
                                                       tau * np.log(0.2 / 0.05)], atol=DT)
    np.testing.assert_allclose(fe["roll"]["max_error"], 0.3, rtol=1e-12)
    assert fe["pitch"]["delay_s"] == [0.0]
    np.testing.assert_allclose(fe["pitch"]["step_times_s"], [1.0], rtol=1e-12)
    assert fe["yaw"]["delay_s"] == [None, None]
    np.testing.assert_allclose(fe["yaw"]["step_times_s"], [3.0, 6.0], rtol=1e-12)
    # yaw error: 0.2 for 3 s and 0.4 for 2 s out of 8 s
    np.testing.assert_allclose(fe["yaw"]["rmse"], math.sqrt((3 * 0.04 + 2 * 0.16) / 8), rtol=1e-12)
    np.testing.assert_allclose(fe["yaw"]["max_error"], 0.4, rtol=1e-12)


def batch_series(seed=3):
    """Three runs, 3000 samples at 0.01 s, that exercise every metric and boundary case."""
    rng = np.random.default_rng(seed)
    t_len, n = 3000, 3
    t = np.arange(t_len) * 0.01
    error = rng.normal(0.0, 0.6, (t_len, 6, n)) * BANDS[None, :, None]
    error += (np.exp(-t / 2.0)[:, None, None] * rng.normal(0.0, 0.5, (1, 6, n)))
    error[700:1000, :, 0] *= 4.0  # out of band in bursts
    error[1490:1510, :, 1] += 0.1
    lifts = 5.0 + rng.normal(0.0, 0.2, (t_len, 4, n))
    saturated = rng.random((t_len, n)) < 0.1
    rho = np.zeros((t_len, 3, n))
    rho[700:, 0, :] = 0.15  # steps on block boundaries of 7 and 700
    rho[1000:, 1, :] = 0.3
    rho[1001:, 1, :] = 0.5  # back-to-back steps
    rho[2000:, 2, :] = 0.2
    rho[2001:, 2, 0] = 0.25  # ends the 2000 step before ρ̂ converged on it
    rho[2999:, 2, 1] = 0.0  # a step at the last sample
    rho_hat = rho + rng.normal(0.0, 0.04, rho.shape)
    rho_hat[700:760, 0, :] = 0.0  # ρ̂ lags the roll step
    rho_hat[2000:2100, 2, 0] = 0.0
    rho_hat[2000:2900, 2, 2] = 0.0  # run 2 never converges on yaw before it diverges
    valid = np.ones((t_len, n), dtype=bool)
    valid[2500:, 2] = False  # run 2 diverges
    for x in (error, lifts, rho, rho_hat):
        x[2500:, ..., 2] = np.nan
    events = [[(5.0, "fault"), (7.0, "fault change"), (12.5, "arm"), (20.0, "wind")],
              [],
              [(0.0, "arm"), (7.0, "fault"), (29.995, "wind"), (35.0, "after the end")]]
    series = dict(error=error, lifts=lifts, saturated=saturated, rho=rho, rho_hat=rho_hat,
                  valid=valid)
    return events, series


@pytest.mark.parametrize("sizes", [
    [3000], [7] * 428 + [4], [1000] * 3, [1, 6, 693, 0, 300, 1, 999, 1, 999],
])
def test_results_do_not_depend_on_block_split(sizes):
    events, series = batch_series()
    whole = feed(MetricsAccumulator(0.01, events), [3000], **series)
    assert_same_metrics(feed(MetricsAccumulator(0.01, events), sizes, **series), whole)


def test_runs_in_one_batch_equal_runs_alone():
    events, series = batch_series()
    batch = feed(MetricsAccumulator(0.01, events), [1000] * 3, **series)
    for j, run_events in enumerate(events):
        run = {name: x[..., j:j + 1] for name, x in series.items()}
        alone = feed(MetricsAccumulator(0.01, [run_events]), [3000], **run)
        assert_same_metrics(batch[j], alone[0], f"run {j}")


def test_invalid_samples_are_ignored():
    events, series = batch_series()
    # Run 2 diverges at sample 2500: its metrics are those of its first 2500 samples.
    batch = feed(MetricsAccumulator(0.01, events), [3000], **series)[2]
    alone = metrics_from_series(0.01, events[2], *(series[name][:2500, ..., 2] for name in
                                ("error", "lifts", "saturated", "rho", "rho_hat")))
    assert_same_metrics(batch, alone)
    for value in (batch["rmse"], batch["iae"], batch["chattering_N_per_s"]):
        assert json.dumps(value, allow_nan=False)
    # Windows that start after the divergence have no valid sample.
    assert batch["max_deviation_m"][2:] == [None, None]
    assert batch["fault_recovery_time_s"]["x"][2:] == [None, None]
    # The yaw step was pending when the run diverged.
    assert batch["fault_estimation"]["yaw"]["delay_s"] == [None]


def test_result_is_json_ready_and_keyed_as_documented():
    events, series = batch_series()
    results = feed(MetricsAccumulator(0.01, events), [1000] * 3, **series)
    assert len(results) == 3
    assert json.loads(json.dumps(results, allow_nan=False)) == results
    assert set(results[0]) == {"events", "settling_time_s", "fault_recovery_time_s",
                               "max_deviation_m", "rmse", "iae", "chattering_N_per_s",
                               "saturation_fraction", "fault_estimation"}
    assert results[1]["fault_recovery_time_s"] == {ch: [] for ch in CHANNELS}
    assert len(results[0]["max_deviation_m"]) == 4
    # The window of the event past the end of run 2 holds no sample.
    assert results[2]["max_deviation_m"][3] is None
    yaw = results[0]["fault_estimation"]["yaw"]
    np.testing.assert_allclose(yaw["step_times_s"], [20.0, 20.01], rtol=1e-12)
    assert yaw["delay_s"][0] is None and 0.99 <= yaw["delay_s"][1] < 1.2


@pytest.mark.parametrize("kwargs, match", [
    (dict(dt=0.0, events=[[]]), "dt: must be finite and > 0"),
    (dict(dt=DT, events=[[]], band_angle=-1.0), "band_angle: must be finite and > 0"),
    (dict(dt=DT, events=[]), "events: must be a non-empty list"),
    (dict(dt=DT, events=[[(2.0, "a"), (1.0, "b")]]), r"events\[0\]\[1\]: time must be"),
    (dict(dt=DT, events=[[(-1.0, "a")]]), r"events\[0\]\[0\]: time must be"),
    (dict(dt=DT, events=[[(1.0,)]]), r"events\[0\]\[0\]: must be a \(t, label\) pair"),
])
def test_bad_parameters_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        MetricsAccumulator(**kwargs)


def test_bad_blocks_are_refused():
    acc = MetricsAccumulator(DT, [[], []])
    with pytest.raises(ValueError, match=r"error: expected shape \(Tb, 6, 2\), got \(10, 6, 3\)"):
        acc.update(0, np.zeros((10, 6, 3)))
    acc.update(0, np.zeros((10, 6, 2)), lifts=np.zeros((10, 4, 2)))
    with pytest.raises(ValueError, match="k0: blocks must arrive in order without gaps; "
                                         "expected 10, got 11"):
        acc.update(11, np.zeros((5, 6, 2)), lifts=np.zeros((5, 4, 2)))
    with pytest.raises(ValueError, match="lifts: must be given in every block or in none"):
        acc.update(10, np.zeros((5, 6, 2)))
    with pytest.raises(ValueError, match=r"valid: expected shape \(5, 2\)"):
        acc.update(10, np.zeros((5, 6, 2)), lifts=np.zeros((5, 4, 2)), valid=np.ones(5, bool))
    with pytest.raises(ValueError, match="rho: the true ρ is required"):
        acc.update(10, np.zeros((5, 6, 2)), lifts=np.zeros((5, 4, 2)),
                   rho_hat=np.zeros((5, 3, 2)))
    with pytest.raises(ValueError, match="k0: must be an integer sample index, got 10.0"):
        acc.update(10.0, np.zeros((5, 6, 2)), lifts=np.zeros((5, 4, 2)))


def test_non_finite_valid_sample_is_refused():
    error = np.zeros((10, 6, 2))
    error[4, 3, 1] = np.nan
    with pytest.raises(ValueError, match="error: run 1 has a non-finite valid sample"):
        MetricsAccumulator(DT, [[], []]).update(0, error)
    valid = np.ones((10, 2), dtype=bool)
    valid[4:, 1] = False
    MetricsAccumulator(DT, [[], []]).update(0, error, valid=valid)
