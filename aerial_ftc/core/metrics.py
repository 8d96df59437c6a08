"""Flight metrics of a batch of runs, accumulated block by block (docs/metrics.md).

A batch simulation holds N runs along a trailing run axis and produces 30,000 steps, too
many to keep; :class:`MetricsAccumulator` takes the samples block by block and keeps only
O(N) state per quantity, so the same metrics come out however the samples are split.
:func:`metrics_from_series` is the one-run, whole-series view of the same code.

Sample ``k`` has time ``k * dt``. Every event (fault onset or change, arm start,
disturbance onset) opens a window ``[t_i, t_{i+1})``, the last one open to the end; the samples
before the first event form the settling window. A sample is *out* of a channel's band when
``|e| > band``. Per run:

- ``settling_time_s`` (per channel): ``(last out sample before the first event + 1) * dt``;
  0.0 if never out, None if out at the last valid sample before the first event (or no
  valid sample there).
- ``fault_recovery_time_s`` (per channel, per event): the same inside event i's window,
  minus ``t_i``.
- ``max_deviation_m`` (per event): peak of ``‖(e_x, e_y, e_z)‖`` over the window.
- ``rmse``, ``iae`` (per channel): RMS of e, and ``Σ |e| dt``.
- ``chattering_N_per_s``: ``Σ_k Σ_i |L_i[k] − L_i[k−1]|`` over pairs of consecutive valid
  samples, divided by the time those pairs span (``(valid samples − 1) * dt`` for a run valid
  up to its divergence).
- ``saturation_fraction``: share of valid samples flagged saturated.
- ``fault_estimation`` (per roll, pitch, yaw): RMS and peak of ``|ρ̂ − ρ|``, and for each
  step change of the true ρ (``|ρ[k] − ρ[k−1]| > step_threshold``) its time and the delay
  until the first sample with ``|ρ̂ − ρ| <= estimation_band`` (0.0 if already there), None if
  that does not happen before the next step change or the end.

Samples marked not valid (after a run diverged) are ignored by every metric; valid samples
must be finite.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, DTypeLike

CHANNELS = ("x", "y", "z", "roll", "pitch", "yaw")
#: the settling bands of docs/metrics.md: |e| within these is "in the band"
POSITION_BAND_M = 0.02
ATTITUDE_BAND_RAD = 0.01
FAULT_CHANNELS = ("roll", "pitch", "yaw")

# update() feeds its block through in chunks of about this many error elements, so the
# temporaries of a chunk stay in the L2 cache: on a (1000, 6, 1000) block this is ~1.7x
# faster than whole-block arithmetic, which is bound by memory bandwidth.
_CHUNK_ELEMENTS = 1 << 17

# An event at t belongs to the first sample at or after it; the slack keeps t = k*dt that is
# computed in floating point (7.0 / 0.001 = 7000.000000000001) on sample k.
_TIME_SLACK = 1e-9

# End of the last window (and start/end of the padding windows of runs with fewer events).
_OPEN = np.iinfo(np.int64).max


class MetricsAccumulator:
    """Streaming metrics of N runs that share a time step.

    Parameters
    ----------
    dt : float
        Sample period (s); sample ``k`` has time ``k * dt``.
    events : list of list of (float, str)
        ``events[j]`` lists run ``j``'s events as ``(t, label)``, sorted by time ``t`` (s,
        >= 0). ``len(events)`` is the number of runs N.
    band_position : float, optional
        Settling band of x, y, z (m).
    band_angle : float, optional
        Settling band of roll, pitch, yaw (rad).
    estimation_band : float, optional
        ρ̂ counts as converged once ``|ρ̂ − ρ| <= estimation_band`` (dimensionless).
    step_threshold : float, optional
        A sample where the true ρ moves by more than this from the previous sample is a
        step change (dimensionless).

    Raises
    ------
    ValueError
        If a parameter is not a finite positive number or an event list is malformed.

    Notes
    -----
    Per run and per window the state is the last sample out of the band and the last valid
    sample (recovery needs nothing else: the error is back for good after the last out
    sample), plus running sums and maxima; the last sample of each block is carried to
    difference across block boundaries, and a step of ρ still waiting for ρ̂ is carried as
    pending. Work is vectorised over samples and runs; Python loops run only over the
    windows a block touches and over cache-sized chunks of the block. Integer results
    (times) do not depend on how the samples are split into blocks; sums (RMSE, IAE,
    chattering) differ only by rounding.
    """

    def __init__(self, dt: float, events: list[list[tuple[float, str]]], *,
                 band_position: float = POSITION_BAND_M, band_angle: float = ATTITUDE_BAND_RAD,
                 estimation_band: float = 0.05, step_threshold: float = 0.01) -> None:
        self.dt = _positive(dt, "dt", "s")
        self.band_position = _positive(band_position, "band_position", "m")
        self.band_angle = _positive(band_angle, "band_angle", "rad")
        self.estimation_band = _positive(estimation_band, "estimation_band", "")
        self.step_threshold = _positive(step_threshold, "step_threshold", "")
        self.events = _checked_events(events)
        self.n_runs = len(self.events)
        # (6, N): a full-shape operand makes the per-sample comparison ~2x faster than (6, 1).
        self._band = np.repeat([self.band_position, self.band_angle], 3)[:, None].repeat(
            self.n_runs, axis=1)

        # Window w of run j covers samples [start, end): w = 0 is the settling window,
        # w = i + 1 the window of event i; runs with fewer events get empty padding windows.
        n_windows = 1 + max(len(run) for run in self.events)
        self._start = np.full((n_windows, self.n_runs), _OPEN, dtype=np.int64)
        self._end = np.full((n_windows, self.n_runs), _OPEN, dtype=np.int64)
        self._t_open = np.zeros((n_windows, self.n_runs))  # t_i (s), 0 for settling
        for j, run in enumerate(self.events):
            times = [t for t, _ in run]
            first = [math.ceil(t / self.dt - _TIME_SLACK) for t in times]
            self._start[:len(run) + 1, j] = [0, *first]
            self._end[:len(run) + 1, j] = [*first, _OPEN]
            self._t_open[1:len(run) + 1, j] = times
        self._buffers: dict[str, np.ndarray] = {}
        self.reset()

    def reset(self) -> None:
        """Forget all samples; the next block starts at sample 0."""
        n, n_windows = self.n_runs, self._start.shape[0]
        self._next_k = 0
        self._inputs = None  # which optional inputs the blocks carry, fixed by the first
        self._n_valid = np.zeros(n, dtype=np.int64)
        self._abs_sum = np.zeros((6, n))
        self._sq_sum = np.zeros((6, n))
        # Sample indices are stored plus one, so 0 means "none yet".
        self._last_out = np.zeros((n_windows, 6, n), dtype=np.int64)
        self._last_valid = np.zeros((n_windows, n), dtype=np.int64)
        self._max_pos_sq = np.zeros((n_windows, n))  # m²
        self._prev_valid = np.zeros(n, dtype=bool)  # validity of the last sample seen
        self._prev_lifts = np.zeros((4, n))
        self._lift_variation = np.zeros(n)  # N
        self._n_pairs = np.zeros(n, dtype=np.int64)
        self._n_saturated = np.zeros(n, dtype=np.int64)
        self._prev_rho = np.zeros((3, n))
        self._est_sq_sum = np.zeros((3, n))
        self._est_max = np.zeros((3, n))
        # Step changes of ρ, flattened column c*N + j: the step awaiting convergence
        # (its sample index, -1 if none) and the closed ones as (column, step, converged) rows,
        # converged = -1 when ρ̂ never got within the band.
        self._pending = np.full(3 * n, -1, dtype=np.int64)
        self._steps: list[np.ndarray] = []

    def update(self, k0: int, error: ArrayLike, lifts: ArrayLike | None = None,
               saturated: ArrayLike | None = None, rho: ArrayLike | None = None,
               rho_hat: ArrayLike | None = None, valid: ArrayLike | None = None) -> None:
        """Add the samples ``k0 .. k0 + Tb - 1`` of every run.

        Blocks arrive in order without gaps; an optional input is given in every block or
        in none.

        Parameters
        ----------
        k0 : int
            Index of the block's first sample.
        error : array_like, shape (Tb, 6, N)
            True state minus reference: x, y, z (m) and roll, pitch, yaw (rad, wrapped).
        lifts : array_like, shape (Tb, 4, N), optional
            Rotor lifts (N); None for a plant without rotors.
        saturated : array_like of bool, shape (Tb, N), optional
            Any rotor at a limit or the mixer desaturated.
        rho, rho_hat : array_like, shape (Tb, 3, N), optional
            True and estimated loss of effectiveness of roll, pitch, yaw (dimensionless);
            ``rho_hat`` None when there is no observer, and then ``rho`` is not used.
        valid : array_like of bool, shape (Tb, N), optional
            False for samples to ignore (after a run diverged); None means all valid.

        Raises
        ------
        ValueError
            If ``k0`` is not the next sample, a shape is wrong, the optional inputs given
            differ from the first block's, or a valid sample is not finite (the accumulator
            then needs a :meth:`reset`).
        """
        if isinstance(k0, bool) or not isinstance(k0, (int, np.integer)):
            raise ValueError(f"k0: must be an integer sample index, got {k0!r}")
        if k0 != self._next_k:
            raise ValueError("k0: blocks must arrive in order without gaps; "
                             f"expected {self._next_k}, got {k0}")
        error = _block(error, "error", (6,), self.n_runs)
        tb = error.shape[0]
        lifts = _block(lifts, "lifts", (4,), self.n_runs, tb)
        saturated = _block(saturated, "saturated", (), self.n_runs, tb, bool)
        rho = _block(rho, "rho", (3,), self.n_runs, tb)
        rho_hat = _block(rho_hat, "rho_hat", (3,), self.n_runs, tb)
        valid = _block(valid, "valid", (), self.n_runs, tb, bool)
        if rho_hat is not None and rho is None:
            raise ValueError("rho: the true ρ is required to assess rho_hat")
        inputs = {"lifts": lifts is not None, "saturated": saturated is not None,
                  "rho_hat": rho_hat is not None}
        if self._inputs is None:
            self._inputs = inputs
        for name, given in inputs.items():
            if given != self._inputs[name]:
                raise ValueError(f"{name}: must be given in every block or in none; the first "
                                 f"block {'had' if self._inputs[name] else 'did not have'} it")
        if tb == 0:
            return

        # Per-sample flags, filled chunk by chunk, for the window and step logic of the block.
        n = self.n_runs
        out = np.empty((tb, 6, n), dtype=bool)
        pos_sq = np.empty((tb, n))
        within = np.empty((tb, 3, n), dtype=bool) if rho_hat is not None else None
        step = np.empty((tb, 3, n), dtype=bool) if rho_hat is not None else None
        rows = max(1, _CHUNK_ELEMENTS // (6 * n))
        for s in range(0, tb, rows):
            c = slice(s, s + rows)
            v = None if valid is None or valid[c].all() else valid[c]
            self._accumulate(error[c], v, out[c], pos_sq[c])
            # Differences pair each sample with the one before, carried over from the last chunk.
            pair_first = self._prev_valid if v is None else self._prev_valid & v[0]
            pair_rest = None if v is None else v[1:] & v[:-1]
            if lifts is not None:
                self._lift_variation_add(lifts[c], pair_first, pair_rest)
            if saturated is not None:
                self._n_saturated += np.count_nonzero(
                    saturated[c] if v is None else saturated[c] & v, axis=0)
            if rho_hat is not None:
                self._estimation_add(rho[c], rho_hat[c], v, pair_first, pair_rest,
                                     within[c], step[c])
            self._prev_valid = np.ones(n, dtype=bool) if v is None else v[-1]
        self._windows(k0, out, pos_sq, valid)
        if rho_hat is not None:
            self._resolve_steps(k0, step.reshape(tb, -1), within.reshape(tb, -1))
        self._next_k = k0 + tb
        # A non-finite valid sample shows in the sums it entered; the flags would be wrong.
        for name, total in (("error", self._sq_sum), ("lifts", self._lift_variation),
                            ("rho, rho_hat", self._est_sq_sum)):
            bad = np.flatnonzero(~np.isfinite(total.reshape(-1, n)).all(axis=0))
            if len(bad):
                raise ValueError(f"{name}: run {bad[0]} has a non-finite valid sample; "
                                 "mark the samples of a diverged run not valid")

    def _accumulate(self, error, valid, out, pos_sq):
        """Sums of |e| and e² of a chunk; its out-of-band flags and ‖e_xyz‖² into the views.

        ``valid`` is None when every sample of the chunk is valid.
        """
        abs_error = np.abs(error, out=self._scratch("abs_error", error.shape))
        if valid is None:
            self._n_valid += len(error)
        else:
            self._n_valid += np.count_nonzero(valid, axis=0)
            # A zeroed sample is inside every band and adds nothing to a sum or maximum.
            np.copyto(abs_error, 0.0, where=~valid[:, None, :])
        self._abs_sum += abs_error.sum(axis=0)
        self._sq_sum += np.einsum("kcn,kcn->cn", abs_error, abs_error)
        np.greater(abs_error, self._band, out=out)
        np.einsum("kcn,kcn->kn", abs_error[:, :3], abs_error[:, :3], out=pos_sq)

    def _scratch(self, name: str, shape: tuple[int, ...]) -> np.ndarray:
        """A reused float array of ``shape``: a fresh chunk-sized temporary costs page faults."""
        size = math.prod(shape)
        if name not in self._buffers or self._buffers[name].size < size:
            self._buffers[name] = np.empty(size)
        return self._buffers[name][:size].reshape(shape)

    def _windows(self, k0, out, pos_sq, valid):
        """Last out and last valid sample, and peak position error, of every window in a block."""
        t, n = pos_sq.shape
        a = np.clip(self._start - k0, 0, t)
        b = np.clip(self._end - k0, 0, t)
        # Local index + 1 in the narrowest dtype: the (t, 6, N) product below is the costly step.
        dtype = np.min_scalar_type(t)
        mark = np.arange(1, t + 1, dtype=dtype)[:, None]
        for w in np.flatnonzero((a < b).any(axis=1)):
            if (a[w] == 0).all() and (b[w] == t).all():
                in_mark, in_pos_sq = mark, pos_sq  # the window spans the block in every run
            else:
                inside = (mark > a[w].astype(dtype)) & (mark <= b[w].astype(dtype))
                in_mark, in_pos_sq = np.where(inside, mark, 0), np.where(inside, pos_sq, 0.0)
            last_out = (out * in_mark[:, None, :]).max(axis=0).astype(np.int64)
            last_valid = (in_mark if valid is None
                          else np.where(valid, in_mark, 0)).max(axis=0).astype(np.int64)
            self._last_out[w] = np.where(last_out > 0, k0 + last_out, self._last_out[w])
            self._last_valid[w] = np.where(last_valid > 0, k0 + last_valid, self._last_valid[w])
            np.maximum(self._max_pos_sq[w], in_pos_sq.max(axis=0), out=self._max_pos_sq[w])

    def _lift_variation_add(self, lifts, pair_first, pair_rest):
        """Total variation of a chunk's lifts over consecutive valid samples."""
        step = np.subtract(lifts[1:], lifts[:-1], out=self._scratch("lift_step", lifts[1:].shape))
        np.abs(step, out=step)
        first = np.abs(lifts[0] - self._prev_lifts)
        if pair_rest is None:
            self._n_pairs += len(step)
        else:
            self._n_pairs += np.count_nonzero(pair_rest, axis=0)
            np.copyto(step, 0.0, where=~pair_rest[:, None, :])  # also drops NaN of invalid samples
        self._n_pairs += pair_first
        self._lift_variation += step.sum(axis=(0, 1))
        self._lift_variation += np.where(pair_first, first.sum(axis=0), 0.0)
        self._prev_lifts = lifts[-1].copy()

    def _estimation_add(self, rho, rho_hat, valid, pair_first, pair_rest, within, step):
        """Error sums of a chunk's ρ̂; its converged and step-change flags into the views."""
        err = np.subtract(rho_hat, rho, out=self._scratch("rho_error", rho.shape))
        np.abs(err, out=err)
        if valid is not None:
            np.copyto(err, 0.0, where=~valid[:, None, :])
        self._est_sq_sum += np.einsum("kcn,kcn->cn", err, err)
        np.maximum(self._est_max, err.max(axis=0), out=self._est_max)
        np.less_equal(err, self.estimation_band, out=within)
        step[0] = (np.abs(rho[0] - self._prev_rho) > self.step_threshold) & pair_first
        change = np.subtract(rho[1:], rho[:-1], out=self._scratch("rho_change", rho[1:].shape))
        np.greater(np.abs(change, out=change), self.step_threshold, out=step[1:])
        if valid is not None:
            within &= valid[:, None, :]
            step[1:] &= pair_rest[:, None, :]
        self._prev_rho = rho[-1].copy()

    def _resolve_steps(self, k0, step, within):
        """Close the steps of ρ whose convergence or successor falls in this block.

        ``step`` and ``within`` are (t, 3N) over flattened columns ``c*N + j``. Each open
        step (the one pending from earlier blocks, at local sample 0, and this block's) waits
        from its sample until the next step of its column or the block's end.
        """
        t = len(step)
        # flatnonzero and divmod: 2-D nonzero is ~50x slower on a mostly False array.
        k_new, col_new = np.divmod(np.flatnonzero(step), step.shape[1])
        col_old = np.flatnonzero(self._pending >= 0)
        if not len(k_new) and not len(col_old):
            return
        col = np.concatenate([col_old, col_new])
        begin = np.concatenate([np.zeros_like(col_old), k_new])
        k_step = np.concatenate([self._pending[col_old], k0 + k_new])
        # Stable sort: a pending step comes before a new step at local sample 0, which ends it.
        order = np.lexsort((begin, col))
        col, begin, k_step = col[order], begin[order], k_step[order]
        last = np.append(col[1:] != col[:-1], True)
        end = np.where(last, t, np.roll(begin, -1))
        dtype = np.min_scalar_type(t)
        candidates = within[:, col]  # (t, open steps)
        candidates &= np.arange(t, dtype=dtype)[:, None] >= begin.astype(dtype)
        first = candidates.argmax(axis=0)  # first converged sample from the step on, if any
        found = candidates[first, np.arange(len(col))] & (first < end)
        closed = found | ~last
        k_converged = np.where(found, k0 + first, -1)
        self._steps.append(np.stack([col, k_step, k_converged])[:, closed])
        self._pending[col] = -1
        self._pending[col[~closed]] = k_step[~closed]

    def result(self) -> list[dict[str, Any]]:
        """Metrics of every run so far, one JSON-ready dict per run.

        Returns
        -------
        list of dict
            ``result()[j]`` has the keys ``events``, ``settling_time_s``,
            ``fault_recovery_time_s``, ``max_deviation_m``, ``rmse``, ``iae``,
            ``chattering_N_per_s``, ``saturation_fraction`` and ``fault_estimation``
            (definitions in docs/metrics.md). Times in s, position errors in m, angles in rad,
            lifts in N; None where a metric is undefined: never settled or recovered, no
            valid sample in a window, an input not given.
        """
        inputs = self._inputs or {"lifts": False, "saturated": False, "rho_hat": False}
        dt = self.dt
        recovery = np.where(self._last_out == 0, 0.0,
                            self._last_out * dt - self._t_open[:, None, :])
        unsettled = (self._last_valid[:, None, :] == 0) | (
            (self._last_out > 0) & (self._last_out == self._last_valid[:, None, :]))
        recovery = np.where(unsettled, np.nan, recovery)
        deviation = np.where(self._last_valid > 0, np.sqrt(self._max_pos_sq), np.nan)
        with np.errstate(invalid="ignore", divide="ignore"):
            rmse = np.sqrt(self._sq_sum / self._n_valid)
            est_rmse = np.sqrt(self._est_sq_sum / self._n_valid)
            chattering = self._lift_variation / (self._n_pairs * dt)
            saturation = self._n_saturated / self._n_valid
        has_valid = self._n_valid > 0
        steps = self._closed_steps()

        results = []
        for j, run in enumerate(self.events):
            n_events = len(run)
            metrics = {
                "events": [{"t": t, "label": label} for t, label in run],
                "settling_time_s": {ch: _number(recovery[0, c, j])
                                    for c, ch in enumerate(CHANNELS)},
                "fault_recovery_time_s": {
                    ch: [_number(v) for v in recovery[1:n_events + 1, c, j]]
                    for c, ch in enumerate(CHANNELS)},
                "max_deviation_m": [_number(v) for v in deviation[1:n_events + 1, j]],
                "rmse": {ch: _number(rmse[c, j]) for c, ch in enumerate(CHANNELS)},
                "iae": {ch: float(self._abs_sum[c, j] * dt) for c, ch in enumerate(CHANNELS)},
                "chattering_N_per_s": _number(chattering[j]) if inputs["lifts"] else None,
                "saturation_fraction": _number(saturation[j]) if inputs["saturated"] else None,
                "fault_estimation": None,
            }
            if inputs["rho_hat"]:
                metrics["fault_estimation"] = {}
                for c, ch in enumerate(FAULT_CHANNELS):
                    k_step, k_converged = steps[c * self.n_runs + j]
                    metrics["fault_estimation"][ch] = {
                        "rmse": _number(est_rmse[c, j]),
                        "max_error": float(self._est_max[c, j]) if has_valid[j] else None,
                        "delay_s": [None if kc < 0 else float((kc - ks) * dt)
                                    for ks, kc in zip(k_step, k_converged)],
                        "step_times_s": [float(ks * dt) for ks in k_step],
                    }
            results.append(metrics)
        return results

    def _closed_steps(self) -> dict[int, tuple[list[int], list[int]]]:
        """Step and convergence sample indices per flattened column, a pending step as never."""
        col_pending = np.flatnonzero(self._pending >= 0)
        pending = np.stack([col_pending, self._pending[col_pending],
                            np.full_like(col_pending, -1)])
        col, k_step, k_converged = np.concatenate([*self._steps, pending], axis=1)
        order = np.lexsort((k_step, col))
        col, k_step, k_converged = col[order], k_step[order], k_converged[order]
        bounds = np.searchsorted(col, np.arange(3 * self.n_runs + 1))
        return {i: (k_step[lo:hi].tolist(), k_converged[lo:hi].tolist())
                for i, (lo, hi) in enumerate(zip(bounds[:-1], bounds[1:]))}


