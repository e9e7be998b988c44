"""Errors of the bag layer (ntv_bag): one small module, subclasses of the built-ins.

Callers can catch either the specific class or ``ValueError`` (the ``ntv`` CLI's error
boundary turns both into a one-line message and exit status 2), as
``rosbags/rosbag2/errors.py`` and python-control do.
"""


class BagReadError(ValueError):
    """A path that is not a readable bag, or a bag damaged beyond what was asked.

    Parameters
    ----------
    message : str
        What was expected and what was found.
    recovered : int or None
        How many complete messages before the damage could be recovered (``None`` when
        the question does not apply, e.g. the path is not a bag at all).
    """

    def __init__(self, message: str, recovered: int | None = None):
        super().__init__(message)
        self.recovered = recovered


class BagWriteError(ValueError):
    """Writing a bag failed, or the bag does not hold what was written to it."""


class BagRecoveredWarning(UserWarning):
    """A damaged bag was read: only the messages before the damage were returned."""


class BagStorageError(OSError):
    """The storage refused a write (a full disk, a file-size limit): sqlite3's errors as
    an OSError, like the MCAP file's own."""
