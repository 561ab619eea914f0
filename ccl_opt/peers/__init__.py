"""Validation peers: independent models of the same chain, used by tests and benchmarks
only (``mujoco``: the array as an MJCF model, run by MuJoCo). Never imported by the
library itself.

May import the core only.
"""
