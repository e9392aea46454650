"""pipeline.window_outside_log: a [[manoeuvre]] window typed beyond the log's samples is named."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sideslip_cli.pipeline import window_outside_log

T = np.arange(0.0, 6.0 + 1e-9, 0.01)       # a 6 s log at 100 Hz, s from its start
CONFIG = Path("day") / "sideslip.toml"


def test_a_window_wholly_after_the_log_names_the_file_the_key_and_the_span():
    """Before: only 'no sample counts for the RMS', naming neither the file nor the log's length."""
    note = window_outside_log((10.0, 20.0), T, CONFIG)
    assert note is not None and "outside the log" in note and str(CONFIG) in note
    assert "window = [10, 20]" in note and "6.00 s" in note


def test_a_window_that_ends_after_the_log_says_what_the_rms_covers():
    note = window_outside_log((3.0, 20.0), T, CONFIG)
    assert note is not None and "beyond the log" in note and "[3, 6.00]" in note


def test_a_window_inside_the_log_or_ending_on_its_last_sample_is_not_noted():
    assert window_outside_log((0.0, 6.0), T, CONFIG) is None
    assert window_outside_log((1.0, 5.0), T, CONFIG) is None
    assert window_outside_log(None, T, CONFIG) is None
