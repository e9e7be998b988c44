"""What the verbs that read measured data share: the recording read through the one
ingestion layer as the verb needs it (:func:`ntv_ingest.check.read_for`), what was
conditioned said on stderr, one line each."""
from __future__ import annotations

from pathlib import Path
import sys

from ntv_ingest import check
from ntv_ingest.options import IngestOptions
from ntv_ingest.recording import Recording


def read(path: str | Path, options: IngestOptions, verb: str) -> Recording:
    """The recording at ``path`` for ``verb`` (``forces``, ``compare``, ``gap``), its
    conditioning reported on stderr."""
    rec = check.read_for(verb, path, options)
    for line in rec.report.lines():
        print(f'ntv {verb}: {path}: {line}', file=sys.stderr)
    return rec
