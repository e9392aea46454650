"""The compile notice of sideslip_cli.console: once, on stderr, for our kernels only."""

from __future__ import annotations

import pytest
from numba.core import event

from filters.compiled import kernels
from sideslip_cli import console


def _compile_event(dispatcher) -> None:
    event.start_event("numba:compile", data={"dispatcher": dispatcher, "args": (), "return_type": None})
    event.end_event("numba:compile", data={"dispatcher": dispatcher, "args": (), "return_type": None})


@pytest.mark.parametrize("engine,expected", [("auto", 1), ("compiled", 1), ("numpy", 0)])
def test_the_first_kernel_compilation_is_announced_once(capsys, engine, expected):
    with console.kernel_compilation_notice(engine):
        _compile_event(kernels.run_kf)
        _compile_event(kernels.run_ukf)
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.count("compiling the observer kernels") == expected
    # outside the block nothing listens any more
    _compile_event(kernels.run_kf)
    assert capsys.readouterr().err == ""


def test_other_numba_compilations_are_not_announced(capsys):
    from numba import njit

    @njit
    def unrelated(x):
        return x + 1

    with console.kernel_compilation_notice("auto"):
        assert unrelated(1) == 2
    assert capsys.readouterr().err == ""
