"""plots.pdf: which pages for which columns, titles read back from the PDF, never half-written."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from report_fixtures import make_timeseries, pdf_has_text, pdf_page_count, pdf_text_runs
from reports.plots import OBSERVER_COLOURS, observer_colour, planned_pages, write_log_plots

ALL = ("kf", "laekf", "laukf", "laukfe", "fukf")
NOMINAL = {"1f": 4.5e5, "1r": 8.0e5, "2": 3 * 4.67e5}


def _plot(tmp_path: Path, observers, **kwargs):
    ts = make_timeseries(observers, n=200, **kwargs)
    path = tmp_path / "plots.pdf"
    titles = write_log_plots(path, ts, observers, title="LC high mu", nominal_stiffness_N_per_rad=NOMINAL)
    return path, titles


@pytest.fixture(scope="module")
def full(tmp_path_factory) -> tuple[Path, list[str]]:
    """plots.pdf of all five observers, written once for the tests that only read it."""
    return _plot(tmp_path_factory.mktemp("plots"), ALL)


def test_all_five_pages_with_every_observer(full) -> None:
    path, titles = full
    kinds = [t.split(": ", 1)[1] for t in titles]
    assert kinds == ["tractor sideslip", "sideslip error", "cornering stiffness", "FUKF friction", "inputs"]
    data = path.read_bytes()
    assert data.startswith(b"%PDF") and data.rstrip().endswith(b"%%EOF")
    assert pdf_page_count(data) == 5
    for title in titles:  # each page title is drawn in the PDF itself
        assert pdf_has_text(data, title), title


def test_pages_only_for_what_the_timeseries_holds(tmp_path: Path) -> None:
    path, titles = _plot(tmp_path, ("kf", "laukf"), with_states=False)
    assert [t.split(": ", 1)[1] for t in titles] == ["tractor sideslip", "sideslip error", "inputs"]
    assert pdf_page_count(path.read_bytes()) == 3
    # dC columns, no fukf: no friction page; friction, no adaptive stiffness: no stiffness page
    assert planned_pages(make_timeseries(("kf", "laukf"), n=50), ["kf", "laukf"]) == [
        "tractor sideslip", "sideslip error", "cornering stiffness", "inputs"]
    assert planned_pages(make_timeseries(("kf", "fukf"), n=50), ["kf", "fukf"]) == [
        "tractor sideslip", "sideslip error", "FUKF friction", "inputs"]
    # columns present but the observer not asked for: not drawn
    assert planned_pages(make_timeseries(("kf", "fukf"), n=50), ["kf"]) == [
        "tractor sideslip", "sideslip error", "inputs"]


def test_all_nan_columns_do_not_make_pages(tmp_path: Path) -> None:
    ts = make_timeseries(("kf", "fukf"), n=100)
    for column in ("mu0_fukf", "mu_ratio_fukf", "vf_fukf"):
        ts[column] = np.nan
    assert "FUKF friction" not in planned_pages(ts, ["kf", "fukf"])


def test_axes_carry_units(full) -> None:
    path, _titles = full
    data = path.read_bytes()
    for label in ("time (s)", "speed (km/h)", "speed (m/s)", "steer (deg)", "Vf (m/s)",
                  "tractor sideslip β1 (deg)", "sideslip error, estimate - reference (deg)",
                  "friction coefficient (-)"):
        assert pdf_has_text(data, label), label
    assert pdf_has_text(data, "C0 + ΔC (kN/rad)") and pdf_has_text(data, "tractor front axle 1f")


def test_nominal_stiffness_is_drawn(full) -> None:
    path, _titles = full
    runs = set(pdf_text_runs(path.read_bytes()))
    assert "nominal C0 = 450 kN/rad" in runs and "nominal C0 = 1401 kN/rad" in runs


def _has_words(data: bytes, text: str) -> bool:
    """``text`` is in the PDF as consecutive text runs (a label wrapped onto lines, one run a line)."""
    return text in " ".join(pdf_text_runs(data))


def test_without_nominal_dc_alone(tmp_path: Path) -> None:
    ts = make_timeseries(("laukf",), n=100)
    path = tmp_path / "p.pdf"
    write_log_plots(path, ts, ["laukf"], title="t", nominal_stiffness_N_per_rad={})
    data = path.read_bytes()
    # the label wraps to the axes' height: its words, not its line breaks, are what is checked
    assert pdf_has_text(data, "ΔC (kN/rad)") and _has_words(data, "tractor front axle 1f, no nominal")
    assert not pdf_has_text(data, "C0 + ΔC (kN/rad)")
    assert not any(r.startswith("nominal C0") for r in pdf_text_runs(data))


def test_nothing_to_plot_writes_nothing(tmp_path: Path) -> None:
    ts = make_timeseries(("kf",), n=50)[["time", "valid"]]
    path = tmp_path / "p.pdf"
    assert write_log_plots(path, ts, ["kf"], title="t", nominal_stiffness_N_per_rad={}) == []
    assert not path.exists()


def test_colours_are_fixed_per_observer() -> None:
    assert len(set(OBSERVER_COLOURS.values())) == len(OBSERVER_COLOURS)
    # the same observer keeps its colour whatever else is plotted with it
    assert observer_colour("laukf", ["laukf"]) == observer_colour("laukf", ["kf", "fukf", "laukf"])
    assert observer_colour("mine", ["mine", "other"]) != observer_colour("other", ["mine", "other"])


def test_no_pyplot_no_global_state(tmp_path: Path) -> None:
    import subprocess
    import sys

    # (reading rcParams["backend"] would itself import pyplot, so the snapshot skips that key)
    code = ("import sys, matplotlib\n"
            "snap = lambda: {k: repr(matplotlib.rcParams[k]) for k in list(matplotlib.rcParams.keys()) if k != 'backend'}\n"
            "import reports.plots, reports.batch_report, reports.log_results, reports.tables\n"
            "assert 'matplotlib.pyplot' not in sys.modules, 'pyplot imported'\n"
            "rc = snap()\n"
            "import pandas as pd\n"
            "reports.plots.write_log_plots(sys.argv[1], pd.DataFrame({'time': [0., 1.], 'beta_ref_deg': [0., 1.]}), [],"
            " title='t', nominal_stiffness_N_per_rad={})\n"
            "assert 'matplotlib.pyplot' not in sys.modules, 'pyplot imported while plotting'\n"
            "assert snap() == rc, 'rcParams changed'\n")
    repo = Path(__file__).resolve().parents[2]
    done = subprocess.run([sys.executable, "-c", code, str(tmp_path / "p.pdf")], cwd=repo, capture_output=True,
                          text=True, env={"PYTHONPATH": str(repo), "PATH": "/usr/bin:/bin"})
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "p.pdf").is_file()


def test_display_decimation_keeps_every_extreme_and_only_real_samples() -> None:
    from reports.plots import display_decimate

    rng = np.random.default_rng(1)
    n, buckets = 10_007, 100
    t = np.arange(n) / 100.0
    y = np.sin(t) + 0.01 * rng.standard_normal(n)
    y[4321] = 25.0                       # a one-sample spike
    y[777] = -30.0
    y[6000:6400] = np.nan                # a 4 s gap (longer than a bucket)
    x_out, y_out = display_decimate(t, y, buckets)
    assert x_out.size <= 2 * buckets and x_out.size < n / 10
    assert np.all(np.diff(x_out) > 0)                             # in time order
    kept = np.isfinite(y_out)
    index = np.searchsorted(t, x_out)
    np.testing.assert_array_equal(y_out[kept], y[index[kept]])   # every point is a real sample
    assert 25.0 in y_out and -30.0 in y_out
    # each run's extremes are drawn
    size = -(-n // buckets)
    for start in range(0, n, size):
        run = y[start:start + size]
        inside = (x_out >= t[start]) & (x_out <= t[min(start + size, n) - 1])
        if np.isfinite(run).any():
            assert np.nanmax(run) in y_out[inside] and np.nanmin(run) in y_out[inside]
    # the gap stays a gap: NaN points inside it, no finite point
    in_gap = (x_out >= t[6000]) & (x_out < t[6400])
    assert np.isnan(y_out[in_gap]).any() and not np.isfinite(y_out[in_gap]).any()
    # short traces are drawn as they are
    x_short, y_short = display_decimate(t[:150], y[:150], buckets)
    assert x_short is not None and np.array_equal(y_short, y[:150])


def test_long_logs_keep_every_page_and_label(tmp_path: Path, monkeypatch) -> None:
    import reports.plots as plots

    monkeypatch.setattr(plots, "DISPLAY_BUCKETS", 50)   # decimate a short frame, to keep the test fast
    ts = make_timeseries(ALL, n=3000)
    path = tmp_path / "plots.pdf"
    titles = write_log_plots(path, ts, ALL, title="long", nominal_stiffness_N_per_rad=NOMINAL)
    assert [t.split(": ", 1)[1] for t in titles] == ["tractor sideslip", "sideslip error", "cornering stiffness",
                                                     "FUKF friction", "inputs"]
    data = path.read_bytes()
    assert pdf_page_count(data) == 5
    for label in ("RMS window (valid samples)", "reference (INS)", "LAUKF", "time (s)", "speed (m/s)",
                  "tractor sideslip β1 (deg)", "nominal C0 = 450 kN/rad"):
        assert pdf_has_text(data, label), label


def test_the_rms_window_is_shaded_from_the_first_to_the_last_valid_sample() -> None:
    from reports.plots import valid_spans

    t = np.arange(10) * 0.5
    valid = np.array([0, 1, 1, 1, 0, 1, 0, 1, 1, 0], dtype=bool)
    assert valid_spans(t, valid) == [(0.5, 1.5), (3.5, 4.0)]      # a lone valid sample spans no time
    assert valid_spans(t, np.zeros(10, dtype=bool)) == []
    assert valid_spans(t, np.ones(10, dtype=bool)) == [(0.0, 4.5)]


def test_other_layouts_are_labelled_with_their_units_axles_and_groups(tmp_path: Path) -> None:
    """A B-double-like frame: four adaptive groups (one named), nine axles; the pages name them as
    vehicle.toml does and draw one stiffness axis per group."""
    ts = make_timeseries(["laukf"], n=400)
    ts = ts[[c for c in ts.columns if not c.startswith(("dC_", "slip_"))]].copy()
    groups = {"tractor_front": 'tractor axle 1f (group "tractor front")', "1r": "tractor axles 1m, 1r",
              "2": "A-trailer axles 2f, 2m, 2r", "3": "B-trailer axles 3f, 3m, 3r"}
    axles = {tag: f"{tag}: unit {tag[0]} axle {k}" for tag, k in
             (("1f", 1), ("1m", 2), ("1r", 3), ("2f", 1), ("2m", 2), ("2r", 3), ("3f", 1), ("3m", 2), ("3r", 3))}
    for g in groups:
        ts[f"dC_{g}_laukf"] = np.linspace(0, -1e4, len(ts))
    for tag in axles:
        ts[f"slip_{tag}"] = 0.01
    path = tmp_path / "plots.pdf"
    labels = {"unit1": "prime mover", "groups": groups, "axles": axles, "reference": "reference (measured sideslip)"}
    titles = write_log_plots(path, ts, ["laukf"], title="bd", labels=labels,
                             nominal_stiffness_N_per_rad={"tractor_front": 4.5e5, "1r": 8e5, "2": 1.4e6, "3": 1.4e6})
    assert [t.split(": ", 1)[1] for t in titles] == ["prime mover sideslip", "sideslip error", "cornering stiffness",
                                                     "inputs"]
    data = path.read_bytes()
    for label in ("prime mover sideslip β1 (deg)", "reference (measured sideslip)", "nominal C0 = 1400 kN/rad",
                  "3m: unit 3 axle 2", "1m: unit 1 axle 2"):
        assert pdf_has_text(data, label), label
    assert _has_words(data, "B-trailer axles 3f, 3m, 3r")     # a y label, wrapped to its axes' height
    assert planned_pages(ts, ["laukf"], labels)[0] == "prime mover sideslip"
    # drawn: each of the four stiffness axes' y label (wrapped to its height) stays beside its axes,
    # clear of its neighbours' and inside the page
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from reports import plots

    cols = plots.numeric_columns(ts)
    pages = dict(plots._pages(cols, plots.planned_pages(cols, ["laukf"], labels), ["laukf"],
                              {"tractor_front": 4.5e5, "1r": 8e5, "2": 1.4e6, "3": 1.4e6}, "bd",
                              plots.PlotLabels.from_mapping(labels)))
    fig = pages["bd: cornering stiffness"]
    renderer = FigureCanvasAgg(fig).get_renderer()
    fig.draw(renderer)
    boxes = [(ax.get_window_extent(renderer), ax.yaxis.label.get_window_extent(renderer)) for ax in fig.axes]
    assert len(boxes) == 4
    for axes_box, label_box in boxes:
        assert axes_box.y0 - 2 <= label_box.y0 and label_box.y1 <= axes_box.y1 + 2, (axes_box, label_box)
        assert 0 <= label_box.x0 and label_box.x1 <= axes_box.x0


def test_pages_on_reused_figures_are_the_pages_on_new_ones(monkeypatch) -> None:
    """plots.pdf draws each page on a figure reused from the page of the same layout before it (in
    this log or the last): a log's pages drawn after another log's (other observers, length,
    values, slips or none) show exactly what they show on new figures, nothing of the log before."""
    from report_fixtures import page_content
    from reports import plots

    def contents(frame, observers) -> list:
        cols = plots.numeric_columns(frame)
        kinds = plots.planned_pages(cols, observers)
        return [page_content(fig) for _title, fig in plots._pages(cols, kinds, list(observers), NOMINAL, "t",
                                                                    plots.PlotLabels())]

    first = make_timeseries(("kf", "laekf", "laukf", "laukfe", "fukf"), n=900, seed=1)
    second = make_timeseries(("kf", "laukf"), n=300, seed=2, with_slips=False)
    second["beta_kf_deg"] *= 4.0
    everything, fewer = ("kf", "laekf", "laukf", "laukfe", "fukf"), ("kf", "laukf")
    fresh = []
    for frame, observers in ((first, everything), (second, fewer)):
        monkeypatch.setattr(plots, "_FIGURES", plots._PageFigures())
        fresh.append(contents(frame, observers))
    monkeypatch.setattr(plots, "_FIGURES", plots._PageFigures())
    contents(first, everything)
    assert contents(second, fewer) == fresh[1]
    assert contents(first, everything) == fresh[0]       # the input page's m/s axis too
    assert len(plots._FIGURES.figures) >= 4 and fresh[0][-1]["axes"][0]["secondary"]
