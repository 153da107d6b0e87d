"""Plant models: state layouts and time derivatives only (paper frame: x east, y north, z up).

Nothing in this package imports any other part of rvz.
"""
