"""The hot loop of the 2-D mean-field protocols: pair terms in SIMD lanes, then a pull reduction.

One force evaluation of the harmonic (alpha = 2) bubble model in 2-D gives, per
bubble, eight numbers: the force ``F_i``, the symmetric diagonal block
``dF_i/dr_i`` (``bxx, bxy, byy``), the co-moving term ``c_i = sum_j K_ij (a_i - a_j)``
of the block trapezoid (``a = hr (y - H/2) x_hat``, ``hr = h * rate``) and the
bubble's share of the energy.  :func:`simcore.steppers.meanfield.mf_pass_2d` does it in one
scalar sweep over the half Verlet list, scattering 14 numbers per pair into
both partners; that scatter, not the arithmetic, is what it spends its time on.
This module splits the pass in two, each in the form the CPU does best:

1. **pair terms** (:func:`pair_rows`): eight pairs at a time in the lanes of a
   vector: gather both partners' positions, minimum image, the harmonic
   force and its derivative branch-free (a pair out of contact gives exact
   zeros), then an 8 x 8 in-register transpose so that each pair's eight
   terms form one row ``t[q] = (g dx, g dy, kxx, kxy, kyy, kxx a, kxy a, e)``
   in memory; the energy is summed on the way;
2. **pull** (:func:`pull_rows`): each bubble sums, in a vector register, the
   rows of the pairs in which it is the second partner (with the signs
   ``(-, -, +, +, +, -, -, 0)``: Newton's third law; the block and the energy
   are counted once) and, in a second register, those in which it is the
   first, and adds the two.  No stores but one row per bubble, so none of
   the store-to-load chains of the scatter.

The step then reads the sums in one more vector pass, :func:`step_move`:
the displacement (explicit Euler, or the co-moving block trapezoid of
:func:`block_solve`, or a Jacobi iterate plus the affine part), the move into
a second position buffer and the Verlet rebuild test, eight bubbles per
vector.  ``trapezoid-jacobi`` first stores the inverse blocks
(:func:`block_rows`) and runs its sweeps (:func:`jacobi_rows`, a block-Jacobi
sweep towards the full trapezoid system, in vector lanes too, from the pair
blocks kept in the rows; its cost against the scalar pass: docs/performance.md).  The rows are 64 bytes per pair and
per step, three times what the scalar pass moves; past several thousand
bubbles they no longer fit in L2, and the cost per bubble grows with N.
The vector steppers take the group kernels of :mod:`simcore.accel.bubblepass`
instead from ``accel.GROUP_MIN_BUBBLES`` bubbles on: they need no rows, and
have fused multiply-adds, fixed periodic images and float32-seeded reciprocal
square roots (benchmarks/results/step.csv); this module's pass runs the
smaller systems (and any too narrow for fixed images,
``bubblepass.fixed_images_valid``) and is the tests' second implementation.

Both are written as numba intrinsics in plain LLVM vector IR
(``<8 x double>``, ``llvm.sqrt``, ``llvm.masked.gather``, ``shufflevector``): no target-specific
instructions, so LLVM lowers them to AVX-512, AVX2, SSE or NEON as the host
allows.  Every lane does the same IEEE operations in the same order as the
scalar reference :func:`pair_rows_reference` / :func:`pull_rows_reference`
(no fused multiply-add, no reassociation), and the tests check that the two
agree bit for bit; a bubble's sum runs over its pairs in list order, so the
result does not depend on the vector width either.

The pull needs, per bubble, the range of pairs in which it comes first
(``rowptr``: the list is sorted by ``pi``) and the pairs in which it comes
second (``jptr``, ``jq``), built once per list rebuild by :func:`pull_structure`.
Row buffers are 64-byte aligned (:func:`aligned_rows`) so that a row is one
cache line.
"""
from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba.core import cgutils, types
from numba.extending import intrinsic

from ..cells import comoving_u2, min_image
from ..config import jit, jit_glue
from ..forces import MAX_RELATIVE_OVERLAP
from .lanes import (D, F8, I32, I64, V2, V4, V8, broadcast, deinterleave, fma, gather, interleave, require, segment_sum,
                    shuffle4, splat, transpose8, vfma, vptr)

#: ... i.e. ``r^2 < DEEP * S^2``
DEEP = (1.0 - MAX_RELATIVE_OVERLAP) ** 2

#: row layout of the per-pair and per-bubble terms
ROW_FX, ROW_FY, ROW_BXX, ROW_BXY, ROW_BYY, ROW_CX, ROW_CY, ROW_E = range(8)
#: sign with which a pair's row enters the sum of its second partner
PULL_SIGN = np.array([-1.0, -1.0, 1.0, 1.0, 1.0, -1.0, -1.0, 0.0])

