"""PNG figures of simulated runs: one run's figures, and overlays of several methods.

:func:`write_run_figures` draws one run (tracking of position and attitude against the
target and its settling band, rotor lifts or virtual inputs, faults and disturbances, the
controller's internals, a one-page summary); :func:`write_overlay_figures` draws several
methods on the same scenario, channel by channel, like the paper's Figures 5-12.

A run is any object with ``t``, ``series``, ``windows``, ``events``, ``metrics`` and
``scenario.plant`` as :class:`aerial_ftc.core.simulate.RunResult` has them. Figures use
matplotlib's object API on the Agg canvas: no pyplot state, so they are safe to draw from
several threads. Long series are min/max decimated to at most :data:`MAX_POINTS` points per
line, so noise and chattering envelopes stay visible and a figure draws in well under a second.
"""

from __future__ import annotations

import math
import pathlib
from dataclasses import dataclass

import matplotlib.image as mimage
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from .core.metrics import ATTITUDE_BAND_RAD, POSITION_BAND_M
from .core.model import PLANTS, plant_factory, takes_lifts
from .core.rotations import wrap_angle

#: Points per plotted line at most; longer series are min/max decimated.
MAX_POINTS = 5000
DPI = 150
PANELS_SIZE_IN = (10.0, 7.0)
SUMMARY_SIZE_IN = (11.0, 8.0)
OVERLAY_SIZE_IN = (10.0, 6.0)
RHO_OVERLAY_SIZE_IN = (10.0, 4.5)

FAULT_CHANNELS = ("roll", "pitch", "yaw")
# Shading of the windows by kind; the data lines avoid these colours.
WINDOW_STYLE = {"fault": ("tab:red", 0.13), "arm": ("tab:green", 0.16),
                "disturbance": ("tab:purple", 0.12)}
_OTHER_WINDOW = ("tab:gray", 0.15)
LINE_COLORS = ("tab:blue", "tab:orange", "tab:brown", "tab:cyan", "tab:pink", "tab:olive",
               "tab:gray", "navy")
TARGET_STYLE = {"color": "black", "ls": "--", "lw": 1.1}
BAND_STYLE = {"color": "0.55", "alpha": 0.3, "lw": 0}
LIMIT_STYLE = {"color": "0.25", "ls": "--", "lw": 1.0}


class FigureInputError(ValueError):
    """A run object lacks something a figure needs, or has it in the wrong shape."""


@dataclass(frozen=True)
class _Channel:
    index: int          # column of state[:, :6] and of the target
    label: str
    unit: str
    band: float         # settling band, in ``unit``
    error_scale: float  # error axis = error * error_scale, in ``error_unit``
    error_unit: str


CHANNELS = {
    "x": _Channel(0, "x", "m", POSITION_BAND_M, 100.0, "cm"),
    "y": _Channel(1, "y", "m", POSITION_BAND_M, 100.0, "cm"),
    "z": _Channel(2, "z", "m", POSITION_BAND_M, 100.0, "cm"),
    "roll": _Channel(3, r"roll $\phi$", "rad", ATTITUDE_BAND_RAD, 1.0, "rad"),
    "pitch": _Channel(4, r"pitch $\theta$", "rad", ATTITUDE_BAND_RAD, 1.0, "rad"),
    "yaw": _Channel(5, r"yaw $\psi$", "rad", ATTITUDE_BAND_RAD, 1.0, "rad"),
}

# name: (columns, required); columns None = 1-D. ``command`` is (T, 4) or (T, 6) by plant,
# checked after the plant is known.
_SERIES = {"state": (12, True), "measured": (12, True), "reference": (8, True),
           "command": (None, True), "saturated": (None, True), "rho": (3, True),
           "arm_disturbance": (6, True), "external_disturbance": (6, True),
           "rho_hat": (3, False), "d_hat": (3, False), "sliding_surface": (6, False),
           "adaptive_gain": (6, False)}


@dataclass
class _Run:
    """A validated view of a run object with derived arrays the figures share."""

    t: np.ndarray
    series: dict
    windows: list            # merged: (t0, t1, kind, legend label)
    events: list
    metrics: dict
    plant: str
    lift_max: float | None
    target: np.ndarray       # (T, 6): x_d y_d z_d, 0, 0, yaw_d
    error: np.ndarray        # (T, 6): true state - target, angles wrapped
    measured_error: np.ndarray

    @property
    def span(self) -> tuple[float, float]:
        return float(self.t[0]), float(self.t[-1])

    @property
    def lifts(self) -> bool:
        """The plant takes rotor lifts (its command is L1..L4, with limits to draw)."""
        return self.lift_max is not None

    def settling(self, ch: str) -> float | None:
        return (self.metrics.get("settling_time_s") or {}).get(ch)


