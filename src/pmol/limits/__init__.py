"""Limits on the commanded setpoint: the banded QP, its solvers, per-sample governing.

See :mod:`pmol.limits.constraints` for the layout of the package.
"""
