r"""The batched kernel of :mod:`.batch`, generated per topology: each stage straight-line code.

The first batched kernel (notes/speed.md, session 14) ran the scalar kernel's loops with
an innermost loop over the variants: a loop per row, per body, per update of the sparse
factor (~350 loops an evaluation), each reading and writing arrays in memory. Here, for
one topology (which rows join which bodies, which springs and tires sit where:
:class:`.batch.Topology`) and one block width B, a module is written whose functions are
each one loop over the B variants with the whole of a stage inside it as straight-line
code:

* ``_accel``: (3) at one state (:func:`.multibody._accel_into`): sin and cos, the forces,
  the rows' Phi, Jacobian and gamma, the Schur complement and its factor
  (:mod:`.schur_code`'s unrolled pattern), the solve for lambda, q'';
* ``_project``: the first Newton iteration and the first velocity correction of
  :func:`.multibody._project_step`, and the test whether that variant needs more: a variant
  that does (rare: where an input jumps inside the step) is put back to its state before
  the projection and projected by :func:`.multibody._project_step` itself (``_project_one``).

Every intermediate is a local (in registers or on the stack), every array access is
``base + constant + v`` (flat arrays of B-wide rows, the offsets literals), and each loop
reads one state array, the tables and the parameters and writes one array: LLVM then
checks each pair of arrays once for overlap and vectorises the loop across variants.
The Jacobian's constant entries (0, +-1 of the point and angle rows) are folded where the
text is written, so the Schur complement, J x and J^T lambda hold only the products that
are not trivially zero.

Each operation that is left is the scalar kernel's, in its order, so each variant's
trajectory equals its own scalar kernel call (``schur_code``, ``multibody.integrate``):
dropping a product with a constant zero from a sum changes nothing but, where the whole
sum is zero, the sign of that zero (which no later operation turns into a different
number: there is no division by such an entry). ``test_batch_kernel_equals_scalar_kernel``
compares every field with ``array_equal``.

The module is named by the hash of its text (which holds the hash of this file and of
:mod:`.multibody`, whose inlined functions numba's cache of it does not watch), in
``__pycache__/ntv_kernels`` beside :mod:`.schur_code`'s.
"""
from __future__ import annotations

from collections.abc import Sequence
import hashlib
import inspect
import sys
from types import ModuleType
from typing import Any

import llvmlite.binding as llvm
from numba import njit
import numpy as np

from ntv_sim.model import multibody as mb
from ntv_sim.model import schur_code
from ntv_sim.model.multibody import ANGLE, DIST, LINE, POINT_X, POINT_Y

Array = mb.Array

# Each generated loop reads ~200 rows of P and writes ~50 of its output; LLVM checks at run
# time that the written rows do not overlap the read ones, and merges the checks of the
# rows of one array into one only up to 100 pointers (beyond: "too many memory checks
# needed", the loop not vectorised). With the limit raised, a loop checks each pair of
# arrays once. Process-wide; it changes which loops vectorise, not what they compute.
llvm.set_option('ntv_sim', '-memory-check-merge-threshold=100000')

_LOADED: dict[tuple[bytes, int, tuple[bool, ...]], ModuleType] = {}


class Layout:
    """The slots of the packed arrays: the parameters P (slot, variant) and the input table
    rows T (grid row, slot, variant), both flat with the variant index last."""

    def __init__(self, nr: int, n: int, ns: int, nt: int):
        self.nr, self.n, self.ns, self.nt = nr, n, ns, nt
        self.n3 = 3 * n
        off = 0
        self.rows = off
        off += 6 * nr          # point_i x, y, point_j x, y, value 0, 1
        self.minv = off
        off += 3 * n
        self.mass = off
        off += n
        self.gravity = off
        off += 1
        self.springs = off
        off += 7 * ns          # point_i x, y, point_j x, y, length, stiffness, damping
        self.friction = off
        off += ns
        self.tires = off
        off += 5 * nt          # point x, y, section height, stiffness, damping
        self.stop = off
        off += 3
        self.q_extra = off
        off += 3 * n
        self.p_slots = off
        # the input tables' row: theta_d, its rate and acceleration, road y and y' per tire,
        # the lateral force, the tilt torque
        self.theta, self.road_y, self.road_yd = 0, 3, 3 + nt
        self.lateral, self.torque = 3 + 2 * nt, 4 + 2 * nt
        self.t_slots = 5 + 2 * nt


class _Text:
    """Straight-line code for one variant ``v`` (a loop body), values in fresh locals."""

    def __init__(self, width: int, indent: str):
        self.width = width
        self.indent = indent
        self.lines: list[str] = []
        self.count = 0
        self.loaded: dict[tuple[str, str], str] = {}

    def fresh(self, hint: str = 't') -> str:
        name = f'{hint}_{self.count}'
        self.count += 1
        return name

    def let(self, expr: str, hint: str = 't') -> str:
        name = self.fresh(hint)
        self.lines.append(f'{self.indent}{name} = {expr}')
        return name

    def raw(self, line: str) -> None:
        self.lines.append(self.indent + line)

    def load(self, array: str, slot: int | str) -> str:
        """array[slot * width + v] once per body of text (``slot`` may name a row offset)."""
        key = (array, str(slot))
        if key not in self.loaded:
            index = (f'{slot * self.width} + v' if isinstance(slot, int)
                     else f'{slot} + v')
            self.loaded[key] = self.let(f'{array}[{index}]', array.lower())
        return self.loaded[key]

    def store(self, array: str, slot: int, value: str) -> None:
        self.raw(f'{array}[{slot * self.width} + v] = {value}')


