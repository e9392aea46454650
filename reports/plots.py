"""plots.pdf of one log: one A4-landscape page per figure, like the paper's Figures 10-14.

Pages, each only when the timeseries holds what it shows:

1. unit 1's sideslip of every observer against the reference (deg; "tractor sideslip" on the paper's vehicle),
2. sideslip error per observer (deg),
3. adaptive cornering stiffness C0 + ΔC of laekf/laukf/laukfe against the nominal values (kN/rad),
   one axis per adaptive group of the vehicle,
4. FUKF friction estimates μ0, μf = μ0 · ratio and Vf,
5. the inputs: speed (km/h and m/s), steer (deg), mean longitudinal slip per axle (%).

What the pages call the units, axles and adaptive groups comes from ``labels`` (:class:`PlotLabels`,
built by the pipeline from vehicle.toml); without it, the paper vehicle's names.
With ``--smooth`` (``beta_<observer>_smoothed_deg`` and ``error_<observer>_smoothed_deg``
columns), pages 1 and 2 draw each observer's smoothed estimate beside its causal one, in the
observer's colour, dashed (:data:`SMOOTHED_STYLE`).

The samples that count for the RMS (``valid`` = 1) are shaded on every time axis. Figures
are built with :class:`matplotlib.figure.Figure` and written with ``PdfPages``: no pyplot,
no global backend or rcParams change, nothing happens at import.

Long logs are decimated for display only (:func:`display_decimate`): a trace of more than
``2 * DISPLAY_BUCKETS`` samples is drawn through the smallest and the largest sample of each of
``DISPLAY_BUCKETS`` equal runs of samples, in time order, so every spike and every extreme of the
full-rate data stays visible and every point drawn is a real sample. The RMS, rms.csv and
timeseries.csv never see it: they are computed and written from the full-rate samples before any
plot is made.
"""

from __future__ import annotations

import textwrap
import threading
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from filters.layout import AXLE_TAGS, OBSERVERS
from reports.log_results import Columns, is_frame, smoothed_columns

A4_LANDSCAPE_IN = (11.69, 8.27)
TITLE_PT = 15
LABEL_PT = 12
TICK_PT = 11
LEGEND_PT = 10

REFERENCE_COLOUR = "black"
WINDOW_COLOUR = "0.90"
# One colour per observer in every plot and report (colour-blind-safe Okabe-Ito palette).
OBSERVER_COLOURS: dict[str, str] = {
    "kf": "#E69F00",
    "laekf": "#56B4E9",
    "laukf": "#009E73",
    "laukfe": "#CC79A7",
    "fukf": "#D55E00",
}
_SPARE_COLOURS = ("#0072B2", "#F0E442", "#999999", "#882255", "#44AA99")
ADAPTIVE_OBSERVERS: tuple[str, ...] = ("laekf", "laukf", "laukfe")
STIFFNESS_TAGS: tuple[str, ...] = ("1f", "1r", "2")
STIFFNESS_LABELS = {"1f": "tractor front axle 1f", "1r": "tractor rear axle 1r", "2": "trailer axles 2"}
# mean longitudinal slip per axle, one colour each (not the observer colours)
AXLE_COLOURS = {"1f": "#0072B2", "1r": "#56B4E9", "2f": "#D55E00", "2m": "#E69F00", "2r": "#882255"}
_SPARE_AXLE_COLOURS = ("#009E73", "#CC79A7", "#F0E442", "#44AA99", "#999999", "#332288", "#117733", "#AA4499")
DISPLAY_NAMES: dict[str, str] = {name: name.upper() for name in OBSERVERS}
SMOOTHED_STYLE = {"linestyle": (0, (4, 2)), "linewidth": 1.3}     # a smoothed estimate: dashed
SMOOTHED_LABEL = "{name} smoothed"


