"""sensitivity.pdf: observer sideslip for each parameter variant (paper Figure 15) and RMS per factor."""

from __future__ import annotations

from pathlib import Path
from typing import Mapping

import numpy as np
import pandas as pd
from matplotlib.backends.backend_pdf import PdfPages
from matplotlib.figure import Figure

A4_LANDSCAPE_IN = (11.69, 8.27)


def write_sensitivity_plots(path: Path, time_s: np.ndarray, beta_ref_deg: np.ndarray,
                            traces: Mapping[str, Mapping[float, np.ndarray]], table: pd.DataFrame,
                            *, title: str) -> list[str]:
    """One page per parameter (sideslip of every variant against the reference), then RMS vs factor."""
    titles: list[str] = []
    with PdfPages(path) as pdf:
        for name, by_factor in traces.items():
            fig = Figure(figsize=A4_LANDSCAPE_IN)
            ax = fig.add_subplot(1, 1, 1)
            ax.plot(time_s, beta_ref_deg, color="black", linewidth=2.0, label="reference")
            for factor, beta in sorted(by_factor.items()):
                style = "-" if factor == 1.0 else "--"
                ax.plot(time_s, beta, style, linewidth=1.2, label=f"{name} x {factor:g}")
            ax.set_xlabel("time (s)", fontsize=12)
            ax.set_ylabel("tractor sideslip (deg)", fontsize=12)
            page = f"{title}: sensitivity to {name}"
            ax.set_title(page, fontsize=13)
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=10)
            pdf.savefig(fig)
            titles.append(page)
        fig = Figure(figsize=A4_LANDSCAPE_IN)
        ax = fig.add_subplot(1, 1, 1)
        for name, rows in table.groupby("parameter", sort=False):
            ax.plot(rows["factor"], rows["rms_deg"], "o-", label=name)
        ax.set_xlabel("parameter / nominal value (-)", fontsize=12)
        ax.set_ylabel("RMS sideslip error (deg)", fontsize=12)
        page = f"{title}: RMS error against parameter factor"
        ax.set_title(page, fontsize=13)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=10)
        pdf.savefig(fig)
        titles.append(page)
    return titles
