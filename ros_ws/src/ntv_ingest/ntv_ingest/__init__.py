"""Measured data in: a recording read, checked and conditioned once, the same way for
every consumer (``ntv forces``, ``ntv compare``, ``ntv gap``)."""
