"""Errors of the ingestion layer: each a ValueError, so the CLI's one error boundary turns
it into one line on stderr and exit status 2; each message names the topic or the key."""


class IngestError(ValueError):
    """A recording that cannot be read as asked."""


class OptionsError(IngestError):
    """A bad ``--remap``, ``--map`` file, joint name or ``--vehicle`` path."""


class TopicError(IngestError):
    """A topic missing, of the wrong type, without its joint, or without enough valid
    samples."""


class DropoutError(IngestError):
    """A stream without samples for longer than the layer bridges."""


class TooShortError(IngestError):
    """Streams that overlap for too short a time to put on a common grid."""


class UnusableError(IngestError):
    """A recording that a verb cannot use (too short, a rate too low, not moving)."""