class PairLanes:
    """IR of the harmonic (alpha = 2) pair terms of eight pairs, one per lane: the arithmetic of :func:`row_terms`.

    Set up once per intrinsic call (the broadcasts of ``L``, ``L/2`` and ``hr``,
    ``llvm.sqrt``); shared by this module's pair rows and by the group kernels
    of :mod:`simcore.accel.bubblepass`, so that the pair physics is written once.
    """

    def __init__(self, builder, L, hr):
        self.builder = builder
        self.vL = broadcast(builder, L)
        self.vhalf = builder.fmul(splat(0.5), self.vL)
        self.vmhalf = builder.fsub(splat(0.0), self.vhalf)
        self.vhr = broadcast(builder, hr)
        self.sqrt = cgutils.get_or_insert_function(builder.module, ir.FunctionType(V8, [V8]), "llvm.sqrt.v8f64")
        self.sqrt32 = cgutils.get_or_insert_function(builder.module, ir.FunctionType(F8, [F8]), "llvm.sqrt.v8f32")

    def terms(self, dx, dy, s, invs, full=True):
        """``(q, deep)`` for the separations ``dx`` (before the minimum image), ``dy``.

        ``q``: ``[g dx, g dy, kxx, kxy, kyy, kxx a, kxy a, e]`` (the row layout,
        ``a = hr dy``), with ``None`` for the five block terms when not
        ``full``; out of contact every term is an exact zero.  ``deep``
        (``<8 x i1>``): the pair overlaps by more than S/2.
        """
        builder, vL = self.builder, self.vL
        # minimum image along x, as cells.min_image
        dx = builder.select(builder.fcmp_ordered(">", dx, self.vhalf), builder.fsub(dx, vL),
                            builder.select(builder.fcmp_ordered("<", dx, self.vmhalf), builder.fadd(dx, vL), dx))
        r2 = builder.fadd(builder.fmul(dx, dx), builder.fmul(dy, dy))
        # "not r2 >= S^2": a NaN separation counts as a contact, so NaN reaches the energy
        on = builder.fcmp_unordered("<", r2, builder.fmul(s, s))
        deep = builder.fcmp_ordered("<", r2, builder.fmul(builder.fmul(splat(DEEP), s), s))
        r2s = builder.select(on, r2, splat(1.0))
        ir_ = builder.fdiv(splat(1.0), builder.call(self.sqrt, [r2s]))
        g = builder.select(on, builder.fsub(ir_, invs), splat(0.0))
        xi = builder.fsub(s, builder.fmul(r2s, ir_))
        e = builder.select(on, builder.fmul(builder.fmul(splat(0.5), xi), builder.fmul(xi, invs)), splat(0.0))
        q = [builder.fmul(g, dx), builder.fmul(g, dy)] + [None] * 5 + [e]
        if full:
            c = builder.select(on, builder.fmul(builder.fmul(ir_, ir_), ir_), splat(0.0))
            kxx = builder.fsub(g, builder.fmul(builder.fmul(c, dx), dx))
            kxy = builder.fmul(builder.fmul(builder.fsub(splat(0.0), c), dx), dy)
            kyy = builder.fsub(g, builder.fmul(builder.fmul(c, dy), dy))
            a = builder.fmul(self.vhr, dy)
            q[2:7] = [kxx, kxy, kyy, builder.fmul(kxx, a), builder.fmul(kxy, a)]
        return q, deep


    def rsqrt(self, x):
        """``1 / sqrt(x)`` to about 2 ulp without the double-precision divider: a float32 seed (IEEE square root
        and division, correctly rounded, so the same bits everywhere: relative error under 2e-7) and two Newton
        steps ``y <- y (3/2 - (x/2) y^2)`` in float64 (errors 4e-14, then round-off).  It keeps the
        double-precision divider, which otherwise bounds the group kernels, out of the loop.  For ``1e-37 < x < 1e38`` (float32's range; listed pairs have ``x`` of order
        one in the model's units); 0 gives NaN, which only the out-of-contact lanes (``x = 0`` is a padding
        slot) meet, and they are selected away.  Scalar twin: :func:`rsqrt_reference`."""
        builder = self.builder
        y = builder.fpext(builder.fdiv(ir.Constant(F8, [1.0] * 8), builder.call(self.sqrt32, [builder.fptrunc(x, F8)])),
                          V8)
        hx = builder.fmul(splat(0.5), x)
        for _ in range(2):
            y = builder.fmul(y, vfma(builder, builder.fsub(splat(-0.0), builder.fmul(hx, y)), y, splat(1.5)))
        return y

    def group_terms(self, dx, dy, s, invs, upper, full=True):
        """The pair terms of the group kernels (:mod:`simcore.accel.bubblepass`): ``(q, deep)`` much as :meth:`terms`,
        for separations ``dx`` already at their periodic image, with every product that a sum takes fused
        into it.

        Entries of ``q`` are a vector to add to the sum, or a pair ``(a, b)`` to add as ``fma(a, b, sum)``
        (:func:`group_terms_reference` spells out the operations).  ``q[7]`` is **twice** the pair's energy,
        and only where ``upper`` (``<8 x i1>``, the pair's first partner) holds: the passes halve the sums,
        exactly.  ``deep`` is tested on both sides of each pair, so the passes halve that count too.  The group
        kernels evaluate each pair twice, so their cost is this arithmetic (docs/performance.md).  Out of contact every term is an exact zero (the selects take the
        place of :meth:`terms`' guarded ``r2``: nothing computed from an ``r2`` out of contact is kept).
        """
        builder = self.builder
        r2 = vfma(builder, dx, dx, builder.fmul(dy, dy))
        s2 = builder.fmul(s, s)
        on = builder.fcmp_unordered("<", r2, s2)  # NaN counts as a contact, so NaN reaches the energy
        deep = builder.fcmp_ordered("<", r2, builder.fmul(s2, splat(DEEP)))
        ir_ = self.rsqrt(r2)
        g = builder.select(on, builder.fsub(ir_, invs), splat(0.0))
        xi = vfma(builder, builder.fsub(splat(-0.0), r2), ir_, s)
        e2 = builder.select(builder.and_(on, upper), builder.fmul(xi, builder.fmul(xi, invs)), splat(0.0))
        q = [(g, dx), (g, dy)] + [None] * 5 + [e2]
        if full:
            # with c = 1/r^3: kxx = g - c dx dx, kxy = -c dx dy, kyy = g - c dy dy; the negations written on
            # the products (exact), where LLVM folds them into the multiply-adds and adds that take them
            c = builder.select(on, builder.fmul(builder.fmul(ir_, ir_), ir_), splat(0.0))
            cdx = builder.fmul(c, dx)
            cdy = builder.fmul(c, dy)
            kxx = vfma(builder, builder.fsub(splat(-0.0), cdx), dx, g)
            kxy = builder.fsub(splat(-0.0), builder.fmul(cdx, dy))
            kyy = vfma(builder, builder.fsub(splat(-0.0), cdy), dy, g)
            a = builder.fmul(self.vhr, dy)
            q[2:7] = [kxx, kxy, kyy, (kxx, a), (kxy, a)]
        return q, deep


