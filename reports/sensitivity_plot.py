"""sensitivity.pdf: observer sideslip for each parameter variant (paper Figure 15) and RMS per factor.

Traces are decimated for display like plots.pdf (:func:`reports.plots.display_decimate`); the RMS
table is computed from the full-rate samples before. matplotlib is imported only when writing.
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping

import numpy as np
import pandas as pd

from reports.plots import display_decimate

A4_LANDSCAPE_IN = (11.69, 8.27)


def write_sensitivity_plots(path: Path, time_s: np.ndarray, beta_ref_deg: np.ndarray,
                            traces: Mapping[str, Mapping[float, np.ndarray]], table: pd.DataFrame,
                            *, title: str, unit1: str = "tractor") -> list[str]:
    """One page per parameter (sideslip of every variant against the reference), then RMS vs factor.
    ``unit1`` names the vehicle's first unit (whose sideslip is estimated) on the axes."""
    from matplotlib.backends.backend_pdf import PdfPages
    from matplotlib.figure import Figure

    titles: list[str] = []
    with PdfPages(path) as pdf:
        for name, by_factor in traces.items():
            fig = Figure(figsize=A4_LANDSCAPE_IN)
            ax = fig.add_subplot(1, 1, 1)
            ax.plot(*display_decimate(time_s, beta_ref_deg), color="black", linewidth=2.0, label="reference")
            for factor, beta in sorted(by_factor.items()):
                style = "-" if factor == 1.0 else "--"
                ax.plot(*display_decimate(time_s, beta), style, linewidth=1.2, label=f"{name} x {factor:g}")
            titles.append(_finish_page(pdf, fig, ax, "time (s)", f"{unit1} sideslip (deg)",
                                       f"{title}: sensitivity to {name}"))
        fig = Figure(figsize=A4_LANDSCAPE_IN)
        ax = fig.add_subplot(1, 1, 1)
        for name, rows in table.groupby("parameter", sort=False):
            ax.plot(rows["factor"], rows["rms_deg"], "o-", label=name)
        titles.append(_finish_page(pdf, fig, ax, "parameter / nominal value (-)", "RMS sideslip error (deg)",
                                   f"{title}: RMS error against parameter factor"))
    return titles


def _finish_page(pdf, fig, ax, xlabel: str, ylabel: str, title: str) -> str:
    """Label, grid and legend a one-axes page, add it to ``pdf`` and return its title."""
    ax.set_xlabel(xlabel, fontsize=12)
    ax.set_ylabel(ylabel, fontsize=12)
    ax.set_title(title, fontsize=13)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=10)
    pdf.savefig(fig)
    return title
