"""Fixtures shared by the formats tests (the real files are read in place, never copied)."""

from __future__ import annotations

import pytest

from realdata_frames import CSS_MF4


@pytest.fixture(scope="session")
def css_mf4_messages(realdata):
    """Every frame of the CSS Electronics MF4, read once by python-can's MF4Reader (the reference)."""
    import can

    return list(can.MF4Reader(str(realdata / CSS_MF4)))