class _RowsCode:
    """IR of the pair rows, one block of eight pairs at a time (the body of :func:`_pair_rows8`).

    Set up once per call (broadcast constants, the energy and deep-overlap
    accumulators); :meth:`block` emits the rows of block ``b``; :meth:`finish`
    stores the energy in ``eout[0]`` and returns the deep-overlap count.
    """

    def __init__(self, builder, posa, pia, pja, sa, isa, ta, ea, L, hr):
        self.builder = builder
        self.pia, self.pja, self.sa, self.isa, self.ta = pia, pja, sa, isa, ta
        self.lanes = PairLanes(builder, L, hr)
        self.base = builder.ptrtoint(posa.data, I64)
        self.vi64 = ir.VectorType(I64, 8)
        self.bad = cgutils.alloca_once_value(builder, ir.Constant(self.vi64, [0] * 8))
        self.eout = ea.data
        self.esum = cgutils.alloca_once_value(builder, ir.Constant(V8, [0.0] * 8))
        self.nblk = builder.udiv(builder.extract_value(sa.shape, 0), ir.Constant(I64, 8))

    def block(self, b):
        builder, vi64, base = self.builder, self.vi64, self.base
        vi = builder.load(builder.bitcast(builder.gep(self.pia.data, [builder.mul(b, ir.Constant(I64, 8))]),
                                          vi64.as_pointer()), align=8)
        vj = builder.load(builder.bitcast(builder.gep(self.pja.data, [builder.mul(b, ir.Constant(I64, 8))]),
                                          vi64.as_pointer()), align=8)
        dx = builder.fsub(gather(builder, base, vi, 0), gather(builder, base, vj, 0))
        dy = builder.fsub(gather(builder, base, vi, 8), gather(builder, base, vj, 8))
        s = builder.load(vptr(builder, self.sa.data, b), align=8)
        invs = builder.load(vptr(builder, self.isa.data, b), align=8)
        q, deep = self.lanes.terms(dx, dy, s, invs)
        builder.store(builder.add(builder.load(self.bad), builder.zext(deep, vi64)), self.bad)
        builder.store(builder.fadd(builder.load(self.esum), q[ROW_E]), self.esum)
        # quantity-major lanes -> one row per pair
        row0 = builder.mul(b, ir.Constant(I64, 8))
        for k, row in enumerate(transpose8(builder, q)):
            builder.store(row, vptr(builder, self.ta.data, builder.add(row0, ir.Constant(I64, k))), align=8)

    def finish(self):
        builder = self.builder
        tot = ir.Constant(I64, 0)
        vb = builder.load(self.bad)
        for k in range(8):
            tot = builder.add(tot, builder.extract_element(vb, ir.Constant(I32, k)))
        # the energy: lane k holds the pairs q = k mod 8; summed over the lanes in order, as lane_total
        lanes = builder.load(self.esum)
        e = ir.Constant(D, 0.0)
        for k in range(8):
            e = builder.fadd(e, builder.extract_element(lanes, ir.Constant(I32, k)))
        builder.store(e, self.eout)
        return tot


def _pull_bubble(builder, ra, jpa, jqa, ta, aa, sg, i):
    """IR of one bubble's pull: the two segment sums of :func:`pull_rows` and the store of ``acc[i]``."""
    ip1 = builder.add(i, ir.Constant(I64, 1))

    def second(s):  # pairs with pj == i, through jq, with the signs
        q = builder.load(builder.gep(jqa.data, [s]))
        return builder.fmul(sg, builder.load(vptr(builder, ta.data, q), align=8))

    def first(s):  # pairs with pi == i: contiguous
        return builder.load(vptr(builder, ta.data, s), align=8)

    vj = segment_sum(builder, builder.load(builder.gep(jpa.data, [i])), builder.load(builder.gep(jpa.data, [ip1])),
                     V8, second, "pull.j")
    vi = segment_sum(builder, builder.load(builder.gep(ra.data, [i])), builder.load(builder.gep(ra.data, [ip1])),
                     V8, first, "pull.i")
    builder.store(builder.fadd(vj, vi), vptr(builder, aa.data, i), align=8)


def _require_rows(pos, pi, pj, S, iS, t, eout):
    require(pos, 2, types.float64, "pos")
    require(pi, 1, types.int64, "pi8")
    require(pj, 1, types.int64, "pj8")
    for a, name in ((S, "S"), (iS, "iS"), (eout, "eout")):
        require(a, 1, types.float64, name)
    require(t, 2, types.float64, "t")


def _require_pull(rowptr, jptr, jq, acc, sign):
    for a, name in ((rowptr, "rowptr"), (jptr, "jptr"), (jq, "jq")):
        require(a, 1, types.int64, name)
    require(acc, 2, types.float64, "acc")
    require(sign, 1, types.float64, "sign")


@intrinsic
def _pair_rows8(typingctx, pos, pi, pj, S, iS, L, hr, t, eout):
    """Vector body of :func:`pair_rows` (every block of 8 pairs)."""
    _require_rows(pos, pi, pj, S, iS, t, eout)
    sig = types.int64(pos, pi, pj, S, iS, L, hr, t, eout)

    def codegen(context, builder, sig, args):
        arrs = [context.make_array(ty)(context, builder, v) if isinstance(ty, types.Array) else None
                for ty, v in zip(sig.args, args)]
        posa, pia, pja, sa, isa, _, _, ta, ea = arrs
        code = _RowsCode(builder, posa, pia, pja, sa, isa, ta, ea, args[5], args[6])
        with cgutils.for_range(builder, code.nblk) as loop:
            code.block(loop.index)
        return code.finish()

    return sig, codegen