# A Jacobian entry as the text knows it: (coefficient, name) with the coefficient 0, 1 or
# -1 and name None for a constant (the value is coefficient * name).
Entry = tuple[int, str | None]
ZERO: Entry = (0, None)
ONE: Entry = (1, None)
MINUS: Entry = (-1, None)


def _product(factors: list[Entry]) -> Entry | None:
    """The product of Jacobian entries and named values, left to right as the scalar kernel
    multiplies them; None where a factor is a constant zero."""
    sign = 1
    names: list[str] = []
    for c, name in factors:
        if c == 0:
            return None
        sign *= c
        if name is not None:
            names.append(name)
    if not names:
        return (sign, None)
    return (sign, ' * '.join(names))


def _signed(term: Entry) -> str:
    """The text of a product: (-a) * b * c is -(a * b * c) to the bit (negation is exact and
    rounding symmetric)."""
    c, body = term
    text = body if body is not None else '1.0'
    return f'-({text})' if c < 0 else f'({text})'


def _sum(terms: list[str | None]) -> str | None:
    """a + b + ... left to right, constant zeros dropped (module docstring)."""
    kept = [t for t in terms if t is not None]
    if not kept:
        return None
    return ' + '.join(kept) if len(kept) == 1 else '(' + ' + '.join(kept) + ')'


