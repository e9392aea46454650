"""Vehicle model, tyre laws and the sideslip observers of Morrison & Cebon (2016).

This package imports numpy and scipy only (a test enforces it).
"""