@intrinsic
def _pull_rows8(typingctx, rowptr, jptr, jq, t, acc, sign):
    """Vector body of :func:`pull_rows`."""
    _require_pull(rowptr, jptr, jq, acc, sign)
    require(t, 2, types.float64, "t")
    sig = types.void(rowptr, jptr, jq, t, acc, sign)

    def codegen(context, builder, sig, args):
        ra, jpa, jqa, ta, aa, sa = [context.make_array(ty)(context, builder, v) for ty, v in zip(sig.args, args)]
        n = builder.sub(builder.extract_value(ra.shape, 0), ir.Constant(I64, 1))
        sg = builder.load(builder.bitcast(sa.data, V8.as_pointer()), align=8)
        with cgutils.for_range(builder, n) as loop:
            _pull_bubble(builder, ra, jpa, jqa, ta, aa, sg, loop.index)
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def _jacobi_rows4(typingctx, rowptr, jptr, jq, pi, pj, t, acc, minv, du, out, nb, h):
    """Vector body of :func:`jacobi_rows`."""
    for a, name in ((rowptr, "rowptr"), (jptr, "jptr"), (jq, "jq"), (pi, "pi"), (pj, "pj")):
        require(a, 1, types.int64, name)
    for a, name in ((t, "t"), (acc, "acc"), (minv, "minv"), (du, "du"), (out, "out")):
        require(a, 2, types.float64, name)
    sig = types.void(rowptr, jptr, jq, pi, pj, t, acc, minv, du, out, nb, h)

    def codegen(context, builder, sig, args):
        ra, jpa, jqa, pia, pja, ta, aa, ma, da, oa = [
            context.make_array(ty)(context, builder, v) for ty, v in zip(sig.args[:10], args[:10])]
        nb, h = args[10], args[11]
        one = ir.Constant(I64, 1)
        hh = builder.fmul(ir.Constant(D, 0.5), h)

        def v4(ptr):
            return builder.bitcast(ptr, V4.as_pointer())

        def term(q, p):
            # [kxx, kxy, kyy, cx] -> [kxx, kxy, kxy, kyy];  du_p -> [d0, d1, d0, d1]
            k = builder.load(v4(builder.gep(ta.data, [builder.add(builder.mul(q, ir.Constant(I64, 8)),
                                                                  ir.Constant(I64, 2))])), align=8)
            k = shuffle4(builder, k, k, [0, 1, 1, 2])
            d = builder.load(builder.bitcast(builder.gep(da.data, [builder.mul(p, ir.Constant(I64, 2))]),
                                             V2.as_pointer()), align=8)
            d = builder.shuffle_vector(d, d, ir.Constant(ir.VectorType(I32, 4), [0, 1, 0, 1]))
            return builder.fmul(k, d)

        def second(s):  # pairs with pj == i: partner pi[q]
            q = builder.load(builder.gep(jqa.data, [s]))
            return term(q, builder.load(builder.gep(pia.data, [q])))

        def first(s):  # pairs with pi == i: partner pj[q]
            return term(s, builder.load(builder.gep(pja.data, [s])))

        def lane(v, k):
            return builder.extract_element(v, ir.Constant(I32, k))

        def ld(arr, idx):
            return builder.load(builder.gep(arr.data, [idx]))

        with cgutils.for_range(builder, nb) as loop:
            i = loop.index
            i1 = builder.add(i, one)
            vj = segment_sum(builder, ld(jpa, i), ld(jpa, i1), V4, second, "jac.j")
            vi = segment_sum(builder, ld(ra, i), ld(ra, i1), V4, first, "jac.i")
            v = builder.fadd(vj, vi)
            sx = builder.fadd(lane(v, 0), lane(v, 1))
            sy = builder.fadd(lane(v, 2), lane(v, 3))
            row = builder.mul(i, ir.Constant(I64, 8))
            b0 = builder.fsub(builder.fadd(builder.fmul(h, ld(aa, row)),
                                           builder.fmul(hh, ld(aa, builder.add(row, ir.Constant(I64, ROW_CX))))),
                              builder.fmul(hh, sx))
            b1 = builder.fsub(builder.fadd(builder.fmul(h, ld(aa, builder.add(row, one))),
                                           builder.fmul(hh, ld(aa, builder.add(row, ir.Constant(I64, ROW_CY))))),
                              builder.fmul(hh, sy))
            m4 = builder.mul(i, ir.Constant(I64, 4))
            mv = [ld(ma, builder.add(m4, ir.Constant(I64, k))) for k in range(4)]
            o2 = builder.mul(i, ir.Constant(I64, 2))
            builder.store(builder.fadd(builder.fmul(mv[0], b0), builder.fmul(mv[1], b1)), builder.gep(oa.data, [o2]))
            builder.store(builder.fadd(builder.fmul(mv[2], b0), builder.fmul(mv[3], b1)),
                          builder.gep(oa.data, [builder.add(o2, one)]))
        return context.get_dummy_value()

    return sig, codegen


@jit
def jacobi_rows(rowptr, jptr, jq, pi, pj, t, acc, minv, du, out, nb, h):
    """One block-Jacobi correction of the full trapezoid system from the rows (vector lanes).

    ``out_i = minv_i (h F_i + h/2 c_i - h/2 (O du)_i)`` for the bulk bubbles,
    with ``(O du)_i = sum_{j != i} K_ij du_j`` pulled per bubble from the pair
    blocks ``t[q, 2:5]`` (zero out of contact).  ``du`` and ``out`` have a row
    for every bubble, the walls' rows zero (walls do not move in ``du``).
    The four products ``[kxx du0, kxy du1, kxy du0, kyy du1]`` of each pair are
    summed as one vector (pairs in which i comes second, then first, in two
    registers), so ``(O du)_x = lane0 + lane1`` and ``(O du)_y = lane2 + lane3``.
    ``t`` must hold every pair's row.
    """
    n = rowptr.size - 1
    if t.shape[0] < jq.size or du.shape[0] != n or out.shape[0] != n or minv.shape[0] < nb or acc.shape[0] != n:
        raise ValueError("jacobi_rows: t must hold every pair's row, du and out a row per bubble, minv one per bulk bubble")
    _jacobi_rows4(rowptr, jptr, jq, pi, pj, t, acc, minv, du, out, nb, np.float64(h))


@jit
def jacobi_rows_reference(rowptr, jptr, jq, pi, pj, t, acc, minv, du, out, nb, h):
    """Scalar twin of :func:`jacobi_rows`."""
    hh = 0.5 * h
    vj = np.zeros(4)
    vi = np.zeros(4)
    for i in range(nb):
        vj[:] = 0.0
        vi[:] = 0.0
        for s in range(jptr[i], jptr[i + 1]):
            q = jq[s]
            p = pi[q]
            vj[0] += t[q, 2] * du[p, 0]
            vj[1] += t[q, 3] * du[p, 1]
            vj[2] += t[q, 3] * du[p, 0]
            vj[3] += t[q, 4] * du[p, 1]
        for q in range(rowptr[i], rowptr[i + 1]):
            p = pj[q]
            vi[0] += t[q, 2] * du[p, 0]
            vi[1] += t[q, 3] * du[p, 1]
            vi[2] += t[q, 3] * du[p, 0]
            vi[3] += t[q, 4] * du[p, 1]
        sx = (vj[0] + vi[0]) + (vj[1] + vi[1])
        sy = (vj[2] + vi[2]) + (vj[3] + vi[3])
        b0 = (h * acc[i, 0] + hh * acc[i, 5]) - hh * sx
        b1 = (h * acc[i, 1] + hh * acc[i, 6]) - hh * sy
        out[i, 0] = minv[i, 0] * b0 + minv[i, 1] * b1
        out[i, 1] = minv[i, 2] * b0 + minv[i, 3] * b1