class _Stage:
    """The pieces of the scalar kernel as text for one variant (each the function of
    :mod:`.multibody` it names, operation for operation)."""

    def __init__(self, text: _Text, lay: Layout, top: tuple[np.ndarray, ...],
                 sym: mb._Pattern, friction: tuple[bool, ...]):
        self.t = text
        self.lay = lay
        (self.kind, self.bi, self.bj, self.driven, self.sp_b, self.tr_b,
         self.tilt_b) = top
        self.sym = sym
        self.friction = friction

    def p(self, slot: int) -> str:
        return self.t.load('P', slot)

    def table(self, slot: int) -> str:
        return self.t.load('T', f'gt + {slot * self.t.width}')

    def trig(self, q: list[str], bad: str) -> tuple[list[str], list[str]]:
        """:func:`.multibody._trig` (a body angle out of range flags the variant)."""
        t = self.t
        cos, sin = [], []
        for b in range(self.lay.n):
            x = q[3 * b + 2]
            t.raw(f'{bad} = {bad} | (abs({x}) > TRIG_LIMIT_RAD)')
            s, c = t.fresh('s'), t.fresh('c')
            t.raw(f'{s}, {c} = _sincos({x})')
            cos.append(c)
            sin.append(s)
        return cos, sin

    def between(self, q: list[str], qd: list[str], cs: tuple[list[str], list[str]], i: int,
                j: int, r: list[str], rate: bool) -> tuple[str, ...]:
        """The body-fixed points r = (x_i, y_i, x_j, y_j) of bodies i and j, as a spring and
        a constraint row of :mod:`.multibody` both use them: their arms s_i, s_j in the
        world (x, y each), d from point i to point j and (``rate``; else '') d'."""
        t = self.t
        cos, sin = cs
        six = t.let(f'{cos[i]} * {r[0]} - {sin[i]} * {r[1]}')
        siy = t.let(f'{sin[i]} * {r[0]} + {cos[i]} * {r[1]}')
        sjx = t.let(f'{cos[j]} * {r[2]} - {sin[j]} * {r[3]}')
        sjy = t.let(f'{sin[j]} * {r[2]} + {cos[j]} * {r[3]}')
        dx = t.let(f'{q[3 * j]} + {sjx} - {q[3 * i]} - {six}')
        dy = t.let(f'{q[3 * j + 1]} + {sjy} - {q[3 * i + 1]} - {siy}')
        ddx = ddy = ''
        if rate:
            wi, wj = qd[3 * i + 2], qd[3 * j + 2]
            ddx = t.let(f'{qd[3 * j]} - {wj} * {sjy} - {qd[3 * i]} + {wi} * {siy}')
            ddy = t.let(f'{qd[3 * j + 1]} + {wj} * {sjx} - {qd[3 * i + 1]} - {wi} * {six}')
        return six, siy, sjx, sjy, dx, dy, ddx, ddy

    def forces(self, q: list[str], qd: list[str], cs: tuple[list[str], list[str]]
               ) -> tuple[list[str], list[str], list[str]]:
        """:func:`.multibody._forces_into` at the table row ``gt``: Q, fn, fl."""
        t, lay = self.t, self.lay
        cos, sin = cs
        qf = [self.p(lay.q_extra + c) for c in range(lay.n3)]
        grav = self.p(lay.gravity)
        for b in range(lay.n):
            qf[3 * b + 1] = t.let(f'{qf[3 * b + 1]} - {self.p(lay.mass + b)} * {grav}', 'qf')
        for e in range(self.sp_b.shape[0]):
            i, j = int(self.sp_b[e, 0]), int(self.sp_b[e, 1])
            sp = [self.p(lay.springs + 7 * e + s) for s in range(7)]
            six, siy, sjx, sjy, dx, dy, ddx, ddy = self.between(q, qd, cs, i, j, sp[:4], True)
            length = t.let(f'np.sqrt({dx} * {dx} + {dy} * {dy})')
            ux = t.let(f'{dx} / {length}')
            uy = t.let(f'{dy} / {length}')
            rate = t.let(f'{ux} * {ddx} + {uy} * {ddy}')
            f = t.let(f'{sp[5]} * ({length} - {sp[4]}) + {sp[6]} * {rate}')
            if self.friction[e]:
                fr = self.p(lay.friction + e)
                f = t.let(f'{f} + {fr} * np.tanh({rate} / FRICTION_V_EPS) if {fr} != 0.0 '
                          f'else {f}')
            fx = t.let(f'{f} * {ux}')
            fy = t.let(f'{f} * {uy}')
            qf[3 * i] = t.let(f'{qf[3 * i]} + {fx}', 'qf')
            qf[3 * i + 1] = t.let(f'{qf[3 * i + 1]} + {fy}', 'qf')
            qf[3 * i + 2] = t.let(f'{qf[3 * i + 2]} + ({six} * {fy} - {siy} * {fx})', 'qf')
            qf[3 * j] = t.let(f'{qf[3 * j]} - {fx}', 'qf')
            qf[3 * j + 1] = t.let(f'{qf[3 * j + 1]} - {fy}', 'qf')
            qf[3 * j + 2] = t.let(f'{qf[3 * j + 2]} - ({sjx} * {fy} - {sjy} * {fx})', 'qf')
        nt = self.tr_b.shape[0]
        fn, total = [], '0.0'
        for w in range(nt):
            b = int(self.tr_b[w])
            tr = [self.p(lay.tires + 5 * w + s) for s in range(5)]
            sx = t.let(f'{cos[b]} * {tr[0]} - {sin[b]} * {tr[1]}')
            sy = t.let(f'{sin[b]} * {tr[0]} + {cos[b]} * {tr[1]}')
            yp = t.let(f'{q[3 * b + 1]} + {sy}')
            ypd = t.let(f'{qd[3 * b + 1]} + {qd[3 * b + 2]} * {sx}')
            fs = t.let(f'-{tr[3]} * ({yp} - {self.table(lay.road_y + w)} - {tr[2]})')    # (D1)
            fd = t.let(f'-{tr[4]} * ({ypd} - {self.table(lay.road_yd + w)})')          # (D2)
            fdp = t.let(f'{fd} if {fd} > 0.0 else 0.0')        # (D3): the damper never pulls
            fn.append(t.let(f'{fs} + {fdp} if {fs} > 0.0 else 0.0', 'fn'))
            total = t.let(f'{total} + {fn[w]}', 'tot')
        lateral = self.table(lay.lateral)
        fl = [t.let(f'{lateral} * {fn[w]} / {total} if {total} > 0.0 else 0.0', 'fl')
              for w in range(nt)]
        for w in range(nt):
            b = int(self.tr_b[w])
            tr0, tr1 = self.p(lay.tires + 5 * w), self.p(lay.tires + 5 * w + 1)
            cx = t.let(f'{cos[b]} * {tr0} - {sin[b]} * {tr1}')                          # (D5)
            cy = t.let(f'{self.table(lay.road_y + w)} - {q[3 * b + 1]}')
            qf[3 * b] = t.let(f'{qf[3 * b]} + {fl[w]}', 'qf')
            qf[3 * b + 1] = t.let(f'{qf[3 * b + 1]} + {fn[w]}', 'qf')
            qf[3 * b + 2] = t.let(f'{qf[3 * b + 2]} + ({cx} * {fn[w]} - {cy} * {fl[w]})',
                                  'qf')                                                # (D6)-(D7)
        b0, b1 = int(self.tilt_b[0]), int(self.tilt_b[1])
        st = [self.p(lay.stop + s) for s in range(3)]
        tau = self.table(lay.torque)
        rel = t.let(f'{q[3 * b1 + 2]} - {q[3 * b0 + 2]}')
        rel_d = t.let(f'{qd[3 * b1 + 2]} - {qd[3 * b0 + 2]}')
        above = t.let(f'{tau} - ({st[1]} * ({rel} - {st[0]}) + {st[2]} * {rel_d})')
        below = t.let(f'{tau} - ({st[1]} * ({rel} + {st[0]}) + {st[2]} * {rel_d})')
        on = t.let(f'{st[1]} > 0.0', 'on')
        low = t.let(f'{below} if {on} & ({rel} < -{st[0]}) else {tau}', 'tau')
        tau = t.let(f'{above} if {on} & ({rel} > {st[0]}) else {low}', 'tau')
        qf[3 * b1 + 2] = t.let(f'{qf[3 * b1 + 2]} + {tau}', 'qf')
        qf[3 * b0 + 2] = t.let(f'{qf[3 * b0 + 2]} - {tau}', 'qf')
        return qf, fn, fl

    def constraints(self, q: list[str], qd: list[str], cs: tuple[list[str], list[str]],
                    want_gamma: bool
                    ) -> tuple[list[str], list[list[Entry]], list[str | None], list[str | None]]:
        """:func:`.multibody._constraints_into` at the table row ``gt``: Phi, the compact
        Jacobian (entries, constants folded), gamma and Phi_t (None: the constant 0)."""
        t, lay = self.t, self.lay
        cos, sin = cs
        phi: list[str] = []
        jac: list[list[Entry]] = []
        gam: list[str | None] = []
        phit: list[str | None] = []
        for k in range(lay.nr):
            i, j, kind = int(self.bi[k]), int(self.bj[k]), int(self.kind[k])
            rv = [self.p(lay.rows + 6 * k + s) for s in range(6)]
            g: str | None = None
            pt: str | None = None
            if kind == ANGLE:
                ph = t.let(f'{q[3 * j + 2]} - {q[3 * i + 2]} - {rv[4]}')
                if self.driven[k]:
                    ph = t.let(f'{ph} - {self.table(lay.theta)}')
                    pt = t.let(f'-{self.table(lay.theta + 1)}')
                    if want_gamma:
                        g = self.table(lay.theta + 2)
                phi.append(ph)
                jac.append([ZERO, ZERO, MINUS, ZERO, ZERO, ONE])
                gam.append(g)
                phit.append(pt)
                continue
            ci, si = cos[i], sin[i]
            wi, wj = qd[3 * i + 2], qd[3 * j + 2]
            six, siy, sjx, sjy, dx, dy, ddx, ddy = self.between(
                q, qd, cs, i, j, rv[:4], want_gamma and kind in (LINE, DIST))
            if kind == POINT_X:
                phi.append(dx)
                jac.append([MINUS, ZERO, (1, siy), ONE, ZERO, (-1, sjy)])
                if want_gamma:
                    g = t.let(f'{wj} * {wj} * {sjx} - {wi} * {wi} * {six}')
            elif kind == POINT_Y:
                phi.append(dy)
                jac.append([ZERO, MINUS, (-1, six), ZERO, ONE, (1, sjx)])
                if want_gamma:
                    g = t.let(f'{wj} * {wj} * {sjy} - {wi} * {wi} * {siy}')
            elif kind == LINE:
                nx = t.let(f'{ci} * {rv[4]} - {si} * {rv[5]}')
                ny = t.let(f'{si} * {rv[4]} + {ci} * {rv[5]}')
                phi.append(t.let(f'{nx} * {dx} + {ny} * {dy}', 'phi'))
                j02 = t.let(f'(-{ny} * {dx} + {nx} * {dy}) - ({nx} * (-{siy}) + {ny} * {six})')
                j12 = t.let(f'{nx} * (-{sjy}) + {ny} * {sjx}')
                jac.append([(-1, nx), (-1, ny), (1, j02), (1, nx), (1, ny), (1, j12)])
                if want_gamma:
                    rest = t.let(f'(-{wi} * {wi} * ({nx} * {dx} + {ny} * {dy})'
                                 f' + 2.0 * {wi} * (-{ny} * {ddx} + {nx} * {ddy})'
                                 f' + {nx} * (-{wj} * {wj} * {sjx} + {wi} * {wi} * {six})'
                                 f' + {ny} * (-{wj} * {wj} * {sjy} + {wi} * {wi} * {siy}))')
                    g = t.let(f'-{rest}')
            elif kind == DIST:
                phi.append(t.let(f'0.5 * ({dx} * {dx} + {dy} * {dy} - {rv[4]} * {rv[4]})',
                                 'phi'))
                j02 = t.let(f'-({dx} * (-{siy}) + {dy} * {six})')
                j12 = t.let(f'{dx} * (-{sjy}) + {dy} * {sjx}')
                jac.append([(-1, dx), (-1, dy), (1, j02), (1, dx), (1, dy), (1, j12)])
                if want_gamma:
                    rest = t.let(f'({ddx} * {ddx} + {ddy} * {ddy}'
                                 f' + {dx} * (-{wj} * {wj} * {sjx} + {wi} * {wi} * {six})'
                                 f' + {dy} * (-{wj} * {wj} * {sjy} + {wi} * {wi} * {siy}))')
                    g = t.let(f'-{rest}')
            else:
                raise ValueError(f'row {k}: unknown row type {kind}')
            gam.append(g)
            phit.append(pt)
        return phi, jac, gam, phit

    def factor(self, jac: list[list[Entry]], minv: list[str], bad: str
               ) -> tuple[dict[tuple[int, int], str], list[str]]:
        """:mod:`.schur_code`'s ``_factor_into``: the factor's entries and 1 / L_kk."""
        t = self.t
        inv, con, lptr, lcol, uptr, urow, ucol, ustart = self.sym
        nr = self.lay.nr
        terms: dict[tuple[int, int], list[str | None]] = {}
        for r1, s1, r2, s2, b, p1, p2 in con:
            parts = []
            for d in range(3):
                pr = _product([jac[r1][3 * s1 + d], jac[r2][3 * s2 + d],
                               (1, minv[3 * b + d])])
                parts.append(None if pr is None else _signed(pr))
            terms.setdefault((int(p1), int(p2)), []).append(_sum(parts))
        a: dict[tuple[int, int], str] = {}
        for key, ts in sorted(terms.items()):
            s = _sum(ts)
            a[key] = t.let(s if s is not None else '0.0', 'a')
        dinv = []
        for k in range(nr):
            s = a[(k, k)] + ''.join(f' - {a[(k, int(p))]} * {a[(k, int(p))]}'
                                    for p in lcol[lptr[k]:lptr[k + 1]])
            s = t.let(s, 's')
            t.raw(f'{bad} = {bad} | ({s} <= 0.0)')
            diag = t.let(f'np.sqrt({s})', 'd')
            dinv.append(t.let(f'1.0 / {diag}', 'di'))
            a[(k, k)] = diag
            for e in range(uptr[k], uptr[k + 1]):
                m = int(urow[e])
                s = a[(m, k)] if (m, k) in terms else '0.0'
                s += ''.join(f' - {a[(m, int(p))]} * {a[(k, int(p))]}'
                             for p in ucol[ustart[e]:ustart[e + 1]])
                a[(m, k)] = t.let(f'({s}) * {dinv[k]}', 'l')
        return a, dinv

    def solve(self, a: dict[tuple[int, int], str], dinv: list[str], b: list[str]
              ) -> list[str]:
        """:mod:`.schur_code`'s ``_solve_factored``: A^-1 b."""
        t = self.t
        inv, con, lptr, lcol, uptr, urow, ucol, ustart = self.sym
        nr = self.lay.nr
        y = [''] * nr
        for k in range(nr):
            y[int(inv[k])] = b[k]
        for k in range(nr):
            s = y[k] + ''.join(f' - {a[(k, int(p))]} * {y[int(p)]}'
                               for p in lcol[lptr[k]:lptr[k + 1]])
            y[k] = t.let(f'({s}) * {dinv[k]}', 'y')
        for k in range(nr - 1, -1, -1):
            s = y[k] + ''.join(f' - {a[(int(urow[e]), k)]} * {y[int(urow[e])]}'
                               for e in range(uptr[k], uptr[k + 1]))
            y[k] = t.let(f'({s}) * {dinv[k]}', 'y')
        return [y[int(inv[k])] for k in range(nr)]

    def j_times(self, jac: list[list[Entry]], x: list[str]) -> list[str]:
        """:func:`.multibody._j_times_into`: Phi_q x."""
        out = []
        for k in range(self.lay.nr):
            i3, j3 = 3 * int(self.bi[k]), 3 * int(self.bj[k])
            pairs = []
            for c in range(3):
                a = _product([jac[k][c], (1, x[i3 + c])])
                b = _product([jac[k][3 + c], (1, x[j3 + c])])
                pairs.append(_sum([None if a is None else _signed(a),
                                   None if b is None else _signed(b)]))
            s = _sum(pairs)
            out.append(self.t.let(s if s is not None else '0.0', 'z'))
        return out

    def jt_times(self, jac: list[list[Entry]], lam: list[str]) -> list[str]:
        """:func:`.multibody._jt_times_into`: Phi_q^T lambda, in its order of sums."""
        acc: list[list[str | None]] = [[] for _ in range(self.lay.n3)]
        for k in range(self.lay.nr):
            i3, j3 = 3 * int(self.bi[k]), 3 * int(self.bj[k])
            for c in range(3):
                for side, base in ((0, i3), (1, j3)):
                    pr = _product([jac[k][3 * side + c], (1, lam[k])])
                    acc[base + c].append(None if pr is None else _signed(pr))
        out = []
        for c in range(self.lay.n3):
            s = _sum(acc[c])
            out.append(self.t.let(s if s is not None else '0.0', 'jt'))
        return out