def metrics_from_series(dt: float, events: list[tuple[float, str]], error: ArrayLike,
                        lifts: ArrayLike | None = None, saturated: ArrayLike | None = None,
                        rho: ArrayLike | None = None,
                        rho_hat: ArrayLike | None = None) -> dict[str, Any]:
    """Metrics of one run from its whole series.

    Parameters
    ----------
    dt : float
        Sample period (s).
    events : list of (float, str)
        The run's events ``(t, label)``, sorted by time (s).
    error : array_like, shape (T, 6)
        True state minus reference: x, y, z (m), roll, pitch, yaw (rad, wrapped).
    lifts : array_like, shape (T, 4), optional
        Rotor lifts (N).
    saturated : array_like of bool, shape (T,), optional
        Any rotor at a limit or the mixer desaturated.
    rho, rho_hat : array_like, shape (T, 3), optional
        True and estimated loss of effectiveness of roll, pitch, yaw.

    Returns
    -------
    dict
        As one entry of :meth:`MetricsAccumulator.result`.
    """
    accumulator = MetricsAccumulator(dt, [events])
    series = [None if x is None else np.asarray(x)[..., None]
              for x in (error, lifts, saturated, rho, rho_hat)]
    accumulator.update(0, *series)
    return accumulator.result()[0]