# --- the step's last pass: displacement from the bubble sums, move, rebuild test (8 bubbles per vector)

#: displacement kinds of :func:`_move8`
STEP_EULER, STEP_BLOCK, STEP_AFFINE = 0, 1, 2


class MoveLanes:
    """IR of the step's arithmetic for eight bubbles, one per lane: displacement, finiteness, rebuild test.

    Shared by :func:`_move8` (bubbles ``8b..8b+7`` from their stored sums) and
    :mod:`simcore.accel.bubblepass` (sums still in registers); either way each lane
    does the operations of :func:`_step_move_scalar`.  ``h, rate, halfH,
    dgamma, thr2`` are scalars, broadcast once here.
    """

    def __init__(self, builder, kind, h, rate, halfH, dgamma, thr2):
        self.builder, self.kind = builder, kind
        self.h, self.rate, self.halfH, self.dgamma, self.thr2 = [broadcast(builder, x)
                                                                 for x in (h, rate, halfH, dgamma, thr2)]
        self.hh = builder.fmul(splat(0.5), self.h)
        self.mhh = builder.fmul(splat(-1.0), self.hh)
        self.hr = builder.fmul(self.h, self.rate)
        self.fabs = cgutils.get_or_insert_function(builder.module, ir.FunctionType(V8, [V8]), "llvm.fabs.v8f64")

    def displace(self, x, y, c=None, du=None):
        """``(d0, d1)`` from the sums ``c`` (quantity-major: ``c[ROW_FX]`` holds the lanes' F_x) or the
        iterate ``du``."""
        builder, kind, h, rate, hr, halfH = self.builder, self.kind, self.h, self.rate, self.hr, self.halfH
        if kind == STEP_AFFINE:
            u0, u1 = du
            return builder.fadd(u0, builder.fmul(hr, builder.fsub(y, halfH))), u1
        if kind == STEP_EULER:
            return (builder.fmul(h, builder.fadd(c[ROW_FX], builder.fmul(rate, builder.fsub(y, halfH)))),
                    builder.fmul(h, c[ROW_FY]))
        u0, u1 = self.solve(c)[6:]
        return builder.fadd(u0, builder.fmul(hr, builder.fsub(y, halfH))), u1

    def solve(self, c):
        """The block solve of :func:`block_solve`, lane by lane: ``a00, a01, a10, a11, b0, b1, du0, du1``."""
        builder, h, rate, hh, mhh = self.builder, self.h, self.rate, self.hh, self.mhh
        one = splat(1.0)
        bxy = c[ROW_BXY]
        m00 = builder.fsub(one, builder.fmul(hh, c[ROW_BXX]))
        m01 = builder.fmul(mhh, builder.fadd(bxy, rate))
        m10 = builder.fmul(mhh, bxy)
        m11 = builder.fsub(one, builder.fmul(hh, c[ROW_BYY]))
        idet = builder.fdiv(one, builder.fsub(builder.fmul(m00, m11), builder.fmul(m01, m10)))
        a00 = builder.fmul(m11, idet)
        a01 = builder.fmul(builder.fmul(splat(-1.0), m01), idet)
        a10 = builder.fmul(builder.fmul(splat(-1.0), m10), idet)
        a11 = builder.fmul(m00, idet)
        b0 = builder.fadd(builder.fmul(h, c[ROW_FX]), builder.fmul(hh, c[ROW_CX]))
        b1 = builder.fadd(builder.fmul(h, c[ROW_FY]), builder.fmul(hh, c[ROW_CY]))
        u0 = builder.fadd(builder.fmul(a00, b0), builder.fmul(a01, b1))
        u1 = builder.fadd(builder.fmul(a10, b0), builder.fmul(a11, b1))
        return a00, a01, a10, a11, b0, b1, u0, u1

    def bad(self, d0, d1):
        """``<8 x i1>``: the displacement is NaN or infinite (:func:`nonfinite`)."""
        builder, inf = self.builder, splat(float("inf"))
        fin = builder.and_(builder.fcmp_ordered("<", builder.call(self.fabs, [d0]), inf),
                           builder.fcmp_ordered("<", builder.call(self.fabs, [d1]), inf))
        return builder.not_(fin)

    def far(self, x1, y1, rx, ry):
        """``<8 x i1>``: :func:`cells.comoving_u2` of the new position exceeds ``thr2``."""
        builder, halfH = self.builder, self.halfH
        w0 = builder.fsub(builder.fsub(x1, rx), builder.fmul(self.dgamma, builder.fsub(ry, halfH)))
        w1 = builder.fsub(y1, ry)
        u2 = builder.fadd(builder.fmul(w0, w0), builder.fmul(w1, w1))
        return builder.fcmp_ordered(">", u2, self.thr2)


def lane_count(builder, v):
    """Sum of the eight i64 lanes of ``v``."""
    tot = ir.Constant(I64, 0)
    for k in range(8):
        tot = builder.add(tot, builder.extract_element(v, ir.Constant(I32, k)))
    return tot


