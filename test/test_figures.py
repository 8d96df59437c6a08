"""Tests of aerial_ftc.figures: the PNG figures of a run and the method overlays."""

import pathlib
import threading
import types

import numpy as np
import pytest
from matplotlib.colors import to_rgb
from matplotlib.image import imread

from aerial_ftc.figures import (
    MAX_POINTS,
    WINDOW_STYLE,
    FigureInputError,
    envelope,
    save_png,
    write_overlay_figures,
    write_run_figures,
)

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
LIFT_MAX, HOVER = 7.0, 1.121 * 9.8 / 4
START = np.array([0.4, 0.0, 0.6, -0.1, -0.2, 0.1])
TARGET = np.array([-0.1, 0.5, 0.3, 0.0, 0.0, 0.0])
FAULT_AT, ARM = 7.0, (17.0, 21.0)
WINDOWS = [(FAULT_AT, 30.0, "fault", f"{ch} step") for ch in ("roll", "pitch", "yaw")] + [
    (*ARM, "arm", "arm motion")]
RUN_FILES = {"position.png", "attitude.png", "lifts.png", "faults.png", "summary.png"}
CHANNEL_FILES = {f"compare_{ch}.png" for ch in ("x", "y", "z", "roll", "pitch", "yaw")}
RHO_FILES = {f"compare_rho_{ch}.png" for ch in ("roll", "pitch", "yaw")}


def make_run(plant="quadrotor", *, rho_hat=True, internals=False, windows=WINDOWS, seed=0,
             steps=3000, dt=0.01, tau=0.4):
    """A synthetic run shaped like RunResult: an exponential approach to the target, a 15 %
    fault at 7 s, the arm swinging between 17 and 21 s, noise |n| < 0.015."""
    rng = np.random.default_rng(seed)
    t = np.arange(steps) * dt
    approach = np.exp(-t / tau)[:, None]
    state = np.zeros((steps, 12))
    arm = np.zeros((steps, 6))
    swinging = (t >= ARM[0]) & (t < ARM[1])
    arm[swinging, 3] = 2.0 * np.sin(2 * np.pi * 0.5 * (t[swinging] - ARM[0]))
    arm[swinging, 4] = 1.5 * np.sin(2 * np.pi * 0.5 * (t[swinging] - ARM[0]))
    arm[swinging, 0:2] = 0.3 * np.sin(2 * np.pi * 0.5 * (t[swinging] - ARM[0]))[:, None]
    bump = np.where(t >= FAULT_AT, np.exp(-(t - FAULT_AT) / 0.3) * (t - FAULT_AT), 0.0)
    state[:, :6] = TARGET + (START - TARGET) * approach + 0.01 * bump[:, None]
    state[:, :6] += 0.002 * arm + 0.001 * rng.standard_normal((steps, 6))
    state[:, 6:] = np.gradient(state[:, :6], dt, axis=0)
    measured = state + rng.uniform(-0.015, 0.015, state.shape)
    reference = np.zeros((steps, 8))
    reference[:, 0:3], reference[:, 3] = TARGET[0:3], TARGET[5]
    rho = np.where(t[:, None] >= FAULT_AT, 0.15, 0.0) * np.ones((1, 3))
    lifts = np.clip(HOVER + 4.0 * approach + 0.3 * rng.standard_normal((steps, 4)), 0, LIFT_MAX)
    n_in = 4 if plant == "quadrotor" else 6
    command = lifts if n_in == 4 else 30 * approach * rng.standard_normal((steps, 6))
    series = {"state": state, "measured": measured, "reference": reference, "command": command,
              "u": rng.standard_normal((steps, 6)), "thrust": lifts.sum(1),
              "saturated": (lifts >= LIFT_MAX).any(1) | (lifts <= 0).any(1), "rho": rho,
              "arm_disturbance": arm,
              "external_disturbance": 0.05 * rng.standard_normal((steps, 6)),
              "arm_angle": np.where(swinging, np.sin(t), 0.0)}
    if rho_hat:
        lag = np.where(t >= FAULT_AT, 1 - np.exp(-(t - FAULT_AT) / 0.5), 0.0)[:, None]
        series["rho_hat"] = 0.15 * lag + 0.01 * rng.standard_normal((steps, 3))
        series["d_hat"] = arm[:, 3:] + 0.1 * rng.standard_normal((steps, 3))
    if internals:
        series["sliding_surface"] = approach * rng.standard_normal((steps, 6))
        series["adaptive_gain"] = np.cumsum(np.abs(rng.standard_normal((steps, 6))), 0) * 1e-3
    events = sorted([(FAULT_AT, f"{ch} step 0.15") for ch in ("roll", "pitch", "yaw")]
                    + [(ARM[0], "arm motion")])
    metrics = {"scenario": "paper_controller", "controller": "pid", "observer": "none",
               "plant": plant, "status": "ok", "diverged_at_s": None,
               "settling_time_s": {"x": 1.6, "y": 1.55, "z": 1.7, "roll": 2.1, "pitch": 2.3,
                                   "yaw": None},
               "chattering_N_per_s": 3210.0 if plant == "quadrotor" else None,
               "saturation_fraction": float(series["saturated"].mean()),
               "max_deviation_m": [0.008, 0.011, 0.004],
               "fault_estimation": ({ch: {"rmse": 0.02, "max_error": 0.15}
                                     for ch in ("roll", "pitch", "yaw")} if rho_hat else None)}
    scenario = types.SimpleNamespace(name="paper_controller",
                                     plant=types.SimpleNamespace(model=plant, lift_max=LIFT_MAX))
    return types.SimpleNamespace(t=t, series=series, windows=list(windows), events=events,
                                 metrics=metrics, scenario=scenario)


