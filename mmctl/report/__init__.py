"""Figures, CSV and HTML outputs."""