def _move8_codegen(kind):
    """Codegen of :func:`_move8` for one displacement kind (a Python-level constant)."""

    def codegen(context, builder, sig, args):
        aa, da, pa, ra, oa = [context.make_array(ty)(context, builder, v) for ty, v in zip(sig.args[:5], args[:5])]
        nblk = args[5]
        mv = MoveLanes(builder, kind, *args[6:11])
        vi64 = ir.VectorType(I64, 8)
        bad = cgutils.alloca_once_value(builder, ir.Constant(vi64, [0] * 8))
        far = cgutils.alloca_once_value(builder, ir.Constant(vi64, [0] * 8))
        with cgutils.for_range(builder, nblk) as loop:
            b = loop.index
            x, y = deinterleave(builder, pa.data, b)
            if kind == STEP_AFFINE:
                d0, d1 = mv.displace(x, y, du=deinterleave(builder, da.data, b))
            else:
                row0 = builder.mul(b, ir.Constant(I64, 8))
                c = transpose8(builder, [builder.load(vptr(builder, aa.data, builder.add(row0, ir.Constant(I64, k))),
                                                       align=8) for k in range(8)])
                d0, d1 = mv.displace(x, y, c=c)
            builder.store(builder.add(builder.load(bad), builder.zext(mv.bad(d0, d1), vi64)), bad)
            x1 = builder.fadd(x, d0)
            y1 = builder.fadd(y, d1)
            interleave(builder, oa.data, b, x1, y1)
            rx, ry = deinterleave(builder, ra.data, b)
            builder.store(builder.add(builder.load(far), builder.zext(mv.far(x1, y1, rx, ry), vi64)), far)
        tots = [lane_count(builder, builder.load(a)) for a in (bad, far)]
        return builder.add(tots[0], builder.shl(tots[1], ir.Constant(I64, 32)))  # both counts < 2^31

    return codegen


def _move8_intrinsic(kind):
    def typer(typingctx, acc, du, pos, ref, out, nblk, h, rate, halfH, dgamma, thr2):
        for a, name in ((acc, "acc"), (du, "du"), (pos, "pos"), (ref, "ref"), (out, "out")):
            require(a, 2, types.float64, name)
        return types.int64(acc, du, pos, ref, out, nblk, h, rate, halfH, dgamma, thr2), _move8_codegen(kind)

    typer.__name__ = f"_move8_{kind}"
    return intrinsic(typer)


_move8_euler = _move8_intrinsic(STEP_EULER)
_move8_block = _move8_intrinsic(STEP_BLOCK)
_move8_affine = _move8_intrinsic(STEP_AFFINE)


@jit
def step_move(kind, acc, du, pos, ref, out, nb, nw, h, rate, H, wall_dx, dgamma, thr2):
    """Displacement, move and rebuild test of a 2-D mean-field step, one pass, eight bubbles per vector.

    ``kind`` picks the displacement of bulk bubble ``i`` from the bubble sums:
    ``STEP_EULER`` the explicit ``h (F_i + rate (y_i - H/2) x_hat)``, ``STEP_BLOCK`` the block trapezoid of
    :func:`block_solve` (storing nothing), ``STEP_AFFINE``
    ``du_i`` (a Jacobi iterate) plus the affine displacement.  ``out`` receives
    the new positions (walls moved rigidly by ``-+wall_dx``: the bottom wall,
    bubbles ``nb .. nb+nw-1``, to -x); ``pos`` is left as it is, so a step that blew up can
    be reported from the state before it.  Returns ``(bad, far)``: the number of
    non-finite displacements, and the number of bubbles whose
    :func:`cells.comoving_u2` exceeds ``thr2``.  Every lane does the scalar
    twin's operations in its order (:func:`step_move_reference`), and the
    bubbles past the last full group of eight are done by that twin's code.
    """
    n = pos.shape[0]
    if pos.shape[1] != 2 or out.shape[0] != n or out.shape[1] != 2 or ref.shape[0] != n or ref.shape[1] != 2 \
            or (kind != STEP_AFFINE and (acc.shape[0] < nb or acc.shape[1] != 8)) \
            or (kind == STEP_AFFINE and (du.shape[0] < nb or du.shape[1] != 2)):
        raise ValueError("step_move: (n, 2) pos, ref and out; (n, 8) sums or (n, 2) iterates")
    nblk = nb // 8
    halfH = 0.5 * H
    h, rate, dgamma, thr2 = np.float64(h), np.float64(rate), np.float64(dgamma), np.float64(thr2)
    if kind == STEP_EULER:
        packed = _move8_euler(acc, du, pos, ref, out, nblk, h, rate, halfH, dgamma, thr2)
    elif kind == STEP_BLOCK:
        packed = _move8_block(acc, du, pos, ref, out, nblk, h, rate, halfH, dgamma, thr2)
    else:
        packed = _move8_affine(acc, du, pos, ref, out, nblk, h, rate, halfH, dgamma, thr2)
    bad, far = _step_move_scalar(kind, acc, du, pos, ref, out, 8 * nblk, nb, nw, h, rate, H, wall_dx, dgamma, thr2)
    return (packed & 0xFFFFFFFF) + bad, (packed >> 32) + far


@jit
def _move_one(kind, acc, du, pos, ref, out, i, h, rate, H, dgamma, thr2):
    """Bulk bubble ``i``'s displacement, move and rebuild test, in scalar; returns ``(bad, far)`` (0 or 1 each)."""
    hh = 0.5 * h
    hr = h * rate
    if kind == STEP_EULER:
        d0 = h * (acc[i, 0] + rate * (pos[i, 1] - 0.5 * H))
        d1 = h * acc[i, 1]
    elif kind == STEP_BLOCK:
        _, _, _, _, u0, d1 = block_solve(acc, i, h, hh, rate)
        d0 = u0 + hr * (pos[i, 1] - 0.5 * H)
    else:
        d0 = du[i, 0] + hr * (pos[i, 1] - 0.5 * H)
        d1 = du[i, 1]
    out[i, 0] = pos[i, 0] + d0
    out[i, 1] = pos[i, 1] + d1
    return nonfinite(d0, d1), 1 if comoving_u2(out, ref, i, dgamma, H) > thr2 else 0


@jit
def _move_walls(pos, ref, out, nb, nw, H, wall_dx, dgamma, thr2):
    """The walls, rigidly (the bottom one, bubbles ``nb .. nb+nw-1``, to -x); returns the rebuild count."""
    far = 0
    for i in range(nb, pos.shape[0]):
        out[i, 0] = pos[i, 0] - wall_dx if i < nb + nw else pos[i, 0] + wall_dx
        out[i, 1] = pos[i, 1]
        far += comoving_u2(out, ref, i, dgamma, H) > thr2
    return far


