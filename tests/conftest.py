"""Test configuration: hypothesis runs derandomized so that CI results are reproducible."""

from hypothesis import settings

settings.register_profile("mmctl", derandomize=True, print_blob=True)
settings.load_profile("mmctl")
