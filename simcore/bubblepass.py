"""The explicit and block-trapezoid steps of the 2-D mean-field protocols in one pass, eight bubbles per vector.

:mod:`simcore.pairpass` evaluates each pair of the half Verlet list once, in
the lanes of a vector, transposes the eight terms into a row per pair, and
sums the rows per bubble in a second pass (the pull).  Timed alone, the
transpose and the row stores cost as much as the pair arithmetic, and the
pull and the step's transpose back come on top.  This module does the
opposite trade: **each pair is evaluated from both sides**, with the lanes of
a vector holding eight consecutive bubbles ``i = 8g .. 8g+7`` (a *group*) and
a loop over their neighbours, so that

- the sums come out quantity-major, one vector per quantity with a lane per
  bubble, which is what the step needs: no transpose, no row buffer, no pull;
- the displacement, the move into the second position buffer and the
  Verlet rebuild test follow in registers (:class:`pairpass.MoveLanes`, the
  arithmetic of :func:`pairpass.step_move`), so the step is one pass over
  the list and the bubbles.

The cost is twice the pair arithmetic, plus the padding of the groups (a
group loops as many times as its bubble with the most neighbours; about
1.3x the real pairs for the paper's w = 0.75 packings).

Tables (:func:`neighbour_groups`, once per list rebuild): bubble ``i``
(group ``g = i // 8``, lane ``l = i % 8``) has its ``k``-th neighbour in slot
``(off[g] + k) * 8 + l`` of ``nbr`` with the contact distance ``S`` and its
inverse ``iS``; its neighbours are those of the half list where it is the
second partner, in list order, then those where it is the first, in list
order; a slot past its last neighbour holds the bubble itself with
``S = iS = 0``, which is never in contact and adds exact zeros.

Every term is that of :func:`pairpass.row_terms` for the pair taken as
``(i, j)``: the separation ``r_i - r_j`` is exactly minus that of
``(j, i)``, so bubble ``j`` gets exactly the opposite force (Newton's third
law to the bit).  Each bubble's sum runs over its slots in order, so the
result does not depend on the vector width, and the scalar twin
:func:`bubble_sums_reference` does the same operations in the same order
(tested bit for bit).  The energy and the deep-overlap count take each pair
once, from the side of its first partner (``j > i``); the energy is summed per
lane (lane ``l`` holds the bubbles ``i = l mod 8``, in order) and then over the lanes.

The sums differ from :mod:`simcore.pairpass`'s only in the order of each
bubble's additions (one chain here, two there), i.e. by round-off.
"""
from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba.core import cgutils, types
from numba.extending import intrinsic

from .config import jit
from .lanes import D, I32, I64, V8, broadcast, deinterleave, gather, require, splat, transpose8, vptr
from .pairpass import (DEEP, STEP_BLOCK, STEP_EULER, MoveLanes, _step_move_scalar, lane_count, lane_total,
                       row_terms, step_move_reference)

#: the third kind of :func:`_group_pass8`: sums only, stored for every bubble
SUMS_ONLY = -1


