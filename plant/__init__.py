"""The built-in nonlinear tractor-semitrailer plant used by ``sideslip-cli simulate``.

Independent of the observer model in ``filters`` on purpose: it shares only the parameter
dataclasses (values, not equations), so that a sign or modelling mistake in one shows up as a
disagreement with the other.
"""
