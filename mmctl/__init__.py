"""mmctl: path-following control analysis for a SCARA mobile manipulator."""

__version__ = "0.1.0"