def png(path: pathlib.Path) -> np.ndarray:
    """The image of a valid PNG file at least 800 px wide, as an (H, W, 3) float array."""
    assert path.read_bytes()[:8] == PNG_SIGNATURE, f"{path.name} is not a PNG"
    image = imread(path)
    assert image.ndim == 3 and image.shape[1] >= 800, f"{path.name}: {image.shape}"
    return image[..., :3]


WHITE = np.ones(3)


def tint(kind: str, under=WHITE) -> np.ndarray:
    """The colour of a ``kind`` window drawn over the colour ``under`` (white axes)."""
    color, alpha = WINDOW_STYLE[kind]
    return (1 - alpha) * under + alpha * np.array(to_rgb(color))


def pixels_of(image: np.ndarray, color: np.ndarray) -> float:
    """Share of the image's pixels that have ``color``."""
    return float((np.abs(image - color).max(axis=-1) < 0.012).mean())


@pytest.fixture(scope="module")
def shaded(tmp_path_factory):
    """Figures of a full run: ρ̂ and d̂, controller internals, fault and arm windows."""
    out = tmp_path_factory.mktemp("shaded")
    return out, write_run_figures(make_run(internals=True), out)


@pytest.fixture(scope="module")
def plain(tmp_path_factory):
    """Figures of a run without estimates, internals or windows."""
    out = tmp_path_factory.mktemp("plain")
    return out, write_run_figures(make_run(rho_hat=False, windows=[]), out)


# --------------------------------------------------------------------------- one run

def test_full_run_writes_every_figure_as_png(shaded):
    out, paths = shaded
    assert {p.name for p in paths} == RUN_FILES | {"internals.png"}
    assert all(p.parent == out for p in paths)
    for p in paths:
        png(p)


def test_run_without_estimates_or_internals_writes_the_core_figures(plain):
    out, paths = plain
    assert {p.name for p in paths} == RUN_FILES
    assert not (out / "internals.png").exists()
    for p in paths:
        png(p)


def test_decoupled_run_draws_inputs_instead_of_lifts(tmp_path):
    names = {p.name for p in write_run_figures(make_run("decoupled"), tmp_path)}
    assert names == RUN_FILES - {"lifts.png"} | {"inputs.png"}
    assert not (tmp_path / "lifts.png").exists()
    png(tmp_path / "inputs.png")


def test_fault_and_arm_windows_are_shaded_in_their_own_colours(shaded, plain):
    # the arm swings (17-21 s) while the fault (from 7 s) is active: its tint lies over the fault's
    fault, arm = tint("fault"), tint("arm", under=tint("fault"))
    for name in ("position.png", "attitude.png", "faults.png", "summary.png"):
        with_windows, without = png(shaded[0] / name), png(plain[0] / name)
        assert with_windows.shape != without.shape or not np.array_equal(with_windows, without)
        assert pixels_of(with_windows, fault) > 0.05, name
        assert pixels_of(with_windows, arm) > 0.01, name
        assert pixels_of(without, fault) < 1e-4 and pixels_of(without, arm) < 1e-4, name


@pytest.mark.parametrize("layout", [None, "constrained"])
def test_one_draw_writes_the_pixels_savefig_writes(tmp_path, layout):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    def figure():
        fig = Figure(figsize=(7.0, 4.0), dpi=100, layout=layout)
        FigureCanvasAgg(fig)
        for i, ax in enumerate(fig.subplots(2, 2).flat):
            ax.plot(np.sin(np.arange(200) / (3.0 + i)), label=f"line {i}")
            ax.set_title(f"axes {i}")
            ax.set_xlabel("t (s)")
            ax.legend()
        fig.suptitle("a title the layout makes room for")
        return fig

    figure().savefig(tmp_path / "savefig.png", dpi=130)
    save_png(figure(), tmp_path / "once.png", 130)         # at another dpi than the figure's
    once, saved = png(tmp_path / "once.png"), png(tmp_path / "savefig.png")
    assert once.shape == saved.shape and once.shape[:2] == (520, 910)
    np.testing.assert_array_equal(once, saved)