def _accel_source(lay: Layout, st_args: tuple[object, ...], width: int) -> str:
    """``_accel(x, T, g, P, out)``: :func:`.multibody._accel_into` for every variant at the
    state x (q, q'); ``out`` receives q'', lambda, fn, fl and the failure flag (Layout's O
    slots). One array read for the state and one written: LLVM checks each pair of arrays
    a loop writes and reads for overlap at run time and gives up vectorising beyond 8."""
    t = _Text(width, ' ' * 8)
    st = _Stage(t, lay, *st_args)  # type: ignore[arg-type]
    q = [t.load('x', c) for c in range(lay.n3)]
    qd = [t.load('x', lay.n3 + c) for c in range(lay.n3)]
    t.raw('b = False')
    cs = st.trig(q, 'b')
    qf, fn, fl = st.forces(q, qd, cs)
    phi, jac, gam, phit = st.constraints(q, qd, cs, True)
    minv = [st.p(lay.minv + c) for c in range(lay.n3)]
    a, dinv = st.factor(jac, minv, 'b')
    vv = [t.let(f'{minv[c]} * {qf[c]}', 'mq') for c in range(lay.n3)]
    z = st.j_times(jac, vv)
    z = [z[k] if gam[k] is None else t.let(f'{z[k]} - {gam[k]}', 'z') for k in range(lay.nr)]
    lam = st.solve(a, dinv, z)
    jt = st.jt_times(jac, lam)
    for c in range(lay.n3):
        t.store('out', c, f'{minv[c]} * ({qf[c]} - {jt[c]})')
    for k in range(lay.nr):
        t.store('out', lay.n3 + k, lam[k])
    for w in range(lay.nt):
        t.store('out', lay.n3 + lay.nr + w, fn[w])
        t.store('out', lay.n3 + lay.nr + lay.nt + w, fl[w])
    t.store('out', lay.n3 + lay.nr + 2 * lay.nt, '1.0 if b else 0.0')
    head = ["@njit(cache=True, error_model='numpy', nogil=True)",
            'def _accel(x, T, g, P, out):',
            f'    gt = g * {lay.t_slots * width}',
            f'    for v in range({width}):']
    return '\n'.join(head + t.lines)