@jit
def _step_move_scalar(kind, acc, du, pos, ref, out, lo, nb, nw, h, rate, H, wall_dx, dgamma, thr2):
    """Bulk bubbles ``lo..nb-1`` and then the walls, in scalar: the body of :func:`step_move_reference`."""
    bad = 0
    far = 0
    for i in range(lo, nb):
        b, f = _move_one(kind, acc, du, pos, ref, out, i, h, rate, H, dgamma, thr2)
        bad += b
        far += f
    return bad, far + _move_walls(pos, ref, out, nb, nw, H, wall_dx, dgamma, thr2)


@jit_glue
def step_move_lanes(kind, acc, du, pos, ref, out, perm, lo, nb, nw, h, rate, H, wall_dx, dgamma, thr2):
    """:func:`_step_move_scalar` for the bulk bubbles ``perm[lo..nb-1]`` (the lanes of :mod:`simcore.accel.bubblepass`
    that its vector pass did not move), and then the walls."""
    bad = 0
    far = 0
    for q in range(lo, nb):
        b, f = _move_one(kind, acc, du, pos, ref, out, perm[q], h, rate, H, dgamma, thr2)
        bad += b
        far += f
    return bad, far + _move_walls(pos, ref, out, nb, nw, H, wall_dx, dgamma, thr2)


@jit
def step_move_reference(kind, acc, du, pos, ref, out, nb, nw, h, rate, H, wall_dx, dgamma, thr2):
    """Scalar twin of :func:`step_move` (the tests' bitwise reference)."""
    return _step_move_scalar(kind, acc, du, pos, ref, out, 0, nb, nw, h, rate, H, wall_dx, dgamma, thr2)


@jit
def aligned_rows(rows):
    """A zeroed (rows, 8) float64 array whose rows start on 64-byte boundaries."""
    buf = np.zeros(rows * 8 + 8)
    off = ((-buf.ctypes.data) % 64) // 8
    return buf[off:off + rows * 8].reshape((rows, 8))


@jit
def pull_structure(pi, pj, radius, n):
    """Per-rebuild tables of the split pass.

    Returns ``S, iS`` (contact distances and their inverses, padded with zeros
    to a multiple of 8 pairs: a padded pair is never in contact), ``pi8, pj8``
    (the list padded with pairs (0, 0)), ``rowptr``
    (pairs ``rowptr[i]:rowptr[i+1]`` have ``pi == i``; the list is sorted by
    ``pi``), ``jptr, jq`` (``jq[jptr[i]:jptr[i+1]]`` are the pairs with
    ``pj == i``, in list order) and the (m8, 8) row buffer.
    """
    m = pi.size
    m8 = (m + 7) // 8 * 8
    S = np.zeros(m8)
    iS = np.zeros(m8)
    pi8 = np.zeros(m8, np.int64)
    pj8 = np.zeros(m8, np.int64)
    for q in range(m):
        s = radius[pi[q]] + radius[pj[q]]
        S[q] = s
        iS[q] = 1.0 / s
        pi8[q] = pi[q]
        pj8[q] = pj[q]
    rowptr = np.zeros(n + 1, np.int64)
    jptr = np.zeros(n + 1, np.int64)
    for q in range(m):
        rowptr[pi[q] + 1] += 1
        jptr[pj[q] + 1] += 1
    for i in range(n):
        rowptr[i + 1] += rowptr[i]
        jptr[i + 1] += jptr[i]
    jq = np.empty(m, np.int64)
    fill = jptr[:-1].copy()
    for q in range(m):
        j = pj[q]
        jq[fill[j]] = q
        fill[j] += 1
    return S, iS, pi8, pj8, rowptr, jptr, jq, aligned_rows(m8)


@jit
def lane_total(lanes):
    """The energy from the per-lane partial sums of :func:`pair_rows`: lanes 0..7 in order."""
    e = 0.0
    for k in range(8):
        e += lanes[k]
    return e


@jit
def pair_rows(pos, pi8, pj8, S, iS, L, hr, t, eout):
    """The row ``t[q]`` of every pair, eight pairs per vector; returns the number overlapping by more than S/2.

    Gathers both partners' positions, takes the minimum image along x, and
    evaluates the harmonic force (alpha = 2) ``F_ij = (1/r - 1/S) r_ij`` for
    ``r < S``; out of contact every term is an exact zero, and a NaN
    separation counts as a contact so that NaN reaches the energy.
    ``eout[0]`` receives the energy, summed per lane (lane ``k`` holds the
    pairs ``q = k mod 8``) and then over the lanes in order.  The pair
    arrays are those of :func:`pull_structure` (padded to a multiple of 8);
    ``t`` has a row per padded pair.
    """
    if S.size % 8 != 0 or pi8.size != S.size or pj8.size != S.size or pos.shape[1] != 2 or t.shape[0] < S.size \
            or t.shape[1] != 8 or eout.size < 1:
        raise ValueError("pair_rows: use the padded arrays of pull_structure and (n, 2) positions")
    return _pair_rows8(pos, pi8, pj8, S, iS, np.float64(L), np.float64(hr), t, eout)


@jit
def pull_rows(rowptr, jptr, jq, t, acc):
    """Bubble sums in vector lanes: ``acc[i] = sum_{q: pj[q] = i} PULL_SIGN * t[q]  +  sum_{q: pi[q] = i} t[q]``.

    Each of the two sums runs over its pairs in list order, in its own
    register (two independent chains), and they are added at the end.
    """
    if acc.shape[0] != rowptr.size - 1 or acc.shape[1] != 8 or t.shape[1] != 8 or t.shape[0] < jq.size:
        raise ValueError("pull_rows: acc must be (n, 8) and t hold a row per pair")
    _pull_rows8(rowptr, jptr, jq, t, acc, PULL_SIGN)


@jit
def nonfinite(d0, d1):
    """1 if either component of a displacement is NaN or infinite, else 0 (the steps' blow-up test)."""
    return 0 if abs(d0) < np.inf and abs(d1) < np.inf else 1


