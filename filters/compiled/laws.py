"""The tyre laws of ``filters.tyre_laws`` compiled for the kernels: each one ``numba.njit(inline=
"always")``, so that a kernel calling it on scalars holds its arithmetic in line (no call, the same
code the law would be written out as). Built here, at import of ``filters.compiled``: ``filters``
itself does not import numba.

A law calls the laws before it in ``tyre_laws.LAWS`` by name; here it is compiled with a namespace
in which those names are the compiled laws (the same code object as the numpy reference's).
"""

from __future__ import annotations

import types

from numba import njit

from filters import tyre_laws


def _compile_laws() -> dict:
    namespace = dict(vars(tyre_laws))
    compiled = {}
    for name in tyre_laws.LAWS:
        source = getattr(tyre_laws, name)
        fn = types.FunctionType(source.__code__, namespace, name, source.__defaults__, source.__closure__)
        fn.__doc__ = source.__doc__
        compiled[name] = namespace[name] = njit(inline="always")(fn)
    return compiled


_LAWS = _compile_laws()
linear_force = _LAWS["linear_force"]
adaptive_raw_stiffness = _LAWS["adaptive_raw_stiffness"]
adaptive_stiffness = _LAWS["adaptive_stiffness"]
friction_terms = _LAWS["friction_terms"]
fancher_slip_terms = _LAWS["fancher_slip_terms"]
fancher_factors = _LAWS["fancher_factors"]
fancher_lateral_force = _LAWS["fancher_lateral_force"]