def _project_source(lay: Layout, st_args: tuple[object, ...], width: int) -> str:
    """``_project(x, T, g, P, xn)``: the first Newton iteration and velocity correction of
    :func:`.multibody._project_step` from the state x into xn, then in xn max|Phi| after
    them, 1 where the scalar kernel iterates on, and the failure flag (Layout's X slots).
    (Written in place, the loop did not vectorise: LLVM gave up on the dependences between
    the rows read and written in one array.)"""
    t = _Text(width, ' ' * 8)
    st = _Stage(t, lay, *st_args)  # type: ignore[arg-type]
    q = [t.load('x', c) for c in range(lay.n3)]
    qd = [t.load('x', lay.n3 + c) for c in range(lay.n3)]
    t.raw('b = False')
    minv = [st.p(lay.minv + c) for c in range(lay.n3)]
    cs = st.trig(q, 'b')
    phi, jac, _, _ = st.constraints(q, qd, cs, False)
    a, dinv = st.factor(jac, minv, 'b')
    z = st.solve(a, dinv, phi)
    jt = st.jt_times(jac, z)
    q1 = [t.let(f'{q[c]} - {minv[c]} * {jt[c]}', 'q') for c in range(lay.n3)]
    cs = st.trig(q1, 'b')
    phi, jac, _, phit = st.constraints(q1, qd, cs, False)
    viol = '0.0'
    for k in range(lay.nr):
        x = t.let(f'abs({phi[k]})', 'x')
        viol = t.let(f'{x} if {x} > {viol} else {viol}', 'viol')
    # the velocity: z = Phi_q q' + Phi_t, corrected once with the last factor, then the
    # residual that decides whether the scalar kernel corrects again
    z = st.j_times(jac, qd)
    z = [z[k] if phit[k] is None else t.let(f'{z[k]} + {phit[k]}', 'z') for k in range(lay.nr)]
    z = st.solve(a, dinv, z)
    jt = st.jt_times(jac, z)
    qd1 = [t.let(f'{qd[c]} - {minv[c]} * {jt[c]}', 'qd') for c in range(lay.n3)]
    z = st.j_times(jac, qd1)
    res = '0.0'
    for k in range(lay.nr):
        zk = z[k] if phit[k] is None else t.let(f'{z[k]} + {phit[k]}', 'z')
        x = t.let(f'abs({zk})', 'x')
        res = t.let(f'{x} if {x} > {res} else {res}', 'res')
    for c in range(lay.n3):
        t.store('xn', c, q1[c])
        t.store('xn', lay.n3 + c, qd1[c])
    t.store('xn', 2 * lay.n3, viol)
    t.store('xn', 2 * lay.n3 + 1, f'0.0 if ({viol} <= PROJECTION_TOL_M) & ({res} <= '
            f'PROJECTION_TOL_M) else 1.0')
    t.store('xn', 2 * lay.n3 + 2, '1.0 if b else 0.0')
    head = ["@njit(cache=True, error_model='numpy', nogil=True)",
            'def _project(x, T, g, P, xn):',
            f'    gt = g * {lay.t_slots * width}',
            f'    for v in range({width}):']
    return '\n'.join(head + t.lines)