@pytest.mark.slow
def test_the_same_run_gives_the_same_pixels_even_from_threads(tmp_path, shaded):
    from aerial_ftc import figures
    view = figures._view(make_run(internals=True))
    # two of the figures, each kind of panel (tracking with its error, the metrics' text)
    draw = {"attitude.png": lambda: figures._tracking_figure(view, ("roll", "pitch", "yaw"),
                                                             "Attitude"),
            "summary.png": lambda: figures._summary_figure(view)}

    def write(out):
        out.mkdir()
        for name, figure in draw.items():
            figures._save(figure(), out / name)

    threads = [threading.Thread(target=write, args=(tmp_path / f"thread{i}",)) for i in range(2)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    for name in draw:
        for i in range(2):
            np.testing.assert_array_equal(png(tmp_path / f"thread{i}" / name),
                                          png(shaded[0] / name))


def test_a_diverged_run_with_non_finite_samples_is_still_drawn(tmp_path):
    run = make_run(rho_hat=False)
    run.series["state"][2500:] = np.exp(np.linspace(0, 30, 500))[:, None]
    run.series["state"][-1] = np.nan
    run.series["command"][2600:] = np.inf
    run.metrics.update(status="diverged", diverged_at_s=25.0)
    paths = write_run_figures(run, tmp_path)
    assert {p.name for p in paths} == RUN_FILES
    for p in paths:
        png(p)


# --------------------------------------------------------------------------- overlays

@pytest.fixture(scope="module")
def overlay(tmp_path_factory):
    """Three methods, only the first with a fault estimate."""
    runs = {"ANFTSM": make_run(seed=1, tau=0.3), "SMC [41]": make_run(seed=2, rho_hat=False),
            "PID": make_run(seed=3, rho_hat=False, tau=0.6)}
    out = tmp_path_factory.mktemp("overlay")
    return out, write_overlay_figures(runs, out)


def test_overlay_writes_channels_and_fault_estimates(overlay):
    out, paths = overlay
    assert {p.name for p in paths} == CHANNEL_FILES | RHO_FILES
    for p in paths:
        png(p)


def test_overlay_without_estimates_has_no_rho_figures_and_honours_prefix(tmp_path):
    runs = {"SMC [41]": make_run(rho_hat=False), "PID": make_run(rho_hat=False, seed=4)}
    names = {p.name for p in write_overlay_figures(runs, tmp_path, prefix="paper")}
    assert names == {n.replace("compare", "paper") for n in CHANNEL_FILES}


def test_overlay_draws_every_method_and_shades_the_windows(tmp_path, overlay):
    write_overlay_figures({"ANFTSM": make_run(seed=1, tau=0.3)}, tmp_path)
    for name in ("compare_x.png", "compare_yaw.png", "compare_rho_roll.png"):
        three, one = png(overlay[0] / name), png(tmp_path / name)
        assert three.shape != one.shape or not np.array_equal(three, one)
        assert pixels_of(three, tint("fault")) > 0.05, name


# --------------------------------------------------------------------------- decimation

def test_envelope_keeps_every_bins_extremes_within_the_point_budget():
    rng = np.random.default_rng(5)
    t = np.arange(30_000) * 1e-3
    y = np.sin(t) + 0.05 * rng.standard_normal(t.size)
    y[12_345] = 3.0    # one spike must survive
    y[20_000] = -4.0
    tk, yk = envelope(t, y)
    assert len(tk) == len(yk) <= MAX_POINTS
    assert np.all(np.diff(tk) >= 0)
    assert yk.max() == 3.0 and yk.min() == -4.0
    # the bins hold ceil(30000 / 2500) = 12 samples: over any whole number of bins the
    # decimated line reaches exactly the full series' min and max
    for k in range(0, t.size, 600):
        window = slice(k, k + 600)
        kept = (tk >= t[window][0]) & (tk <= t[window][-1])
        assert yk[kept].max() == y[window].max() and yk[kept].min() == y[window].min()


def test_envelope_leaves_short_series_alone_and_breaks_at_nan_gaps():
    t = np.arange(100.0)
    tk, yk = envelope(t, np.cos(t))
    np.testing.assert_array_equal(tk, t)
    y = np.ones(10_000)
    y[4_000:6_000] = np.nan
    _, yk = envelope(np.arange(10_000.0), y, max_points=1000)
    assert np.isnan(yk).any() and np.nanmax(yk) == 1.0
    with pytest.raises(ValueError, match="max_points"):
        envelope(t, t, max_points=1)


# --------------------------------------------------------------------------- bad input

def test_missing_series_is_refused_with_its_name(tmp_path):
    run = make_run()
    del run.series["rho"]
    with pytest.raises(FigureInputError, match="'rho'"):
        write_run_figures(run, tmp_path)


def test_wrong_shape_is_refused_with_the_expected_shape(tmp_path):
    run = make_run()
    run.series["state"] = run.series["state"][:, :6]
    with pytest.raises(FigureInputError, match=r"state.*\(3000, 12\)"):
        write_run_figures(run, tmp_path)


def test_quadrotor_without_lift_limit_is_refused(tmp_path):
    run = make_run()
    run.scenario = types.SimpleNamespace(plant=types.SimpleNamespace(model="quadrotor"))
    with pytest.raises(FigureInputError, match="lift_max"):
        write_run_figures(run, tmp_path)


def test_overlay_of_nothing_is_refused(tmp_path):
    with pytest.raises(FigureInputError, match="empty"):
        write_overlay_figures({}, tmp_path)