def _positive(value: Any, name: str, unit: str) -> float:
    """``value`` as a finite float > 0, else ValueError naming the parameter."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name}: must be a number, got {type(value).__name__} {value!r}")
    if not (math.isfinite(value) and value > 0):
        unit = f" ({unit})" if unit else ""
        raise ValueError(f"{name}: must be finite and > 0{unit}, got {value}")
    return float(value)


def _checked_events(events: Any) -> list[list[tuple[float, str]]]:
    """The per-run event lists as lists of (float, str), checked to be sorted and >= 0."""
    if isinstance(events, (str, bytes)) or not isinstance(events, Sequence) or not events:
        raise ValueError("events: must be a non-empty list with one event list per run")
    checked = []
    for j, run in enumerate(events):
        if isinstance(run, (str, bytes)) or not isinstance(run, Sequence):
            raise ValueError(f"events[{j}]: must be a list of (t, label), got {run!r}")
        previous = 0.0
        checked.append([])
        for i, event in enumerate(run):
            where = f"events[{j}][{i}]"
            if not isinstance(event, Sequence) or len(event) != 2 or not isinstance(event[1], str):
                raise ValueError(f"{where}: must be a (t, label) pair, got {event!r}")
            t = event[0]
            if isinstance(t, bool) or not isinstance(t, (int, float, np.integer, np.floating)) \
                    or not math.isfinite(t) or t < previous:
                raise ValueError(f"{where}: time must be a finite number >= {previous:g} s "
                                 f"(events sorted, none before 0), got {t!r}")
            previous = float(t)
            checked[-1].append((previous, event[1]))
    return checked


def _block(value: ArrayLike | None, name: str, middle: tuple[int, ...], n_runs: int,
           tb: int | None = None, dtype: DTypeLike = float) -> np.ndarray | None:
    """``value`` as an array of shape (Tb, *middle, N), or None; ValueError on a wrong shape."""
    if value is None:
        return None
    array = np.asarray(value, dtype=dtype)
    if array.ndim != 2 + len(middle) or array.shape[1:] != (*middle, n_runs) \
            or (tb is not None and array.shape[0] != tb):
        expected = ", ".join(["Tb" if tb is None else str(tb), *map(str, middle), str(n_runs)])
        raise ValueError(f"{name}: expected shape ({expected}), got {array.shape}")
    return array


def _number(value: float) -> float | None:
    """A metric as a JSON number, None where it is undefined (NaN)."""
    return None if np.isnan(value) else float(value)


def estimation_after_steps(dt: float, rho: ArrayLike, rho_hat: ArrayLike, *,
                           settle_s: float = 0.5, step_threshold: float = 0.01,
                           rmse_from_s: float | None = None) -> dict[str, dict[str, Any]]:
    """How well a fault estimate holds once it has had time to converge, per channel.

    For every step change of the true ρ (a sample with ``|Δρ| > step_threshold``), the largest
    ``|ρ̂ − ρ|`` from ``settle_s`` after the step until the next step (or the end):
    ``worst_after_settle`` (the largest of those, None without a step) and ``per_step``.
    ``max_error`` is the largest error over the whole run (what a healthy channel is judged
    by) and ``rmse_from`` the RMS error from ``rmse_from_s`` on (default: the first step).

    Parameters
    ----------
    dt : float
        Sample period (s).
    rho, rho_hat : array_like, shape (T, 3)
        True and estimated loss of effectiveness of roll, pitch, yaw.
    """
    rho, rho_hat = np.asarray(rho, float), np.asarray(rho_hat, float)
    err = np.abs(rho_hat - rho)
    settle = int(round(settle_s / dt))
    out = {}
    for c, name in enumerate(FAULT_CHANNELS):
        steps = list(np.flatnonzero(np.abs(np.diff(rho[:, c])) > step_threshold) + 1)
        bounds = steps + [len(rho)]
        per_step = [float(err[a + settle:b, c].max()) if a + settle < b else None
                    for a, b in zip(bounds[:-1], bounds[1:])]
        start = (int(round(rmse_from_s / dt)) if rmse_from_s is not None
                 else (steps[0] if steps else 0))
        out[name] = {
            "step_times_s": [k * dt for k in steps],
            "per_step": per_step,
            "worst_after_settle": max((v for v in per_step if v is not None), default=None),
            "max_error": float(err[:, c].max()),
            "rmse_from": float(np.sqrt(np.mean(err[start:, c] ** 2))) if start < len(rho) else None,
        }
    return out