_REST = '''

@njit(cache=True, error_model='numpy', nogil=True)
def _project_one(x, T, g, P, xn, v, top, sym):
    """:func:`.multibody._project_step` for variant v, from x into xn."""
    rows = ConstraintRows(top[0], top[1], top[2], np.empty((NR, 2)), np.empty((NR, 2)),
                          np.empty((NR, 2)), top[3], np.empty(N3))
    for k in range(NR):
        for s in range(2):
            rows.point_i[k, s] = P[(ROWS + 6 * k + s) * B + v]
            rows.point_j[k, s] = P[(ROWS + 6 * k + 2 + s) * B + v]
            rows.value[k, s] = P[(ROWS + 6 * k + 4 + s) * B + v]
    for c in range(N3):
        rows.minv[c] = P[(MINV + c) * B + v]
    qv = np.empty(N3)
    qdv = np.empty(N3)
    for c in range(N3):
        qv[c] = x[c * B + v]
        qdv[c] = x[(N3 + c) * B + v]
    drive = np.empty((1, 3))
    for s in range(3):
        drive[0, s] = T[g * TS * B + s * B + v]
    ws = _workspace(N3, NR, 0)
    viol = _project_step(qv, qdv, drive, 0, rows, sym, ws)
    for c in range(N3):
        xn[c * B + v] = qv[c]
        xn[(N3 + c) * B + v] = qdv[c]
    xn[2 * N3 * B + v] = viol


@njit(cache=True, error_model='numpy', nogil=True)
def integrate(x, h, n_steps, sample_every, T, P, top, sym, s0, oq, oqd, oqdd, olam, ofn, ofl):
    """:func:`.multibody.integrate` for the B variants of the flat state x (q then q', 2 3n B)
    and tables T (2 n_steps + 1, TS B): returns the final state, the largest residual (B,)
    and the failed variants' flags (B,); the samples go to rows s0.. of oq, oqd, oqdd
    (B, ns, 3n), olam (B, ns, nr), ofn, ofl (B, ns, nt), each variant's as the scalar
    kernel's."""
    nx = N3 * B
    x1 = np.zeros(NX * B)
    x1[:2 * nx] = x
    xn = np.zeros(NX * B)
    x2 = np.zeros(2 * nx)
    x3 = np.zeros(2 * nx)
    x4 = np.zeros(2 * nx)
    o1 = np.zeros(NO * B)
    o2 = np.zeros(NO * B)
    o3 = np.zeros(NO * B)
    o4 = np.zeros(NO * B)
    bad = np.zeros(B)
    worst = np.zeros(B)
    fb = (NO - 1) * B          # the failure flags in o
    hh = 0.5 * h
    h6 = h / 6.0
    for k in range(n_steps + 1):
        g = 2 * k
        _accel(x1, T, g, P, o1)
        for v in range(bad.shape[0]):
            bad[v] += o1[fb + v]
        if k % sample_every == 0:
            s = s0 + k // sample_every
            for v in range(B):
                for c in range(N3):
                    oq[v, s, c] = x1[c * B + v]
                    oqd[v, s, c] = x1[nx + c * B + v]
                    oqdd[v, s, c] = o1[c * B + v]
                for r in range(NR):
                    olam[v, s, r] = o1[nx + r * B + v]
                for w in range(NT):
                    ofn[v, s, w] = o1[nx + (NR + w) * B + v]
                    ofl[v, s, w] = o1[nx + (NR + NT + w) * B + v]
        if k == n_steps:
            break
        # q2 = q + h/2 q', q2' = q' + h/2 q'' (the scalar kernel's stage sums)
        for c in range(nx):
            x2[c] = x1[c] + hh * x1[nx + c]
        for c in range(nx):
            x2[nx + c] = x1[nx + c] + hh * o1[c]
        _accel(x2, T, g + 1, P, o2)
        for c in range(nx):
            x3[c] = x1[c] + hh * x2[nx + c]
        for c in range(nx):
            x3[nx + c] = x1[nx + c] + hh * o2[c]
        _accel(x3, T, g + 1, P, o3)
        for c in range(nx):
            x4[c] = x1[c] + h * x3[nx + c]
        for c in range(nx):
            x4[nx + c] = x1[nx + c] + h * o3[c]
        _accel(x4, T, g + 2, P, o4)
        for c in range(nx):
            x1[c] = x1[c] + h6 * (x1[nx + c] + 2.0 * x2[nx + c] + 2.0 * x3[nx + c]
                                  + x4[nx + c])
        for c in range(nx):
            x1[nx + c] = x1[nx + c] + h6 * (o1[c] + 2.0 * o2[c] + 2.0 * o3[c] + o4[c])
        for v in range(bad.shape[0]):
            bad[v] += o2[fb + v] + o3[fb + v] + o4[fb + v]
        _project(x1, T, g + 2, P, xn)
        for v in range(B):
            bad[v] += xn[(NX - 1) * B + v]
            if xn[(NX - 2) * B + v] != 0.0 and bad[v] == 0.0:
                _project_one(x1, T, g + 2, P, xn, v, top, sym)
            viol = xn[(NX - 3) * B + v]
            worst[v] = viol if viol > worst[v] else worst[v]
        x1, xn = xn, x1
    return x1[:2 * nx].copy(), worst, bad
'''


