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


def test_without_nominal_dc_alone(tmp_path: Path) -> None:
    ts = make_timeseries(("laukf",), n=100)
    path = tmp_path / "p.pdf"
    write_log_plots(path, ts, ["laukf"], title="t", nominal_stiffness_N_per_rad={})
    data = path.read_bytes()
    assert pdf_has_text(data, "ΔC (kN/rad)") and pdf_has_text(data, "tractor front axle 1f, no nominal")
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
