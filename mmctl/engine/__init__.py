"""Compiled hot path: numba kernels of the closed loop, a DOP853 integrator with domain events,
an ensemble integrator (issue 10) and the periodic QR pass of the periodic Schur decomposition."""