def source(top: tuple[np.ndarray, ...], sym: mb._Pattern, friction: tuple[bool, ...],
           width: int) -> str:
    """The text of the batched kernel module for one topology (``top``: the arrays of a
    :class:`.batch.Topology`), the springs with friction and the block width."""
    kind, bi, bj, driven, sp_b, tr_b, tilt_b = top
    n = int(max(bi.max(), bj.max(), sp_b.max(), tr_b.max(), tilt_b.max())) + 1
    lay = Layout(int(kind.shape[0]), n, int(sp_b.shape[0]), int(tr_b.shape[0]))
    st_args = (top, sym, friction)
    stamp = hashlib.sha256((inspect.getsource(mb) + inspect.getsource(sys.modules[__name__]))
                           .encode()).hexdigest()[:16]
    head = f'''"""Generated by ntv_sim.model.batch_code for one topology; do not edit."""
import numpy as np
from numba import njit

from ntv_sim.model.multibody import (FRICTION_V_EPS, PROJECTION_TOL_M, TRIG_LIMIT_RAD,
                                     ConstraintRows, _project_step, _sincos, _workspace)

# multibody and batch_code {stamp}
B = {width}
N3 = {lay.n3}
NR = {lay.nr}
NT = {lay.nt}
TS = {lay.t_slots}
ROWS = {lay.rows}
MINV = {lay.minv}
NO = {lay.n3 + lay.nr + 2 * lay.nt + 1}          # q'', lambda, fn, fl, failed
NX = {2 * lay.n3 + 3}          # q, q', max|Phi|, more iterations, failed
'''
    return '\n\n'.join([head, _accel_source(lay, st_args, width),
                        _project_source(lay, st_args, width)]) + _REST


def layout(top: tuple[np.ndarray, ...]) -> Layout:
    kind, bi, bj, driven, sp_b, tr_b, tilt_b = top
    n = int(max(bi.max(), bj.max(), sp_b.max(), tr_b.max(), tilt_b.max())) + 1
    return Layout(int(kind.shape[0]), n, int(sp_b.shape[0]), int(tr_b.shape[0]))