@jit
def block_solve(acc, i, h, hh, rate):
    """The block trapezoid of bubble ``i``: ``(I - h/2 D_i)^-1`` (row-major) and ``du_i``, from its sums.

    ``(I - h/2 D_i) du_i = h F_i + h/2 c_i`` with ``D_i`` the diagonal block
    plus ``d v_x / d y = rate``; returns ``a00, a01, a10, a11, du0, du1``.
    """
    bxy = acc[i, 3]
    m00 = 1.0 - hh * acc[i, 2]
    m01 = -hh * (bxy + rate)  # D_i holds d v_x / d y = rate too
    m10 = -hh * bxy
    m11 = 1.0 - hh * acc[i, 4]
    idet = 1.0 / (m00 * m11 - m01 * m10)
    a00 = m11 * idet
    a01 = -m01 * idet
    a10 = -m10 * idet
    a11 = m00 * idet
    b0 = h * acc[i, 0] + hh * acc[i, 5]
    b1 = h * acc[i, 1] + hh * acc[i, 6]
    return a00, a01, a10, a11, a00 * b0 + a01 * b1, a10 * b0 + a11 * b1


@jit
def block_rows(acc, nb, h, rate, minv, du):
    """Block trapezoid of every bulk bubble (:func:`block_solve`): inverse blocks to ``minv`` (row-major), ``du``.

    The start of the Jacobi sweeps of ``trapezoid-jacobi``; without sweeps the
    step does the same solve inside :func:`step_move` and stores nothing.
    """
    hh = 0.5 * h
    for i in range(nb):
        a00, a01, a10, a11, u0, u1 = block_solve(acc, i, h, hh, rate)
        minv[i, 0] = a00
        minv[i, 1] = a01
        minv[i, 2] = a10
        minv[i, 3] = a11
        du[i, 0] = u0
        du[i, 1] = u1


@jit
def row_terms(pos, i, j, s, invs, L, hr, row):
    """One pair's row, in scalar: the operations of one lane of :func:`pair_rows`.

    Writes ``row[0:8]``; returns 1 if the pair overlaps by more than ``S/2``.
    """
    dx = min_image(pos[i, 0] - pos[j, 0], L)
    dy = pos[i, 1] - pos[j, 1]
    r2 = dx * dx + dy * dy
    on = not (r2 >= s * s)  # NaN counts as a contact, as in the vector lanes
    deep = 1 if r2 < DEEP * s * s else 0
    r2s = r2 if on else 1.0
    ir = 1.0 / np.sqrt(r2s)
    g = ir - invs if on else 0.0
    c = ir * ir * ir if on else 0.0
    xi = s - r2s * ir
    kxx = g - c * dx * dx
    kxy = (0.0 - c) * dx * dy
    kyy = g - c * dy * dy
    a = hr * dy
    row[0] = g * dx
    row[1] = g * dy
    row[2] = kxx
    row[3] = kxy
    row[4] = kyy
    row[5] = kxx * a
    row[6] = kxy * a
    row[7] = (0.5 * xi) * (xi * invs) if on else 0.0
    return deep


@jit
def rsqrt_reference(x):
    """Scalar twin of :meth:`PairLanes.rsqrt`: the same float32 seed and float64 Newton steps, to the bit."""
    y = np.float64(np.float32(1.0) / np.sqrt(np.float32(x)))
    hx = 0.5 * x
    for _ in range(2):
        y = y * fma(-(hx * y), y, 1.5)
    return y


@jit
def group_terms_reference(dx, dy, s, invs, hr, upper, v, full):
    """Scalar twin of :meth:`PairLanes.group_terms` (one lane): adds the pair's terms into the sums ``v[0:8]``
    (``v[2:7]`` only if ``full``; ``v[7]``: twice the energy, if ``upper``) and returns ``(deep, kxx, kxy, kyy)``:
    1 if the pair overlaps by more than S/2 (else 0), and its pair block (zeros unless ``full``).

    ``dx`` is the separation at its periodic image (the group tables' shift added).
    """
    r2 = fma(dx, dx, dy * dy)
    s2 = s * s
    on = not (r2 >= s2)  # NaN counts as a contact, as in the vector lanes
    deep = 1 if r2 < s2 * DEEP else 0
    ir = rsqrt_reference(r2)
    g = ir - invs if on else 0.0
    xi = fma(-r2, ir, s)
    v[7] += xi * (xi * invs) if on and upper else 0.0
    v[0] = fma(g, dx, v[0])
    v[1] = fma(g, dy, v[1])
    if full:
        c = ir * ir * ir if on else 0.0
        cdx = c * dx
        cdy = c * dy
        kxx = fma(-cdx, dx, g)
        kxy = -(cdx * dy)
        kyy = fma(-cdy, dy, g)
        a = hr * dy
        v[2] += kxx
        v[3] += kxy
        v[4] += kyy
        v[5] = fma(kxx, a, v[5])
        v[6] = fma(kxy, a, v[6])
        return deep, kxx, kxy, kyy
    return deep, 0.0, 0.0, 0.0


@jit
def pair_rows_reference(pos, pi8, pj8, S, iS, L, hr, t, eout):
    """Scalar twin of :func:`pair_rows`, operation for operation (the tests' bitwise reference)."""
    bad = 0
    lanes = np.zeros(8)
    for q in range(S.size):
        bad += row_terms(pos, pi8[q], pj8[q], S[q], iS[q], L, hr, t[q])
        lanes[q % 8] += t[q, 7]
    eout[0] = lane_total(lanes)
    return bad


@jit
def pull_rows_reference(rowptr, jptr, jq, t, acc):
    """Scalar twin of :func:`pull_rows`."""
    n = rowptr.size - 1
    vj = np.empty(8)
    vi = np.empty(8)
    for i in range(n):
        vj[:] = 0.0
        vi[:] = 0.0
        for s in range(jptr[i], jptr[i + 1]):
            q = jq[s]
            for k in range(8):
                vj[k] += PULL_SIGN[k] * t[q, k]
        for q in range(rowptr[i], rowptr[i + 1]):
            for k in range(8):
                vi[k] += t[q, k]
        for k in range(8):
            acc[i, k] = vj[k] + vi[k]