@dataclass(frozen=True)
class PlotLabels:
    """What the pages call the vehicle's parts (the pipeline builds it from vehicle.toml).

    ``unit1``: unit 1's name ("tractor"); ``groups``: adaptive group by its state suffix
    (``dC_<suffix>_<observer>`` columns) -> label, in order; ``axles``: axle tag -> label, in order;
    ``reference``: what the reference sideslip is (legend).
    """

    unit1: str = "tractor"
    groups: Mapping[str, str] = field(default_factory=lambda: dict(STIFFNESS_LABELS))
    axles: Mapping[str, str] = field(default_factory=lambda: {tag: f"axle {tag}" for tag in AXLE_TAGS})
    reference: str = "reference (INS)"

    @classmethod
    def from_mapping(cls, labels: Mapping | None) -> "PlotLabels":
        if labels is None:
            return cls()
        if isinstance(labels, PlotLabels):
            return labels
        known = {k: labels[k] for k in ("unit1", "groups", "axles", "reference") if k in labels}
        return cls(**known)

    @property
    def sideslip_page(self) -> str:
        return f"{self.unit1} sideslip"


def reference_label(measured_sideslip: bool, ins_lateral_speed: bool) -> str:
    """The legend of the reference trace: a measured sideslip channel (a Correvit's, say) is the
    reference only where no INS lateral speed is mapped (docs/interfaces.md, "Reference sideslip")."""
    return "reference (measured sideslip)" if measured_sideslip and not ins_lateral_speed else "reference (INS)"


def axle_colour(tag: str, tags: Sequence[str]) -> str:
    """The paper's axle colours for its tags; spare colours for other layouts' tags, in order."""
    if tag in AXLE_COLOURS:
        return AXLE_COLOURS[tag]
    others = [t for t in tags if t not in AXLE_COLOURS]
    return _SPARE_AXLE_COLOURS[others.index(tag) % len(_SPARE_AXLE_COLOURS)] if tag in others else "0.4"

PAGE_SIDESLIP = "tractor sideslip"
PAGE_ERROR = "sideslip error"
PAGE_STIFFNESS = "cornering stiffness"
PAGE_FRICTION = "FUKF friction"
PAGE_INPUTS = "inputs"

# Page margins, inches: the title's baseline band, and the room for tick labels and axis labels.
PAGE_MARGINS_IN = {"left": 1.25, "right": 0.3, "right_axis": 1.0, "top": 0.6, "bottom": 0.65,
                   "between": 0.15, "title": 0.25}

# Buckets per trace when decimating for display (each gives its min and max sample): 1,000 buckets
# on the ~10 in wide axes of an A4 page are ~100 per inch, about as fine as a 1.3 pt line is wide.
# None draws every sample (the plotting path before decimation; benchmarks compare against it).
DISPLAY_BUCKETS: int | None = 1000


# zlib level of the PDF streams: 1 compresses a plots.pdf about four times faster than matplotlib's
# default 6 (0.04 s against 0.17 s of its ~2 s, measured on a 60 s log) for ~11 % more bytes.
PDF_COMPRESSION_LEVEL = 1


@contextmanager
def pdf_pages(target, metadata: Mapping[str, str]):
    """``matplotlib.backends.backend_pdf.PdfPages`` on ``target`` (a path or a binary file) with the
    streams compressed at :data:`PDF_COMPRESSION_LEVEL`: rcParams only inside the block."""
    import matplotlib
    from matplotlib.backends.backend_pdf import PdfPages

    with matplotlib.rc_context({"pdf.compression": PDF_COMPRESSION_LEVEL}), PdfPages(target, metadata=dict(metadata)) as pdf:
        yield pdf


