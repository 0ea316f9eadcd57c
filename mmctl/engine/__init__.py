"""Compiled hot path: numba kernels of the closed loop, a DOP853 integrator with domain events
and an ensemble integrator (issue 10)."""