# ------------------------------------------------------------------------------- public API

def write_run_figures(run, out_dir) -> list[pathlib.Path]:
    """Write the figures of one run as PNG files into ``out_dir`` (created if missing).

    Parameters
    ----------
    run : RunResult or any object with the same attributes
        ``t`` (T,) s; ``series`` with ``state``, ``measured`` (T, 12), ``reference`` (T, 8),
        ``command`` (T, 4) lifts in N or (T, 6) virtual inputs, ``saturated`` (T,),
        ``rho`` (T, 3), ``arm_disturbance``, ``external_disturbance`` (T, 6) and optionally
        ``rho_hat``, ``d_hat`` (T, 3), ``sliding_surface``, ``adaptive_gain`` (T, 6);
        ``windows`` [(t0, t1, kind, label)]; ``events`` [(t, label)]; ``metrics`` dict;
        ``scenario.plant.lift_max`` (N, needed by a plant of rotor lifts).
    out_dir : str or os.PathLike

    Returns
    -------
    list of pathlib.Path
        ``position.png``, ``attitude.png``, ``lifts.png`` (quadrotor) or ``inputs.png``
        (decoupled plant), ``faults.png``, ``summary.png`` and, when the run has
        ``sliding_surface`` or ``adaptive_gain``, ``internals.png``.

    Raises
    ------
    FigureInputError
        A required attribute or series is missing or has the wrong shape.
    """
    view = _view(run)
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    figures = [("position.png", _tracking_figure(view, ("x", "y", "z"), "Position")),
               ("attitude.png", _tracking_figure(view, ("roll", "pitch", "yaw"), "Attitude")),
               ("lifts.png" if view.lifts else "inputs.png", _inputs_figure(view)),
               ("faults.png", _faults_figure(view)),
               ("summary.png", _summary_figure(view))]
    if "sliding_surface" in view.series or "adaptive_gain" in view.series:
        figures.append(("internals.png", _internals_figure(view)))
    return [_save(fig, out / name) for name, fig in figures]


def write_overlay_figures(runs: dict, out_dir, prefix: str = "compare") -> list[pathlib.Path]:
    """Overlay several methods' runs of one scenario, channel by channel (paper Figs. 5-12).

    Parameters
    ----------
    runs : dict of str to run object
        Method label (legend text, e.g. ``"ANFTSM"``, ``"SMC [41]"``) to its run, each as
        :func:`write_run_figures` takes it. The first run's target and true ρ are drawn; the
        shaded windows are those of every run.
    out_dir : str or os.PathLike
        Created if missing.
    prefix : str
        File name prefix.

    Returns
    -------
    list of pathlib.Path
        ``{prefix}_x.png`` ... ``{prefix}_yaw.png`` (trajectories vs the target, with the
        error zoomed to the band below) and, when any run has ``rho_hat``,
        ``{prefix}_rho_roll.png``, ``{prefix}_rho_pitch.png``, ``{prefix}_rho_yaw.png``
        (true ρ and each method's ρ̂).

    Raises
    ------
    FigureInputError
        ``runs`` is empty, or a run lacks what a figure needs.
    """
    if not runs:
        raise FigureInputError("runs is empty: give at least one {label: run}")
    entries = [(str(label), _view(run, f"runs[{label!r}]"), LINE_COLORS[i % len(LINE_COLORS)])
               for i, (label, run) in enumerate(runs.items())]
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    scenario = entries[0][1].metrics.get("scenario")
    scenario = f" — {scenario}" if scenario else ""
    figures = []
    for ch in CHANNELS:
        fig = _figure(OVERLAY_SIZE_IN)
        ax, ax_err = fig.subplots(2, 1, sharex=True, height_ratios=(3, 2))
        _tracking_axes(ax, ax_err, entries, ch)
        ax.set_title(f"Tracking of {CHANNELS[ch].label}{scenario}")
        _figure_legend(fig, (ax, ax_err))
        figures.append((f"{prefix}_{ch}.png", fig))
    if any("rho_hat" in view.series for _, view, _ in entries):
        for c, ch in enumerate(FAULT_CHANNELS):
            fig = _figure(RHO_OVERLAY_SIZE_IN)
            ax = fig.subplots()
            _rho_axes(ax, entries, [c])
            ax.set_title(f"Fault estimation, {CHANNELS[ch].label} channel{scenario}")
            ax.set_xlabel("time (s)")
            _figure_legend(fig, (ax,))
            figures.append((f"{prefix}_rho_{ch}.png", fig))
    return [_save(fig, out / name) for name, fig in figures]