@jit
def neighbour_groups(pi, pj, radius, n):
    """The per-rebuild tables ``off, nbr, S, iS`` of the pass (module docstring) from the half list ``pi < pj``.

    ``off`` has ``ng + 2`` entries for ``ng = ceil(n / 8)`` groups: the slot offsets, then ``n`` itself, which
    every call checks against the positions it is given.
    """
    m = pi.size
    deg = np.zeros(n, np.int64)
    for q in range(m):
        deg[pi[q]] += 1
        deg[pj[q]] += 1
    ng = (n + 7) // 8
    off = np.zeros(ng + 2, np.int64)
    for g in range(ng):
        c = 0
        for i in range(8 * g, min(8 * g + 8, n)):
            c = max(c, deg[i])
        off[g + 1] = off[g] + c
    off[ng + 1] = n  # what the tables were built for (checked at each call)
    slots = off[ng] * 8
    nbr = np.empty(slots, np.int64)
    S = np.zeros(slots)
    iS = np.zeros(slots)
    for g in range(ng):
        for k in range(off[g], off[g + 1]):
            for lane in range(8):
                i = 8 * g + lane
                nbr[k * 8 + lane] = i if i < n else 0
    fill = np.zeros(n, np.int64)
    for side in range(2):  # first the pairs where the bubble is second, then those where it is first
        for q in range(m):
            i = pj[q] if side == 0 else pi[q]
            j = pi[q] if side == 0 else pj[q]
            at = (off[i // 8] + fill[i]) * 8 + i % 8
            fill[i] += 1
            s = radius[pi[q]] + radius[pj[q]]
            nbr[at] = j
            S[at] = s
            iS[at] = 1.0 / s
    return off, nbr, S, iS


class _GroupCode:
    """IR of one group's sums (set up once per call: broadcasts, accumulators)."""

    def __init__(self, builder, posa, nbra, sa, isa, offa, L, hr):
        self.builder = builder
        self.posa, self.nbra, self.sa, self.isa, self.offa = posa, nbra, sa, isa, offa
        self.vL = broadcast(builder, L)
        self.vhalf = builder.fmul(splat(0.5), self.vL)
        self.vmhalf = builder.fsub(splat(0.0), self.vhalf)
        self.vhr = broadcast(builder, hr)
        self.base = builder.ptrtoint(posa.data, I64)
        self.sqrt = cgutils.get_or_insert_function(builder.module, ir.FunctionType(V8, [V8]), "llvm.sqrt.v8f64")
        self.vi64 = ir.VectorType(I64, 8)
        self.deep = cgutils.alloca_once_value(builder, ir.Constant(self.vi64, [0] * 8))
        self.elanes = cgutils.alloca_once_value(builder, ir.Constant(V8, [0.0] * 8))
        self.sums = [cgutils.alloca_once(builder, V8) for _ in range(8)]

    def sums_of(self, g, full=True):
        """The eight sums of group ``g`` (quantity-major, a lane per bubble) and the group's x and y lanes.

        ``full=False`` (the explicit step): only the force and the energy; the other sums are zeros.
        """
        builder, vi64 = self.builder, self.vi64
        vL, vhalf, vmhalf, vhr = self.vL, self.vhalf, self.vmhalf, self.vhr
        xi, yi = deinterleave(builder, self.posa.data, g)
        ii = builder.add(broadcast_i64(builder, builder.mul(g, ir.Constant(I64, 8))),
                         ir.Constant(vi64, list(range(8))))
        for a in self.sums:
            builder.store(ir.Constant(V8, [0.0] * 8), a)
        lo = builder.load(builder.gep(self.offa.data, [g]))
        hi = builder.load(builder.gep(self.offa.data, [builder.add(g, ir.Constant(I64, 1))]))
        with cgutils.for_range(builder, builder.sub(hi, lo)) as loop:
            k = builder.add(lo, loop.index)
            vj = builder.load(builder.bitcast(builder.gep(self.nbra.data, [builder.mul(k, ir.Constant(I64, 8))]),
                                              vi64.as_pointer()), align=8)
            s = builder.load(vptr(builder, self.sa.data, k), align=8)
            invs = builder.load(vptr(builder, self.isa.data, k), align=8)
            dx = builder.fsub(xi, gather(builder, self.base, vj, 0))
            dy = builder.fsub(yi, gather(builder, self.base, vj, 8))
            # minimum image along x, as cells.min_image
            dx = builder.select(builder.fcmp_ordered(">", dx, vhalf), builder.fsub(dx, vL),
                                builder.select(builder.fcmp_ordered("<", dx, vmhalf), builder.fadd(dx, vL), dx))
            r2 = builder.fadd(builder.fmul(dx, dx), builder.fmul(dy, dy))
            # "not r2 >= S^2": a NaN separation counts as a contact, so NaN reaches the energy
            on = builder.fcmp_unordered("<", r2, builder.fmul(s, s))
            upper = builder.icmp_signed(">", vj, ii)  # the pair's own side: energy and count once per pair
            deep = builder.fcmp_ordered("<", r2, builder.fmul(builder.fmul(splat(DEEP), s), s))
            builder.store(builder.add(builder.load(self.deep), builder.zext(builder.and_(deep, upper), vi64)),
                          self.deep)
            r2s = builder.select(on, r2, splat(1.0))
            ir_ = builder.fdiv(splat(1.0), builder.call(self.sqrt, [r2s]))
            gg = builder.select(on, builder.fsub(ir_, invs), splat(0.0))
            xi_ = builder.fsub(s, builder.fmul(r2s, ir_))
            e = builder.select(on, builder.fmul(builder.fmul(splat(0.5), xi_), builder.fmul(xi_, invs)), splat(0.0))
            e = builder.select(upper, e, splat(0.0))
            builder.store(builder.fadd(builder.load(self.elanes), e), self.elanes)
            q = [builder.fmul(gg, dx), builder.fmul(gg, dy)] + [None] * 5 + [e]
            if full:
                c = builder.select(on, builder.fmul(builder.fmul(ir_, ir_), ir_), splat(0.0))
                kxx = builder.fsub(gg, builder.fmul(builder.fmul(c, dx), dx))
                kxy = builder.fmul(builder.fmul(builder.fsub(splat(0.0), c), dx), dy)
                kyy = builder.fsub(gg, builder.fmul(builder.fmul(c, dy), dy))
                a = builder.fmul(vhr, dy)
                q[2:7] = [kxx, kxy, kyy, builder.fmul(kxx, a), builder.fmul(kxy, a)]
            for acc, term in zip(self.sums, q):
                if term is not None:
                    builder.store(builder.fadd(builder.load(acc), term), acc)
        return [builder.load(a) for a in self.sums], xi, yi

    def store_sums(self, acca, g, c):
        """Rows ``8g .. 8g+7`` of the (n, 8) sums: the transpose of ``c``."""
        builder = self.builder
        row0 = builder.mul(g, ir.Constant(I64, 8))
        for k, row in enumerate(transpose8(builder, c)):
            builder.store(row, vptr(builder, acca.data, builder.add(row0, ir.Constant(I64, k))), align=8)


def broadcast_i64(builder, x):
    v = builder.insert_element(ir.Constant(ir.VectorType(I64, 8), ir.Undefined), x, ir.Constant(I32, 0))
    return builder.shuffle_vector(v, v, ir.Constant(ir.VectorType(I32, 8), [0] * 8))


def _group_codegen(kind):
    def codegen(context, builder, sig, args):
        arrs = [context.make_array(ty)(context, builder, v) if isinstance(ty, types.Array) else None
                for ty, v in zip(sig.args, args)]
        posa, nbra, sa, isa, offa, _, _, acca, ela, refa, outa, _, _, _, _, _, _, _, cnta = arrs
        ngv, gmove = args[11], args[12]
        code = _GroupCode(builder, posa, nbra, sa, isa, offa, args[5], args[6])
        vi64 = ir.VectorType(I64, 8)
        bad = cgutils.alloca_once_value(builder, ir.Constant(vi64, [0] * 8))
        far = cgutils.alloca_once_value(builder, ir.Constant(vi64, [0] * 8))
        mv = MoveLanes(builder, kind, *args[13:18]) if kind != SUMS_ONLY else None
        with cgutils.for_range(builder, ngv) as loop:
            g = loop.index
            c, x, y = code.sums_of(g, kind != STEP_EULER)
            if mv is None:
                code.store_sums(acca, g, c)
            else:
                with builder.if_else(builder.icmp_signed("<", g, gmove)) as (move, keep):
                    with move:  # a group of bulk bubbles: the step, from the sums in registers
                        d0, d1 = mv.displace(x, y, c=c)
                        builder.store(builder.add(builder.load(bad), builder.zext(mv.bad(d0, d1), vi64)), bad)
                        x1 = builder.fadd(x, d0)
                        y1 = builder.fadd(y, d1)
                        mv.store(outa, g, x1, y1)
                        rx, ry = deinterleave(builder, refa.data, g)
                        builder.store(builder.add(builder.load(far), builder.zext(mv.far(x1, y1, rx, ry), vi64)),
                                      far)
                    with keep:  # walls, and the bulk bubbles of a group that holds walls: sums for later
                        code.store_sums(acca, g, c)
        builder.store(builder.load(code.elanes), builder.bitcast(ela.data, V8.as_pointer()), align=8)
        for slot, val in enumerate((builder.load(code.deep), builder.load(bad), builder.load(far))):
            builder.store(lane_count(builder, val), builder.gep(cnta.data, [ir.Constant(I64, slot)]))
        return context.get_dummy_value()

    return codegen


def _group_intrinsic(kind):
    def typer(typingctx, pos, nbr, S, iS, off, L, hr, acc, elanes, ref, out, ngv, gmove, h, rate, halfH, dgamma,
              thr2, counts):
        for a, nd, dt, name in ((pos, 2, types.float64, "pos"), (nbr, 1, types.int64, "nbr"),
                                (S, 1, types.float64, "S"), (iS, 1, types.float64, "iS"),
                                (off, 1, types.int64, "off"), (acc, 2, types.float64, "acc"),
                                (elanes, 1, types.float64, "elanes"), (ref, 2, types.float64, "ref"),
                                (out, 2, types.float64, "out"), (counts, 1, types.int64, "counts")):
            require(a, nd, dt, name)
        sig = types.void(pos, nbr, S, iS, off, L, hr, acc, elanes, ref, out, ngv, gmove, h, rate, halfH, dgamma,
                         thr2, counts)
        return sig, _group_codegen(kind)

    typer.__name__ = f"_group_pass8_{kind}"
    return intrinsic(typer)


_group_sums8 = _group_intrinsic(SUMS_ONLY)
_group_euler8 = _group_intrinsic(STEP_EULER)
_group_block8 = _group_intrinsic(STEP_BLOCK)


@jit
def _check(pos, off, nbr, S, iS, acc):
    n = pos.shape[0]
    ng = (n + 7) // 8
    if pos.shape[1] != 2 or off.size != ng + 2 or off[ng + 1] != n or nbr.size != off[ng] * 8 \
            or S.size != nbr.size or iS.size != nbr.size or acc.shape[0] != n or acc.shape[1] != 8:
        raise ValueError("bubblepass: use the tables of neighbour_groups for these (n, 2) positions and (n, 8) sums")


@jit
def _sums_scalar(pos, off, nbr, S, iS, L, hr, lo, hi, acc, elanes, full):
    """Bubbles ``lo .. hi-1`` in scalar, lane by lane: the operations of one lane of the vector pass.

    ``full=False``: the sums of the explicit step, the force and the energy only (zeros in columns 2-6).
    """
    row = np.empty(8)
    v = np.empty(8)
    deep = 0
    for i in range(lo, hi):
        g = i // 8
        lane = i % 8
        v[:] = 0.0
        for k in range(off[g], off[g + 1]):
            at = k * 8 + lane
            j = nbr[at]
            d = row_terms(pos, i, j, S[at], iS[at], L, hr, row)
            upper = j > i
            if not upper:
                row[7] = 0.0
            elif d:
                deep += 1
            for a in range(8):
                if full or a < 2 or a == 7:
                    v[a] += row[a]
            elanes[lane] += row[7]
        for a in range(8):
            acc[i, a] = v[a]
    return deep


@jit
def bubble_sums(pos, off, nbr, S, iS, L, hr, acc, eout):
    """The sums ``acc[i] = (F, dF_i/dr_i, c_i, e_i)`` of every bubble (rows as :func:`pairpass.pull_rows`' but
    ``e_i`` the energy of the pairs where ``i`` is first), ``eout[0]`` the energy; returns the deep-overlap count.

    Full groups in vector lanes, the last partial group by the scalar twin's code.
    """
    _check(pos, off, nbr, S, iS, acc)
    n = pos.shape[0]
    ngv = n // 8
    elanes = np.zeros(8)
    counts = np.zeros(3, np.int64)
    _group_sums8(pos, nbr, S, iS, off, np.float64(L), np.float64(hr), acc, elanes, pos, pos, ngv, np.int64(0),
                 0.0, 0.0, 0.0, 0.0, 0.0, counts)
    deep = counts[0] + _sums_scalar(pos, off, nbr, S, iS, L, hr, 8 * ngv, n, acc, elanes, True)
    eout[0] = lane_total(elanes)
    return deep


@jit
def bubble_sums_reference(pos, off, nbr, S, iS, L, hr, acc, eout, full=True):
    """Scalar twin of :func:`bubble_sums`, every bubble (the tests' bitwise reference); ``full=False``: only
    the force and the energy, as the explicit step computes them."""
    _check(pos, off, nbr, S, iS, acc)
    elanes = np.zeros(8)
    deep = _sums_scalar(pos, off, nbr, S, iS, L, hr, 0, pos.shape[0], acc, elanes, full)
    eout[0] = lane_total(elanes)
    return deep


@jit
def bubble_step(kind, pos, off, nbr, S, iS, L, hr, acc, eout, ref, out, nb, nw, h, rate, H, wall_dx, dgamma, thr2,
                elanes, counts):
    """One explicit (``pairpass.STEP_EULER``) or block-trapezoid (``STEP_BLOCK``) step in one pass.

    The sums of :func:`bubble_sums` and then :func:`pairpass.step_move` on
    them: new positions in ``out`` (``pos`` is left as it is), the energy in
    ``eout[0]``; returns ``(deep, bad, far)``, the deep-overlap count, the
    non-finite displacements and the bubbles past the rebuild threshold.
    The groups of bulk bubbles are moved from their sums in registers, and
    only the sums of the rest (walls, and the bulk bubbles of a group that
    holds walls) are stored, in ``acc`` (the walls' give the wall stress and
    pressure); the bulk rows of ``acc`` below ``8 (nb // 8)`` are not written,
    and the explicit step leaves columns 2-6 (the block and ``c``, which it
    does not use) at zero.
    ``elanes`` (8,) float64 and ``counts`` (3,) int64 are work arrays.  The
    same bits as :func:`bubble_step_reference`.
    """
    _check(pos, off, nbr, S, iS, acc)
    n = pos.shape[0]
    if kind != STEP_EULER and kind != STEP_BLOCK:
        raise ValueError("bubble_step: kind must be STEP_EULER or STEP_BLOCK")
    if ref.shape[0] != n or ref.shape[1] != 2 or out.shape[0] != n or out.shape[1] != 2 or nb < 0 \
            or nb + 2 * nw != n or elanes.size != 8 or counts.size < 3:
        raise ValueError("bubble_step: (n, 2) ref and out, nb + 2 nw = n, (8,) elanes and (3,) counts")
    ngv = n // 8
    gmove = nb // 8
    h, rate, dgamma, thr2 = np.float64(h), np.float64(rate), np.float64(dgamma), np.float64(thr2)
    elanes[:] = 0.0
    if kind == STEP_EULER:
        _group_euler8(pos, nbr, S, iS, off, np.float64(L), np.float64(hr), acc, elanes, ref, out, ngv, gmove, h, rate,
                      0.5 * H, dgamma, thr2, counts)
    else:
        _group_block8(pos, nbr, S, iS, off, np.float64(L), np.float64(hr), acc, elanes, ref, out, ngv, gmove, h, rate,
                      0.5 * H, dgamma, thr2, counts)
    deep = counts[0] + _sums_scalar(pos, off, nbr, S, iS, L, hr, 8 * ngv, n, acc, elanes, kind != STEP_EULER)
    eout[0] = lane_total(elanes)
    bad, far = _step_move_scalar(kind, acc, acc, pos, ref, out, 8 * gmove, nb, nw, h, rate, H, wall_dx, dgamma, thr2)
    return deep, counts[1] + bad, counts[2] + far


@jit
def bubble_step_reference(kind, pos, off, nbr, S, iS, L, hr, acc, eout, ref, out, nb, nw, h, rate, H, wall_dx,
                          dgamma, thr2):
    """Scalar twin of :func:`bubble_step`: :func:`bubble_sums_reference`, then :func:`pairpass.step_move_reference`."""
    deep = bubble_sums_reference(pos, off, nbr, S, iS, L, hr, acc, eout, kind != STEP_EULER)
    bad, far = step_move_reference(kind, acc, acc, pos, ref, out, nb, nw, h, rate, H, wall_dx, dgamma, thr2)
    return deep, bad, far
