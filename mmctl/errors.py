"""Error types shared by every mmctl module.

Bad input is reported by raising :class:`MmctlInputError` (a ``ValueError``) whose
message names the offending field.  The CLI turns it into one line on stderr and
exit code 2, never a traceback.
"""

from __future__ import annotations

__all__ = ["MmctlInputError"]


class MmctlInputError(ValueError):
    """Invalid user input (scenario field, CLI option, path data, gains...).

    Parameters
    ----------
    field : str
        Dotted name of the offending field, e.g. ``"path.radius"``.  Empty when no
        single field is to blame.
    message : str
        What is wrong and, where possible, what was received and what is expected.
    """

    def __init__(self, field: str, message: str):
        self.field = field
        self.message = message
        super().__init__(f"{field}: {message}" if field else message)
