r"""N variants of one model at once, SIMD across them: what ``run_batch`` and ``ntv bench`` call.

A batch (the Monte Carlo floor, a sweep, ``ntv bench``'s 256 variants) runs N copies of
one constraint topology at one step: the same rows between the same bodies, the same
springs and tires on the same bodies, only the numbers differ. :func:`integrate_many`
cuts such a batch into blocks of BLOCK_VARIANTS and runs each through the kernel that
:mod:`.batch_code` generates for the topology and the block width (each stage one loop over
the block's variants with the whole stage inside as straight-line code, so LLVM
vectorises it across them), the blocks in threads, one per core.

Each variant's trajectory equals its own :func:`.multibody.integrate` (and the generated
scalar kernel of :mod:`.schur_code`) to the bit (``test_batch_kernel_equals_scalar_kernel``).
A variant whose constraints lose rank (the scalar kernel raises) or whose body angle
leaves the range of :func:`.multibody._sincos` is flagged, not raised: the others go on,
and :func:`integrate_many` returns None for it (its caller runs it by itself, which says
where). The inputs are taken in windows of WINDOW_STEPS steps (the tables of 256
variants of a 20 s run at 2.5 ms would be 360 MB).
"""
from __future__ import annotations

from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any, NamedTuple

import numpy as np

from ntv_sim import fanout
from ntv_sim.model import batch_code
from ntv_sim.model import multibody as mb

WINDOW_STEPS = 400            # steps per kernel call (the tables copied for each window)
# variants per kernel call, the generated kernel's width (notes/speed.md, session 15: of 8,
# 16, 32 and 64, 16 fastest); a smaller block is filled up with copies of its last variant
BLOCK_VARIANTS = 16
# below this many variants of one topology the scalar kernel in threads is as fast (a
# block of 16 costs about 2.2 scalar runs on one core; notes/speed.md, session 15)
MIN_VARIANTS = 4


class Topology(NamedTuple):
    """What the variants of a batch share: which rows, springs and tires join which bodies."""

    kind: mb.IntArray
    body_i: mb.IntArray
    body_j: mb.IntArray
    driven: mb.BoolArray
    spring_bodies: mb.IntArray   # (ns, 2)
    tire_body: mb.IntArray       # (nt,)
    tilt_bodies: mb.IntArray     # (2,)


def topology(rows: mb.ConstraintRows, forces: mb.ForceElements) -> Topology:
    """The shared part of a variant's model (its integer arrays)."""
    return Topology(rows.kind, rows.body_i, rows.body_j, rows.driven, forces.springs.bodies,
                    forces.tires.body, forces.tilt_bodies)


def batch_key(args: Sequence[Any]) -> tuple[Any, ...]:
    """What the calls of one :func:`integrate_many` batch must share: the step, the steps,
    the sampling, the topology and the sizes (``args``: :func:`.multibody.integrate`'s)."""
    q, qd, h, n_steps, every, tables, q_extra, rows, forces = args
    top = topology(rows, forces)
    return (float(h), int(n_steps), int(every), q.shape, tables.road_y.shape[1:],
            forces.mass.shape, *(np.ascontiguousarray(a).tobytes() + bytes(str(a.shape), 'ascii')
                                 for a in top))


def side_by_side(calls: Sequence[Sequence[Any]], threads: int = 0
                 ) -> list[mb.Trajectory | None]:
    """:func:`integrate_many` of the calls of each :func:`batch_key` that has at least
    ``MIN_VARIANTS`` of them; None for the others (too few to gain: the caller runs them
    alone) and for a variant that failed."""
    groups: dict[tuple[Any, ...], list[int]] = {}
    for i, call in enumerate(calls):
        groups.setdefault(batch_key(call), []).append(i)
    out: list[mb.Trajectory | None] = [None] * len(calls)
    for members in groups.values():
        if len(members) >= MIN_VARIANTS:
            for i, run in zip(members, integrate_many([calls[i] for i in members], threads)):
                out[i] = run
    return out


def integrate_many(calls: Sequence[Sequence[Any]], threads: int = 0,
                   block: int = BLOCK_VARIANTS) -> list[mb.Trajectory | None]:
    """:func:`.multibody.integrate` of every call (all of one :func:`batch_key`), ``block``
    variants to a kernel call (the generated kernel's width), the blocks in threads (0: one
    per core; the kernel releases the GIL). A variant that failed (lost rank, an angle out
    of range) is None."""
    keys = {batch_key(c) for c in calls}
    if len(keys) > 1:
        raise ValueError('a batch holds calls of one step, length and topology')
    blocks = [calls[i:i + block] for i in range(0, len(calls), block)]
    # the generated module written and imported here, not by two threads at once
    for b in blocks:
        batch_code.block_kernel(b, block)
    n = min(threads or fanout.default_workers(), len(blocks))

    def one(b: Sequence[Sequence[Any]]) -> list[mb.Trajectory | None]:
        return batch_code.integrate_block(b, block, WINDOW_STEPS)
    if n <= 1:
        done = [one(b) for b in blocks]
    else:
        with ThreadPoolExecutor(n) as pool:
            done = list(pool.map(one, blocks))
    return [t for b in done for t in b]
