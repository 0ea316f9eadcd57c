"""Numerical analysis of the closed loop: orbits and Floquet, zero dynamics, excitation, margins."""