def display_decimate(x: np.ndarray, y: np.ndarray, buckets: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(x, y) thinned for drawing, extremes kept: for display only, never for a number.

    ``x`` (N,) and ``y`` (N,) are one trace (time in s and any quantity). With more than
    ``2 * buckets`` samples (default :data:`DISPLAY_BUCKETS`), the samples are cut into
    ``buckets`` runs of equal length and each run gives its smallest and its largest finite sample,
    in the order they occur (one sample when they are the same). A run without a finite sample
    gives one NaN point, so a gap at least one run long stays a gap in the line. Every returned
    point is a sample of the input; shapes (M,), M <= 2 * buckets. Shorter traces, and
    ``buckets=None`` with :data:`DISPLAY_BUCKETS` None, come back unchanged.
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    buckets = DISPLAY_BUCKETS if buckets is None else buckets
    n = y.size
    if buckets is None or n <= 2 * buckets:
        return x, y
    size = -(-n // buckets)                       # samples per run (the last run may be shorter)
    runs = -(-n // size)
    padded = np.full(runs * size, np.nan)
    padded[:n] = y
    rows = padded.reshape(runs, size)
    finite = np.isfinite(rows)
    lo = np.where(finite, rows, np.inf).argmin(axis=1)
    hi = np.where(finite, rows, -np.inf).argmax(axis=1)
    first, second = np.minimum(lo, hi), np.maximum(lo, hi)
    start = np.arange(runs) * size
    index = np.stack([start + first, start + second], axis=1)   # (runs, 2), in time order
    keep = np.ones((runs, 2), dtype=bool)
    keep[:, 1] = second != first                  # one point when min and max are the same sample
    empty = ~finite.any(axis=1)
    keep[empty, 1] = False
    index = index[keep]
    xs, ys = x[np.minimum(index, n - 1)], y[np.minimum(index, n - 1)]
    empty_points = np.repeat(empty, keep.sum(axis=1))
    ys[empty_points] = np.nan
    return xs, ys


def draw_trace(ax, time_s: np.ndarray, values: np.ndarray, **style):
    """``ax.plot`` of one trace, decimated for display (:func:`display_decimate`)."""
    x, y = display_decimate(time_s, values)
    return ax.plot(x, y, **style)


def observer_colour(name: str, observers: Sequence[str] = OBSERVERS) -> str:
    """The colour of an observer; unknown names get spare colours in their order in ``observers``."""
    if name in OBSERVER_COLOURS:
        return OBSERVER_COLOURS[name]
    unknown = [o for o in observers if o not in OBSERVER_COLOURS]
    index = unknown.index(name) if name in unknown else len(unknown)
    return _SPARE_COLOURS[index % len(_SPARE_COLOURS)]


def display_name(name: str) -> str:
    return DISPLAY_NAMES.get(name, name.upper())


class _Numeric(dict):
    """The timeseries as column -> (N,) float array (text and other non-numbers NaN), made once."""


def numeric_columns(timeseries: Columns) -> _Numeric:
    """``timeseries`` (a DataFrame, or a mapping column -> (N,) values) as column -> (N,) float
    array, non-numbers NaN (``pandas.to_numeric(errors="coerce")``'s rule; pandas is imported only
    for a column that is not numbers already)."""
    if isinstance(timeseries, _Numeric):
        return timeseries
    names = list(timeseries.columns) if is_frame(timeseries) else list(timeseries)
    out = _Numeric()
    for name in names:
        values = timeseries[name].to_numpy() if is_frame(timeseries) else np.asarray(timeseries[name])
        if values.dtype.kind in "fiub":
            out[name] = values.astype(float)
        else:
            import pandas as pd

            out[name] = pd.to_numeric(pd.Series(values), errors="coerce").to_numpy(dtype=float)
    return out


def _has_data(frame: _Numeric, column: str) -> bool:
    return column in frame and bool(np.isfinite(frame[column]).any())


def _values(frame: _Numeric, column: str) -> np.ndarray:
    return frame[column]


def axes_height_in(rows: int) -> float:
    """The height (inches) of each of ``rows`` equal axes of a :func:`new_page` page."""
    margins = PAGE_MARGINS_IN
    return (A4_LANDSCAPE_IN[1] - margins["top"] - margins["bottom"] - (rows - 1) * margins["between"]) / rows


# a y label is wrapped at words to the height of its axes, in as many lines as the left margin
# holds beside tick labels of six characters (LABEL_DEPTH_PT, lines LINE_SPACING x the size apart),
# the font made smaller down to LABEL_MIN_PT where that is not enough; characters estimated at
# EM_PER_CHAR of the size (DejaVu Sans, matplotlib's default; tests/reports/test_plots.py draws the
# labels and checks they stay beside their axes and inside the page)
EM_PER_CHAR = 0.6
LINE_SPACING = 1.2
LABEL_DEPTH_PT = PAGE_MARGINS_IN["left"] * 72.0 - 6 * EM_PER_CHAR * TICK_PT - 16.0
LABEL_MIN_PT = 7.0


def fit_axis_label(text: str, length_pt: float, largest: float = LABEL_PT) -> tuple[str, float]:
    """(``text`` wrapped at words, font size in pt) for a y label along ``length_pt`` of axes."""
    size = largest
    while True:
        chars = max(int(length_pt / (EM_PER_CHAR * size)), 8)
        lines = [part for line in text.split("\n")
                 for part in (textwrap.wrap(line, chars, break_long_words=False) or [""])]
        if len(lines) * LINE_SPACING * size <= LABEL_DEPTH_PT or size <= LABEL_MIN_PT:
            return "\n".join(lines), size
        size -= 1.0


def new_page(page_title: str, rows: int, *, right_axis: bool = False, height_ratios: Sequence[float] | None = None):
    """A page of ``rows`` axes over each other sharing the time axis (``height_ratios``: their
    relative heights, default equal); returns (figure, list of axes, top first).

    The margins are fixed (inches on the A4 page, :data:`PAGE_MARGINS_IN`), not found by a layout
    engine: constrained layout drew every page three times to place it, nearly half of the time
    plots.pdf took. They hold a two-line y label with tick labels of six characters on the
    left and, with ``right_axis``, a secondary y axis on the right. report.pdf's page per log
    uses it too.
    """
    from matplotlib.figure import Figure

    width, height = A4_LANDSCAPE_IN
    margins = PAGE_MARGINS_IN
    gap = margins["between"]
    axes_height = axes_height_in(rows)
    fig = Figure(figsize=A4_LANDSCAPE_IN)
    fig.subplots_adjust(left=margins["left"] / width,
                        right=1 - margins["right_axis" if right_axis else "right"] / width,
                        bottom=margins["bottom"] / height, top=1 - margins["top"] / height,
                        hspace=gap / axes_height)
    set_page_title(fig, page_title)
    axes = fig.subplots(rows, 1, sharex=True, squeeze=False,
                        height_ratios=list(height_ratios) if height_ratios is not None else None)[:, 0].tolist()
    for ax in axes:
        ax.tick_params(labelsize=TICK_PT)
        ax.grid(True, color="0.8", linewidth=0.6)
    axes[-1].set_xlabel("time (s)", fontsize=LABEL_PT)
    return fig, axes


def set_page_title(fig, page_title: str) -> None:
    """The title of a page made by :func:`new_page` (set again when a figure is reused)."""
    fig.suptitle(page_title, fontsize=TITLE_PT, y=1 - PAGE_MARGINS_IN["title"] / A4_LANDSCAPE_IN[1])


def clear_page(axes) -> None:
    """Take every trace, shading, text, legend and secondary axis off ``axes`` (of a
    :func:`new_page` figure) and forget their data limits, so that the figure can draw the next
    page of the same layout: its axes and ticks are reused, which costs far less than making them
    again (each page sets its own y labels)."""
    for ax in axes:
        for artist in [*ax.lines, *ax.collections, *ax.texts, *ax.patches, *ax.child_axes]:
            artist.remove()
        legend = ax.get_legend()
        if legend is not None:
            legend.remove()
        ax.relim()


class _PageFigures(threading.local):
    """The figures plots.pdf's pages are drawn on, by layout (rows, right axis), one set per thread:
    each page is written before the next is drawn, so a page of the same layout, in this plots.pdf
    or the next log's, clears and reuses the figure (:func:`clear_page`) instead of making a new
    one. Nothing of a page survives into the next but the axes' frame, ticks and time label."""

    def __init__(self) -> None:
        self.figures: dict[tuple[int, bool], tuple[object, list]] = {}


_FIGURES = _PageFigures()


def _page(page_title: str, rows: int, *, right_axis: bool = False):
    """:func:`new_page` for plots.pdf, from the figures of this thread (:class:`_PageFigures`)."""
    key = (rows, right_axis)
    entry = _FIGURES.figures.get(key)
    if entry is None:
        entry = _FIGURES.figures[key] = new_page(page_title, rows, right_axis=right_axis)
    else:
        clear_page(entry[1])
        set_page_title(entry[0], page_title)
    return entry


def valid_spans(time_s: np.ndarray, valid: np.ndarray) -> list[tuple[float, float]]:
    """(start s, end s) of each run of consecutive valid samples that spans a time (a lone valid
    sample spans none): what is shaded as the RMS window."""
    valid = np.asarray(valid, dtype=bool)
    if not valid.any():
        return []
    edges = np.diff(np.concatenate([[False], valid, [False]]).astype(np.int8))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
    return [(float(time_s[a]), float(time_s[b])) for a, b in zip(starts, ends) if time_s[b] > time_s[a]]


def shade_window(ax, time_s: np.ndarray, valid: np.ndarray | None, *, label: bool) -> None:
    """Shade the samples that count for the RMS (valid = 1) over the full height of ``ax``: one
    rectangle per run of valid samples, from its first to its last sample."""
    if valid is None or not valid.any():
        return
    from matplotlib.collections import PolyCollection

    spans = valid_spans(time_s, valid)
    if not spans:
        return
    boxes = [[(a, 0.0), (a, 1.0), (b, 1.0), (b, 0.0)] for a, b in spans]
    shade = PolyCollection(boxes, transform=ax.get_xaxis_transform(), facecolors=WINDOW_COLOUR,
                           edgecolors="none", linewidths=0, zorder=0,
                           label="RMS window (valid samples)" if label else None)
    ax.add_collection(shade, autolim=False)
    ax.update_datalim([(spans[0][0], 0.0), (spans[-1][1], 0.0)], updatey=False)
    ax.autoscale_view(scaley=False)


def _legend(ax) -> None:
    handles, labels = ax.get_legend_handles_labels()
    if handles:
        ax.legend(fontsize=LEGEND_PT, loc="best", ncols=min(len(handles), 4), framealpha=0.85)


def _valid_mask(frame: _Numeric) -> np.ndarray | None:
    if "valid" not in frame:
        return None
    return np.nan_to_num(frame["valid"], nan=0.0).astype(bool)


def _smoothed_line(ax, frame, time_s, name, observers, which: int, **style) -> None:
    """The smoothed estimate (which 0) or its error (1) of ``name``, where the timeseries has it."""
    column = smoothed_columns(name)[which]
    if _has_data(frame, column):
        draw_trace(ax, time_s, _values(frame, column), color=observer_colour(name, observers),
              label=SMOOTHED_LABEL.format(name=display_name(name)), **SMOOTHED_STYLE, **style)


def _sideslip_page(frame, time_s, valid, observers, page_title, labels: PlotLabels):
    fig, (ax,) = _page(page_title, 1)
    shade_window(ax, time_s, valid, label=True)
    if _has_data(frame, "beta_ref_deg"):
        draw_trace(ax, time_s, _values(frame, "beta_ref_deg"), color=REFERENCE_COLOUR, linewidth=2.0,
                label=labels.reference, zorder=3)
    for name in observers:
        column = f"beta_{name}_deg"
        if _has_data(frame, column):
            draw_trace(ax, time_s, _values(frame, column), color=observer_colour(name, observers),
                    linewidth=1.3, label=display_name(name), zorder=2)
        _smoothed_line(ax, frame, time_s, name, observers, 0, zorder=2)
    ax.set_ylabel(f"{labels.unit1} sideslip β1 (deg)", fontsize=LABEL_PT)
    _legend(ax)
    return fig


def _error_page(frame, time_s, valid, observers, page_title):
    fig, (ax,) = _page(page_title, 1)
    shade_window(ax, time_s, valid, label=True)
    ax.axhline(0.0, color=REFERENCE_COLOUR, linewidth=0.8)
    for name in observers:
        column = f"error_{name}_deg"
        if _has_data(frame, column):
            draw_trace(ax, time_s, _values(frame, column), color=observer_colour(name, observers),
                    linewidth=1.3, label=display_name(name))
        _smoothed_line(ax, frame, time_s, name, observers, 1)
    ax.set_ylabel("sideslip error, estimate - reference (deg)", fontsize=LABEL_PT)
    _legend(ax)
    return fig


def _stiffness_page(frame, time_s, valid, observers, nominal, page_title, labels: PlotLabels):
    tags = list(labels.groups)
    fig, axes = _page(page_title, len(tags))
    length_pt = 0.95 * axes_height_in(len(tags)) * 72.0
    ylabels = {}
    for tag in tags:
        c0 = nominal.get(tag)
        ylabels[tag] = (f"C0 + ΔC (kN/rad)\n{labels.groups[tag]}" if c0 is not None and np.isfinite(c0)
                        else f"ΔC (kN/rad)\n{labels.groups[tag]}, no nominal")
    # every axis label of the page at one size: the size the longest needs
    size = min(fit_axis_label(text, length_pt)[1] for text in ylabels.values()) if tags else LABEL_PT
    for index, (ax, tag) in enumerate(zip(axes, tags)):
        shade_window(ax, time_s, valid, label=index == 0)
        c0 = nominal.get(tag)
        if c0 is not None and np.isfinite(c0):
            ax.axhline(c0 / 1e3, color=REFERENCE_COLOUR, linestyle="--", linewidth=1.2,
                       label=f"nominal C0 = {c0 / 1e3:.0f} kN/rad")
        else:
            c0 = 0.0
        for name in observers:
            column = f"dC_{tag}_{name}"
            if name in ADAPTIVE_OBSERVERS and _has_data(frame, column):
                draw_trace(ax, time_s, (c0 + _values(frame, column)) / 1e3, color=observer_colour(name, observers),
                        linewidth=1.3, label=display_name(name))
        text, _size = fit_axis_label(ylabels[tag], length_pt, largest=size)
        ax.set_ylabel(text, fontsize=size)
        _legend(ax)
    return fig


def _friction_page(frame, time_s, valid, observers, page_title):
    fig, (ax_mu, ax_vf) = _page(page_title, 2)
    colour = observer_colour("fukf", observers)
    shade_window(ax_mu, time_s, valid, label=True)
    shade_window(ax_vf, time_s, valid, label=False)
    if _has_data(frame, "mu0_fukf"):
        mu0 = _values(frame, "mu0_fukf")
        draw_trace(ax_mu, time_s, mu0, color=colour, linewidth=1.5, label="static friction μ0")
        if _has_data(frame, "mu_ratio_fukf"):
            draw_trace(ax_mu, time_s, mu0 * _values(frame, "mu_ratio_fukf"), color=colour, linestyle="--",
                       linewidth=1.5, label="sliding friction μf = μ0 · (μf/μ0)")
    ax_mu.set_ylabel("friction coefficient (-)", fontsize=LABEL_PT)
    _legend(ax_mu)
    if _has_data(frame, "vf_fukf"):
        draw_trace(ax_vf, time_s, _values(frame, "vf_fukf"), color=colour, linewidth=1.5,
                   label="friction decay speed Vf")
    ax_vf.set_ylabel("Vf (m/s)", fontsize=LABEL_PT)
    _legend(ax_vf)
    return fig


def _input_page(frame, time_s, valid, page_title, labels: PlotLabels):
    tags = list(labels.axles)
    slip_columns = [f"slip_{tag}" for tag in tags if _has_data(frame, f"slip_{tag}")]
    rows = 2 + (1 if slip_columns else 0)
    fig, axes = _page(page_title, rows, right_axis=True)
    for index, ax in enumerate(axes):
        shade_window(ax, time_s, valid, label=index == 0)
    ax_speed, ax_steer = axes[0], axes[1]
    if _has_data(frame, "speed_m_s"):
        draw_trace(ax_speed, time_s, _values(frame, "speed_m_s") * 3.6, color="#0072B2", linewidth=1.5,
                      label="forward speed u")
    ax_speed.set_ylabel("speed (km/h)", fontsize=LABEL_PT)
    right = ax_speed.secondary_yaxis("right", functions=(lambda kmh: kmh / 3.6, lambda ms: ms * 3.6))
    right.set_ylabel("speed (m/s)", fontsize=LABEL_PT)
    right.tick_params(labelsize=TICK_PT)
    _legend(ax_speed)
    if _has_data(frame, "steer_rad"):
        draw_trace(ax_steer, time_s, np.degrees(_values(frame, "steer_rad")), color="#0072B2", linewidth=1.5,
                      label="road-wheel steer angle (positive left)")
    ax_steer.set_ylabel("steer (deg)", fontsize=LABEL_PT)
    _legend(ax_steer)
    if slip_columns:
        ax_slip = axes[2]
        for column in slip_columns:
            draw_trace(ax_slip, time_s, 100.0 * _values(frame, column), color=axle_colour(column[5:], tags),
                         linewidth=1.2, label=labels.axles[column[5:]])
        ax_slip.set_ylabel("longitudinal slip (%)\nbraking positive", fontsize=LABEL_PT)
        _legend(ax_slip)
    return fig


def planned_pages(timeseries: Columns, observers: Sequence[str], labels: PlotLabels | Mapping | None = None
                  ) -> list[str]:
    """The page kinds ``write_log_plots`` writes for this timeseries (``PAGE_*`` names, in order;
    the sideslip page is named after unit 1: "tractor sideslip" on the paper's vehicle)."""
    labels = PlotLabels.from_mapping(labels)
    frame = numeric_columns(timeseries)
    pages = []
    if _has_data(frame, "beta_ref_deg") or any(_has_data(frame, f"beta_{o}_deg") for o in observers):
        pages.append(labels.sideslip_page)
    if any(_has_data(frame, f"error_{o}_deg") for o in observers):
        pages.append(PAGE_ERROR)
    if any(_has_data(frame, f"dC_{tag}_{o}") for o in observers if o in ADAPTIVE_OBSERVERS
           for tag in labels.groups):
        pages.append(PAGE_STIFFNESS)
    if "fukf" in observers and any(_has_data(frame, c) for c in ("mu0_fukf", "mu_ratio_fukf", "vf_fukf")):
        pages.append(PAGE_FRICTION)
    if _has_data(frame, "speed_m_s") or _has_data(frame, "steer_rad"):
        pages.append(PAGE_INPUTS)
    return pages


def _normalise_nominal(nominal: Mapping[str, float]) -> dict[str, float]:
    """Accept keys ``1f``/``1r``/``2`` (also ``dC_1f``, ``C_1f`` spellings) -> N/rad floats."""
    out: dict[str, float] = {}
    for key, value in (nominal or {}).items():
        tag = str(key)
        for prefix in ("dC_", "C_"):
            if tag.startswith(prefix):
                tag = tag[len(prefix):]
        if value is not None:
            out[tag] = float(value)
    return out


def write_log_plots(path: Path, timeseries: Columns, observers: Sequence[str], *, title: str,
                    nominal_stiffness_N_per_rad: Mapping[str, float],
                    labels: PlotLabels | Mapping | None = None) -> list[str]:
    """Write the plots of one log to the PDF ``path``; return the page titles in page order.

    ``timeseries`` has the result columns (``time`` in s, ``beta_<obs>_deg``, ...): a DataFrame
    or a mapping column -> (N,) array;
    ``observers`` the observers to draw, in the order of the legend; ``title`` heads every page
    (``"<title>: <page kind>"``); ``nominal_stiffness_N_per_rad`` the nominal axle cornering
    stiffness C0 in N/rad by axle tag (``1f``, ``1r``, ``2``), drawn as C0 + dC (without a
    nominal, dC alone), keyed by adaptive group (the suffix of its ``dC_<group>`` columns);
    ``labels`` (:class:`PlotLabels` or a mapping of its fields) names unit 1, the groups and the
    axles as vehicle.toml does (default: the paper's vehicle). Writes nothing and returns [] when
    there is nothing to plot.
    """
    labels = PlotLabels.from_mapping(labels)
    path = Path(path)
    observers = list(observers)
    nominal = _normalise_nominal(nominal_stiffness_N_per_rad)
    frame = numeric_columns(timeseries)
    kinds = planned_pages(frame, observers, labels)
    if not kinds:
        return []
    titles = []
    with pdf_pages(path, {"Title": f"{title}: sideslip observers", "Creator": "sideslip-cli"}) as pdf:
        for page_title, fig in _pages(frame, kinds, observers, nominal, title, labels):
            pdf.savefig(fig)        # before the next page: it may be drawn on the same figure
            titles.append(page_title)
    return titles


def _pages(frame: _Numeric, kinds: Sequence[str], observers: list[str], nominal: dict[str, float],
           title: str, labels: PlotLabels) -> Iterator[tuple[str, object]]:
    """(page title, figure) for each page kind, one after the other: a figure is valid until the
    next page is asked for (:class:`_PageFigures`)."""
    rows = len(next(iter(frame.values()))) if frame else 0
    time_s = _values(frame, "time") if "time" in frame else np.arange(rows, dtype=float)
    valid = _valid_mask(frame)
    for kind in kinds:
        page_title = f"{title}: {kind}"
        if kind == labels.sideslip_page:
            fig = _sideslip_page(frame, time_s, valid, observers, page_title, labels)
        elif kind == PAGE_ERROR:
            fig = _error_page(frame, time_s, valid, observers, page_title)
        elif kind == PAGE_STIFFNESS:
            fig = _stiffness_page(frame, time_s, valid, observers, nominal, page_title, labels)
        elif kind == PAGE_FRICTION:
            fig = _friction_page(frame, time_s, valid, observers, page_title)
        else:
            fig = _input_page(frame, time_s, valid, page_title, labels)
        yield page_title, fig