def envelope(t, y, max_points: int = MAX_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """Min/max decimation of one series to at most ``max_points`` samples.

    The series is cut into ``max_points // 2`` equal bins (or fewer); each bin keeps its
    minimum and maximum sample, in time order, so the drawn line covers the same envelope as
    the full series. NaN samples are skipped unless a whole bin is NaN (the line then breaks).

    Parameters
    ----------
    t, y : array_like, shape (T,)
    max_points : int, >= 2

    Returns
    -------
    (t_kept, y_kept) : two arrays of the same length, <= max_points
    """
    t, y = np.asarray(t, dtype=float), np.asarray(y, dtype=float)
    n = len(y)
    if max_points < 2:
        raise ValueError(f"max_points must be >= 2, got {max_points}")
    if n <= max_points:
        return t, y
    per_bin = -(-n // (max_points // 2))
    bins = -(-n // per_bin)
    idx = np.minimum(np.arange(bins * per_bin), n - 1).reshape(bins, per_bin)
    vals = y[idx]
    nan = np.isnan(vals)
    rows = np.arange(bins)
    lo = idx[rows, np.where(nan, np.inf, vals).argmin(axis=1)]
    hi = idx[rows, np.where(nan, -np.inf, vals).argmax(axis=1)]
    keep = np.sort(np.stack([lo, hi], axis=1), axis=1).ravel()
    return t[keep], y[keep]


# ------------------------------------------------------------------------- input checking

def _view(run, name: str = "run") -> _Run:
    for attr in ("t", "series", "windows", "events", "metrics"):
        if not hasattr(run, attr):
            raise FigureInputError(f"{name} has no attribute {attr!r}")
    t = np.asarray(run.t, dtype=float)
    if t.ndim != 1 or len(t) < 2:
        raise FigureInputError(f"{name}.t must be 1-D with at least 2 samples, "
                               f"got shape {t.shape}")
    metrics = dict(run.metrics or {})
    series = {}
    for key, (cols, required) in _SERIES.items():
        if key not in run.series:
            if required:
                raise FigureInputError(f"{name}.series has no {key!r}")
            continue
        a = np.asarray(run.series[key], dtype=bool if key == "saturated" else float)
        shape = (len(t),) if cols is None else (len(t), cols)
        if a.shape != shape and not (key == "command" and a.ndim == 2 and len(a) == len(t)):
            raise FigureInputError(f"{name}.series[{key!r}] must have shape {shape} "
                                   f"(T = len(t)), got {a.shape}")
        series[key] = a
    plant = metrics.get("plant") or next(
        (p for p, factory in PLANTS.items() if series["command"].shape[1:] == (factory.n_inputs,)),
        None)
    try:
        n_inputs = plant_factory(plant).n_inputs
    except (KeyError, LookupError, ValueError, AttributeError):
        raise FigureInputError(f"{name}.metrics['plant'] must be one of {tuple(PLANTS)} or a "
                               f"plant's module:Class, got {plant!r}") from None
    if series["command"].shape[1:] != (n_inputs,):
        raise FigureInputError(f"{name}.series['command'] must be (T, {n_inputs}) on the "
                               f"{plant} plant, got {series['command'].shape}")
    lift_max = None
    if takes_lifts(plant):
        try:
            lift_max = float(run.scenario.plant.lift_max)
        except (AttributeError, KeyError, TypeError) as exc:
            raise FigureInputError(f"{name}.scenario.plant.lift_max (N) is needed to draw "
                                   f"the rotor lift limits of the {plant} plant") from exc
    target = np.zeros((len(t), 6))
    target[:, 0:3] = series["reference"][:, 0:3]
    target[:, 5] = series["reference"][:, 3]
    events = [(float(te), str(label)) for te, label in run.events]
    return _Run(t, series, _merge_windows(run.windows), events, metrics, plant, lift_max, target,
                _error(series["state"], target), _error(series["measured"], target))


def _error(state: np.ndarray, target: np.ndarray) -> np.ndarray:
    e = state[:, :6] - target
    e[:, 3:] = wrap_angle(e[:, 3:])
    return e


def _merge_windows(windows) -> list[tuple[float, float, str, str]]:
    """One shaded span per (kind, t0, t1): simultaneous faults on several channels share it."""
    merged: dict[tuple, list[str]] = {}
    for t0, t1, kind, label in windows:
        labels = merged.setdefault((float(t0), float(t1), str(kind)), [])
        if str(label) not in labels:
            labels.append(str(label))
    out = []
    for (t0, t1, kind), labels in merged.items():
        text = ", ".join(labels)
        out.append((t0, t1, kind, text if kind in text else f"{kind}: {text}"))
    return sorted(out)


# ------------------------------------------------------------------------- figure helpers

def _figure(size) -> Figure:
    fig = Figure(figsize=size, dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def save_png(fig: Figure, path: pathlib.Path, dpi: float = DPI) -> pathlib.Path:
    """Draw ``fig`` once and write it as a PNG: the same pixels as ``fig.savefig(path,
    dpi=dpi)``, in about 0.85 of its time (docs/performance.md, "Figures"). savefig draws a
    figure with a layout engine twice, once without rendering for the layout and once to render
    it; one draw runs the layout at its start and renders. PIL's compression level 3, not its
    default 6: half the encoding time for files about 7 % larger."""
    if not isinstance(fig.canvas, FigureCanvasAgg):
        FigureCanvasAgg(fig)
    fig.set_dpi(dpi)            # as savefig(dpi=) draws it
    fig.canvas.draw()
    mimage.imsave(path, np.asarray(fig.canvas.buffer_rgba()), dpi=dpi,
                  pil_kwargs={"compress_level": 3})
    return pathlib.Path(path)


def _save(fig: Figure, path: pathlib.Path) -> pathlib.Path:
    # An object-API figure is not registered with pyplot; clearing it releases its artists.
    try:
        return save_png(fig, path)
    finally:
        fig.clear()


def _line(ax, t, y, **kwargs):
    return ax.plot(*envelope(t, y), **kwargs)[0]


def _time_axes(ax, views, *, xlabel: bool):
    """Shade every view's windows, mark its events, set grid and time range."""
    drawn = set()
    for view in views:
        for t0, t1, kind, label in view.windows:
            if (t0, t1, kind) in drawn:
                continue
            drawn.add((t0, t1, kind))
            color, alpha = WINDOW_STYLE.get(kind, _OTHER_WINDOW)
            ax.axvspan(t0, t1, color=color, alpha=alpha, lw=0, label=label, zorder=0)
        for te, _ in view.events:
            ax.axvline(te, color="0.35", ls=":", lw=0.8, label="event", zorder=0.5)
        if view.metrics.get("diverged_at_s") is not None:
            ax.axvline(view.metrics["diverged_at_s"], color="black", lw=1.5, label="diverged")
    ax.set_xlim(min(v.span[0] for v in views), max(v.span[1] for v in views))
    ax.grid(True, alpha=0.35)
    if xlabel:
        ax.set_xlabel("time (s)")


def _figure_legend(fig, axes, ncols: int = 4, only=None):
    """One legend above the panels, each label once (``only``: keep just these labels)."""
    handles, labels = [], []
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in labels and (only is None or lab in only):
                handles.append(h)
                labels.append(lab)
    if handles:
        fig.legend(handles, labels, loc="outside lower center", ncols=min(ncols, len(labels)),
                   fontsize=8, frameon=False)


def _shading_labels(view) -> set[str]:
    """Legend labels of what :func:`_time_axes` draws."""
    return {label for *_, label in view.windows} | {"event", "diverged"}


def _saturation_strip(ax, view):
    """Mark the samples where the mixer had to give something up: a strip along the top."""
    sat = view.series["saturated"]
    if not sat.any():
        return
    t = view.t
    dt = float(np.median(np.diff(t)))
    edges = np.diff(np.r_[0, sat.astype(np.int8), 0])
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    # every span at least ~2 px wide so a lone saturated step shows; spans that then touch
    # become one, so chattering saturation stays cheap to draw
    t0 = t[starts]
    t1 = np.maximum(t[stops - 1] + dt, t0 + (t[-1] - t[0]) / 500)
    apart = t0[1:] > t1[:-1]
    t0, t1 = t0[np.r_[True, apart]], np.maximum.accumulate(t1)[np.r_[apart, True]]
    ax.broken_barh(list(zip(t0, t1 - t0)), (0.95, 0.05), transform=ax.get_xaxis_transform(),
                   color="black", label=f"saturated ({100 * sat.mean():.2g} % of steps)")


def _title(view, what: str) -> str:
    m = view.metrics
    parts = [what, m.get("scenario"), "/".join(str(m[k]) for k in ("controller", "observer")
                                              if m.get(k)), f"{view.plant} plant"]
    title = " — ".join(str(p) for p in parts if p)
    status = getattr(m.get("status"), "value", m.get("status"))   # a Status or its value
    if status and status != "ok":
        at = m.get("diverged_at_s")
        title += f" — {str(status).upper()}" + (f" at {at:.2f} s" if at is not None else "")
    return title


def _percent(fraction):
    return None if fraction is None else 100.0 * fraction


def _fmt(value, spec: str = ".2f", unit: str = "") -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "—"
    return f"{value:{spec}}{unit}"


# ------------------------------------------------------------------------- panels

def _tracking_axes(ax, ax_err, entries, ch: str):
    """Trajectories of ``ch`` vs the target and band (ax), their error zoomed to the band.

    ``entries`` is [(label, view, color)]; the first view's target is drawn. A single entry
    also shows the measured (noisy) error, faintly.
    """
    c = CHANNELS[ch]
    first = entries[0][1]
    band, scale = c.band, c.error_scale
    tt, target = envelope(first.t, first.target[:, c.index])
    ax.fill_between(tt, target - band, target + band, **BAND_STYLE,
                    label=f"±{_fmt(band * scale, 'g')} {c.error_unit} band")
    ax.plot(tt, target, **TARGET_STYLE, label="target")
    ax_err.axhspan(-band * scale, band * scale, **BAND_STYLE)
    for sign in (-1, 1):   # over the lines: noise may be wider than the band
        ax_err.axhline(sign * band * scale, **TARGET_STYLE, zorder=4)
    ax_err.axhline(0, color="black", lw=0.6)
    tails = []
    for label, view, color in entries:
        if len(entries) == 1:
            _line(ax_err, view.t, view.measured_error[:, c.index] * scale,
                  color="lightsteelblue", lw=0.5, label="measured (with noise)")
        _line(ax, view.t, view.series["state"][:, c.index], color=color, lw=1.4, label=label)
        _line(ax_err, view.t, view.error[:, c.index] * scale, color=color, lw=1.1)
        tails.append(_settled_error(view, ch) * scale)
    # zoom: the error after settling, at least ±3 bands and at most ±10 bands
    lim = float(np.clip(1.15 * np.nanmax(tails, initial=0.0), 3 * band * scale,
                        10 * band * scale))
    ax_err.set_ylim(-lim, lim)
    ax.set_ylabel(f"{c.label} ({c.unit})")
    ax_err.set_ylabel(f"error ({c.error_unit})")
    settled = [_fmt(view.settling(ch), ".2f", " s") for _, view, _ in entries]
    if len(entries) > 1:
        settled = [f"{label} {text}" for (label, _, _), text in zip(entries, settled)]
    ax_err.set_title("error (zoom); settled: " + ", ".join(settled), fontsize=8)
    _time_axes(ax, [v for _, v, _ in entries], xlabel=False)
    _time_axes(ax_err, [v for _, v, _ in entries], xlabel=True)


def _settled_error(view, ch: str) -> float:
    """Largest |error| after the settling time (or after the first fifth of the run)."""
    c = CHANNELS[ch]
    ts = view.settling(ch)
    if ts is None:
        ts = view.t[0] + 0.2 * (view.t[-1] - view.t[0])
    e = np.abs(view.error[view.t >= ts, c.index])
    e = e[np.isfinite(e)]
    return float(e.max()) if len(e) else 0.0


def _rho_axes(ax, entries, columns):
    """True ρ of the first view and each view's ρ̂, for the fault channels in ``columns``."""
    first = entries[0][1]
    several = len(columns) > 1     # several channels: one colour per channel, ρ̂ dashed
    drawn = [first.series["rho"][:, columns]]
    for c in columns:
        suffix = f" {FAULT_CHANNELS[c]}" if several else ""
        _line(ax, first.t, first.series["rho"][:, c], color=LINE_COLORS[c] if several else "black",
              lw=1.6, zorder=3, label=rf"true $\rho${suffix}")
        for label, view, color in entries:
            if "rho_hat" not in view.series:
                continue
            text = rf"$\hat\rho${suffix}" if len(entries) == 1 else rf"$\hat\rho$ {label}"
            _line(ax, view.t, view.series["rho_hat"][:, c], lw=0.9, ls="--" if several else "-",
                  color=LINE_COLORS[c] if several else color, label=text)
            drawn.append(view.series["rho_hat"][:, [c]])
    values = np.concatenate([d.ravel() for d in drawn])
    values = values[np.isfinite(values)]
    ax.set_ylim(min(-0.03, 1.15 * values.min(initial=0.0)),
                min(1.05, max(0.25, 1.15 * values.max(initial=0.0))))
    ax.set_ylabel(r"loss of effectiveness $\rho$ (–)")
    _time_axes(ax, [v for _, v, _ in entries], xlabel=False)


def _lift_limits(ax, view, lifts, headroom: float):
    """Dashed lines at 0 and lift_max, with room above for the saturation strip (a legend)."""
    lm = view.lift_max
    ax.axhline(0.0, **LIMIT_STYLE, label=f"lift limits 0 and {lm:g} N")
    ax.axhline(lm, **LIMIT_STYLE)
    finite = lifts[np.isfinite(lifts)]
    ax.set_ylim(min(-0.06 * lm, finite.min(initial=0.0)),
                max((1 + headroom) * lm, finite.max(initial=lm)))


def _inputs_axes(ax, view, k: int):
    """Command column k: a rotor lift with its limits, or a virtual input."""
    if view.lifts:
        _line(ax, view.t, view.series["command"][:, k], color=LINE_COLORS[k], lw=0.9)
        _lift_limits(ax, view, view.series["command"][:, k], headroom=0.12)
        ax.set_ylabel(f"$L_{k + 1}$ (N)")
        ax.set_title(f"rotor {k + 1}", fontsize=9)
    else:
        unit = "N" if k < 3 else "rad/s²"
        _line(ax, view.t, view.series["command"][:, k], color=LINE_COLORS[k % 3], lw=0.9)
        ax.set_ylabel(f"$u_{k + 1}$ ({unit})")
        ax.set_title(f"u{k + 1} ({list(CHANNELS.values())[k].label})", fontsize=9)
    _saturation_strip(ax, view)
    _time_axes(ax, [view], xlabel=False)


# ------------------------------------------------------------------------- figures

def _tracking_figure(view, channels, what: str) -> Figure:
    fig = _figure(PANELS_SIZE_IN)
    axes = fig.subplots(2, 3, sharex=True, height_ratios=(3, 2))
    for j, ch in enumerate(channels):
        _tracking_axes(axes[0, j], axes[1, j], [("true state", view, LINE_COLORS[0])], ch)
        axes[0, j].set_title(CHANNELS[ch].label)
    fig.suptitle(_title(view, what))
    _figure_legend(fig, axes.ravel(), ncols=5)
    return fig


def _inputs_figure(view) -> Figure:
    fig = _figure(PANELS_SIZE_IN)
    n = view.series["command"].shape[1]
    axes = fig.subplots(2, n // 2, sharex=True)
    for k, ax in enumerate(axes.ravel()):
        _inputs_axes(ax, view, k)
    for ax in axes[-1]:
        ax.set_xlabel("time (s)")
    m = view.metrics
    what = "Rotor lifts" if view.lifts else "Virtual inputs"
    numbers = [f"{text} {_fmt(value, spec, unit)}" for text, value, spec, unit in (
        ("chattering", m.get("chattering_N_per_s"), ".0f", " N/s"),
        ("saturated", _percent(m.get("saturation_fraction")), ".2g", " % of steps"))
        if value is not None]
    fig.suptitle(_title(view, what) + ("\n" + ", ".join(numbers) if numbers else ""))
    _figure_legend(fig, axes.ravel(), ncols=6)
    return fig


def _faults_figure(view) -> Figure:
    fig = _figure(PANELS_SIZE_IN)
    axes = fig.subplots(3, 3, sharex=True)
    dist = view.series["arm_disturbance"] + view.series["external_disturbance"]
    for c, ch in enumerate(FAULT_CHANNELS):
        ax_rho, ax_rot, ax_lin = axes[c]
        _rho_axes(ax_rho, [("", view, LINE_COLORS[0])], [c])
        ax_rho.set_title(rf"$\rho$ {ch}", fontsize=9)
        ax_rho.set_ylabel(r"$\rho$ (–)")
        _line(ax_rot, view.t, dist[:, 3 + c], color="black", lw=0.9, zorder=3,
              label=r"true $\tau + d$")
        if "d_hat" in view.series:
            _line(ax_rot, view.t, view.series["d_hat"][:, c], color=LINE_COLORS[0], lw=0.8,
                  label=r"$\hat d$ (estimate)")
        ax_rot.set_title(rf"$\tau + d$ on {ch}", fontsize=9)
        ax_rot.set_ylabel("rad/s²")
        _time_axes(ax_rot, [view], xlabel=c == 2)
        lin = "xyz"[c]
        _line(ax_lin, view.t, dist[:, c], color="black", lw=0.9, label=r"true $\tau + d$")
        ax_lin.set_title(rf"$\tau + d$ on {lin}", fontsize=9)
        ax_lin.set_ylabel("m/s²")
        _time_axes(ax_lin, [view], xlabel=c == 2)
    axes[2, 0].set_xlabel("time (s)")
    fig.suptitle(_title(view, "Faults and disturbances"))
    _figure_legend(fig, axes.ravel(), ncols=6)
    return fig


def _internals_figure(view) -> Figure:
    # s in velocity units, D̂ in acceleration units, as the ROS topics carry them
    # (docs/ros.md, Topics)
    rows = [(key, text, units) for key, text, units in (
        ("sliding_surface", "sliding surface $s$", ("m/s", "rad/s")),
        ("adaptive_gain", r"adaptive gain $\hat D$", ("m/s²", "rad/s²"))) if key in view.series]
    fig = _figure(PANELS_SIZE_IN)
    axes = fig.subplots(len(rows), 2, sharex=True, squeeze=False)
    for r, (key, text, units) in enumerate(rows):
        for half, names in enumerate((("x", "y", "z"), FAULT_CHANNELS)):
            unit = units[half]
            ax = axes[r, half]
            for j, ch in enumerate(names):
                _line(ax, view.t, view.series[key][:, 3 * half + j], color=LINE_COLORS[j], lw=0.9,
                      label=CHANNELS[ch].label)
            ax.set_title(f"{text}, {'translation' if half == 0 else 'rotation'}", fontsize=9)
            ax.set_ylabel(unit)
            ax.legend(fontsize=7, loc="upper right")
            _time_axes(ax, [view], xlabel=r == len(rows) - 1)
    fig.suptitle(_title(view, "Controller internals"))
    _figure_legend(fig, axes.ravel(), ncols=6, only=_shading_labels(view))
    return fig


def _summary_figure(view) -> Figure:
    fig = _figure(SUMMARY_SIZE_IN)
    axes = fig.subplots(3, 2)
    ax_pos, ax_err = axes[0]
    ax_att, ax_in = axes[1]
    ax_rho, ax_text = axes[2]
    for j, ch in enumerate(("x", "y", "z")):
        _line(ax_pos, view.t, view.series["state"][:, j], color=LINE_COLORS[j], lw=1.3, label=ch)
        _line(ax_pos, view.t, view.target[:, j], color=LINE_COLORS[j], ls="--", lw=0.9)
    ax_pos.set_ylabel("position (m)")
    ax_pos.set_title("position (dashed: target)", fontsize=9)

    norm_cm = 100 * np.linalg.norm(view.error[:, 0:3], axis=1)
    _line(ax_err, view.t, np.maximum(norm_cm, 1e-3), color=LINE_COLORS[0], lw=1.1,
          label="|e| position")
    ax_err.axhline(100 * POSITION_BAND_M, **TARGET_STYLE, label=f"{100 * POSITION_BAND_M:g} cm")
    ax_err.set_yscale("log")
    ax_err.set_ylabel("position error norm (cm)")
    ax_err.set_title("position error norm (log scale)", fontsize=9)

    for j, ch in enumerate(FAULT_CHANNELS):
        _line(ax_att, view.t, view.series["state"][:, 3 + j], color=LINE_COLORS[j], lw=1.1,
              label=ch)
    _line(ax_att, view.t, view.target[:, 5], color=LINE_COLORS[2], ls="--", lw=0.9)
    ax_att.axhline(0, **TARGET_STYLE)
    ax_att.set_ylabel("attitude (rad)")
    ax_att.set_title("attitude (dashed: target)", fontsize=9)

    n = view.series["command"].shape[1]
    for k in range(n):
        name = f"$L_{k + 1}$" if view.lifts else f"$u_{k + 1}$"
        _line(ax_in, view.t, view.series["command"][:, k], color=LINE_COLORS[k], lw=0.7,
              label=name)
    if view.lifts:
        _lift_limits(ax_in, view, view.series["command"], headroom=0.45)
        ax_in.set_ylabel("rotor lift (N)")
        ax_in.set_title(f"rotor lifts (dashed: 0 and {view.lift_max:g} N)", fontsize=9)
    else:
        ax_in.set_ylabel("u1..u3 (N), u4..u6 (rad/s²)")
        ax_in.set_title("virtual inputs", fontsize=9)
    _saturation_strip(ax_in, view)

    _rho_axes(ax_rho, [("", view, LINE_COLORS[0])], [0, 1, 2])
    ax_rho.set_ylabel(r"$\rho$ (–)")
    ax_rho.set_title(r"true $\rho$ (solid)" + (r", $\hat\rho$ (dashed)" if "rho_hat" in view.series
                                               else ""), fontsize=9)
    for ax in (ax_err, ax_att, ax_in, ax_rho):
        ax.sharex(ax_pos)
    for ax in (ax_pos, ax_err, ax_att, ax_in):
        _time_axes(ax, [view], xlabel=ax is ax_in)
    ax_rho.set_xlabel("time (s)")
    shading = _shading_labels(view)
    for ax in (ax_pos, ax_err, ax_att, ax_in, ax_rho):
        data = [(h, lab) for h, lab in zip(*ax.get_legend_handles_labels()) if lab not in shading]
        if data:
            ax.legend(*zip(*data), fontsize=7, loc="upper right", ncols=min(3, len(data)))

    ax_text.axis("off")
    ax_text.text(0.0, 1.0, _metrics_text(view), transform=ax_text.transAxes, va="top",
                 ha="left", family="monospace", fontsize=8,
                 bbox={"boxstyle": "round", "facecolor": "0.96", "edgecolor": "0.6"})
    fig.suptitle(_title(view, "Summary"))
    _figure_legend(fig, [ax_pos], ncols=5, only=shading)
    return fig


def _metrics_text(view) -> str:
    m = view.metrics
    settle = m.get("settling_time_s") or {}
    status = getattr(m.get("status"), "value", m.get("status", "—"))
    lines = [f"status      {status}"
             + (f" at {m['diverged_at_s']:.2f} s" if m.get("diverged_at_s") is not None else ""),
             f"scenario    {m.get('scenario', '—')}",
             f"controller  {m.get('controller', '—')}   observer {m.get('observer', '—')}",
             f"plant       {view.plant}",
             f"settling (s, |e| < {100 * POSITION_BAND_M:g} cm / {ATTITUDE_BAND_RAD:g} rad)",
             "  " + "  ".join(f"{ch} {_fmt(settle.get(ch))}" for ch in ("x", "y", "z")),
             "  " + "  ".join(f"{ch} {_fmt(settle.get(ch))}" for ch in FAULT_CHANNELS),
             f"chattering  {_fmt(m.get('chattering_N_per_s'), '.0f', ' N/s')}",
             f"saturated   {_fmt(_percent(m.get('saturation_fraction')), '.2g', ' %')} of steps"]
    deviation = m.get("max_deviation_m")
    if deviation:
        lines.append("max dev.    " + ", ".join(_fmt(None if d is None else 100 * d, ".1f")
                                              for d in deviation) + " cm (per event)")
    est = m.get("fault_estimation")
    if est:
        rmse = (f"{ch} {_fmt((est.get(ch) or {}).get('rmse'), '.3f')}" for ch in FAULT_CHANNELS)
        lines.append("rho-hat rmse " + "  ".join(rmse))
    return "\n".join(lines)


__all__ = ["write_run_figures", "write_overlay_figures", "envelope", "FigureInputError",
           "MAX_POINTS", "POSITION_BAND_M", "ATTITUDE_BAND_RAD", "WINDOW_STYLE"]