def kernel(top: tuple[np.ndarray, ...], sym: mb._Pattern, friction: tuple[bool, ...],
           width: int) -> ModuleType:
    """The generated module (written and imported once per process, compiled once per
    machine) for the topology ``top``, the springs with friction and the block width."""
    key = (b''.join(np.ascontiguousarray(a, np.int64).tobytes() + bytes(str(a.shape), 'ascii')
                    for a in top), width, friction)
    if key in _LOADED:
        return _LOADED[key]
    _LOADED[key] = schur_code.load_generated('ntv_batch', source(top, sym, friction, width))
    return _LOADED[key]


def _topology(call: Sequence[Any]) -> tuple[np.ndarray, ...]:
    """The arrays of :class:`.batch.Topology` of one :func:`.multibody.integrate` call."""
    rows, forces = call[7], call[8]
    return (rows.kind, rows.body_i, rows.body_j, rows.driven, forces.springs.bodies,
            forces.tires.body, forces.tilt_bodies)


def block_kernel(calls: Sequence[Sequence[Any]], width: int) -> ModuleType:
    """The generated module for the calls of one block (their topology, the springs with
    friction in any of them) at block width ``width``."""
    forces = calls[0][8]
    friction = tuple(bool(any(c[8].springs.friction[e] != 0.0 for c in calls))
                     for e in range(forces.springs.bodies.shape[0]))
    return kernel(_topology(calls[0]), mb._symbolic(calls[0][7]), friction, width)


def _param_column(call: Sequence[Any]) -> Array:
    """One variant's numbers in the order of :class:`Layout`'s P slots."""
    rows, forces, q_extra = call[7], call[8], call[6]
    sp, tr = forces.springs, forces.tires
    return np.concatenate([
        np.column_stack([rows.point_i, rows.point_j, rows.value]).ravel(), rows.minv,
        forces.mass, [forces.gravity],
        np.column_stack([sp.point_i, sp.point_j, sp.length, sp.stiffness, sp.damping]).ravel(),
        sp.friction,
        np.column_stack([tr.point, tr.section_height, tr.stiffness, tr.damping]).ravel(),
        forces.tilt_stop, q_extra]).astype(np.float64)


@njit(cache=True, error_model='numpy', nogil=True)
def _fill_tables(tables, lo, v, width, out):
    """Variant v's input tables from grid row ``lo`` into out (rows, TS, width) (Layout's T
    slots: theta_d and its two rates, road y and y' per tire, lateral force, torque)."""
    theta, road_y, road_yd, lateral, torque = tables
    nt = road_y.shape[1]
    for r in range(out.shape[0]):
        for c in range(3):
            out[r, c, v] = theta[lo + r, c]
        for w in range(nt):
            out[r, 3 + w, v] = road_y[lo + r, w]
            out[r, 3 + nt + w, v] = road_yd[lo + r, w]
        out[r, 3 + 2 * nt, v] = lateral[lo + r]
        out[r, 4 + 2 * nt, v] = torque[lo + r]


def integrate_block(calls: Sequence[Sequence[Any]], width: int,
                    window_steps: int) -> list[mb.Trajectory | None]:
    """:func:`.multibody.integrate` of the calls (at most ``width``, of one
    :func:`.batch.batch_key`) through the generated kernel, the block filled up with copies
    of its last call. The inputs go in windows of about ``window_steps`` (a multiple of the
    sampling, so the samples fall where the scalar kernel's do; a window's first sample is
    the previous window's last, written again with the same numbers). Each trajectory's
    samples are views of the block's arrays (variant first)."""
    n_real = len(calls)
    calls = list(calls) + [calls[-1]] * (width - n_real)
    _, _, h, n_steps, every, _, _, rows, forces = calls[0]
    top = _topology(calls[0])
    sym = mb._symbolic(rows)
    mod = block_kernel(calls, width)
    lay = layout(top)
    p = np.ascontiguousarray(np.stack([_param_column(c) for c in calls], -1)).ravel()
    x = np.ascontiguousarray(np.stack([np.concatenate([c[0], c[1]]) for c in calls], -1),
                             np.float64).ravel()
    top4 = top[:4]
    window = max(1, window_steps // every) * every
    ns = n_steps // every + 1
    n3, nr, nt = lay.n3, lay.nr, lay.nt
    oq, oqd, oqdd = (np.empty((width, ns, n3)) for _ in range(3))
    olam = np.empty((width, ns, nr))
    ofn, ofl = np.empty((width, ns, nt)), np.empty((width, ns, nt))
    worst = np.zeros(width)
    bad = np.zeros(width, bool)
    tab = np.empty((2 * window + 1, lay.t_slots, width))
    k = 0
    while True:
        m = min(window, n_steps - k)
        t = tab[:2 * m + 1]
        for v, c in enumerate(calls):
            _fill_tables(c[5], 2 * k, v, width, t)
        x, viol, failed = mod.integrate(x, h, m, every, t.ravel(), p, top4, sym, k // every,
                                        oq, oqd, oqdd, olam, ofn, ofl)
        np.maximum(worst, viol, out=worst)
        bad |= failed != 0.0
        k += m
        if k >= n_steps:
            break
    fx = x.reshape(2 * n3, width)
    out: list[mb.Trajectory | None] = []
    for v in range(n_real):
        if bad[v]:
            out.append(None)
            continue
        out.append(mb.Trajectory(fx[:n3, v].copy(), fx[n3:, v].copy(), oq[v], oqd[v], oqdd[v],
                                 olam[v], ofn[v], ofl[v], float(worst[v])))
    return out
