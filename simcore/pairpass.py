"""The hot loop of the 2-D mean-field protocols: pair terms in SIMD lanes, then a pull reduction.

One force evaluation of the harmonic (alpha = 2) bubble model in 2-D gives, per
bubble, eight numbers: the force ``F_i``, the symmetric diagonal block
``dF_i/dr_i`` (``bxx, bxy, byy``), the co-moving term ``c_i = sum_j K_ij (a_i - a_j)``
of the block trapezoid (``a = hr (y - H/2) x_hat``, ``hr = h * rate``) and the
bubble's share of the energy.  :func:`integrate.mf_pass_2d` does it in one
scalar sweep over the half Verlet list, scattering 14 numbers per pair into
both partners; that scatter, not the arithmetic, is what it spends its time on.
This module splits the pass in three, each in the form the CPU does best:

1. **gather** (:func:`gather_separations`, scalar): the minimum-image separation
   ``r_i - r_j`` of every listed pair into two contiguous arrays;
2. **pair terms** (:func:`pair_rows`): eight pairs at a time in the lanes of a
   vector, branch-free (a pair out of contact gives exact zeros), then an
   8 x 8 in-register transpose so that each pair's eight terms form one row
   ``t[q] = (g dx, g dy, kxx, kxy, kyy, kxx a, kxy a, e)`` in memory;
3. **pull** (:func:`pull_rows`): each bubble sums, in a vector register, the
   rows of the pairs in which it is the second partner (with the signs
   ``(-, -, +, +, +, -, -, 0)``: Newton's third law; the block and the energy
   are counted once) and then those in which it is the first.  No stores but
   one row per bubble, so none of the store-to-load chains of the scatter.

Steps 2 and 3 are written as numba intrinsics in plain LLVM vector IR
(``<8 x double>``, ``llvm.sqrt``, ``shufflevector``): no target-specific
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

from .config import jit

#: row layout of the per-pair and per-bubble terms
ROW_FX, ROW_FY, ROW_BXX, ROW_BXY, ROW_BYY, ROW_CX, ROW_CY, ROW_E = range(8)
#: sign with which a pair's row enters the sum of its second partner
PULL_SIGN = np.array([-1.0, -1.0, 1.0, 1.0, 1.0, -1.0, -1.0, 0.0])

_D = ir.DoubleType()
_V8 = ir.VectorType(_D, 8)
_I64 = ir.IntType(64)
_I32 = ir.IntType(32)


def _vptr(builder, base, index):
    """Pointer to the 8 doubles starting at element ``8 * index`` of ``base``."""
    return builder.bitcast(builder.gep(base, [builder.mul(index, ir.Constant(_I64, 8))]), _V8.as_pointer())


def _splat(value):
    return ir.Constant(_V8, [value] * 8)


def _shuffle(builder, a, b, mask):
    return builder.shuffle_vector(a, b, ir.Constant(ir.VectorType(_I32, 8), mask))


@intrinsic
def _pair_rows8(typingctx, dxb, dyb, S, iS, hr, t):
    """Vector body of :func:`pair_rows` (arrays padded to a multiple of 8 pairs)."""
    sig = types.int64(dxb, dyb, S, iS, hr, t)

    def codegen(context, builder, sig, args):
        xa, ya, sa, isa, _, ta = [context.make_array(ty)(context, builder, v) if isinstance(ty, types.Array) else None
                                  for ty, v in zip(sig.args, args)]
        hr = args[4]
        nblk = builder.udiv(builder.extract_value(xa.shape, 0), ir.Constant(_I64, 8))
        sqrt = cgutils.get_or_insert_function(builder.module, ir.FunctionType(_V8, [_V8]), "llvm.sqrt.v8f64")
        vhr = builder.insert_element(ir.Constant(_V8, ir.Undefined), hr, ir.Constant(_I32, 0))
        vhr = _shuffle(builder, vhr, vhr, [0] * 8)
        ibad = ir.VectorType(_I64, 8)
        bad = cgutils.alloca_once_value(builder, ir.Constant(ibad, [0] * 8))
        with cgutils.for_range(builder, nblk) as loop:
            b = loop.index
            dx = builder.load(_vptr(builder, xa.data, b), align=8)
            dy = builder.load(_vptr(builder, ya.data, b), align=8)
            s = builder.load(_vptr(builder, sa.data, b), align=8)
            invs = builder.load(_vptr(builder, isa.data, b), align=8)
            r2 = builder.fadd(builder.fmul(dx, dx), builder.fmul(dy, dy))
            on = builder.fcmp_ordered("<", r2, builder.fmul(s, s))
            far = builder.fcmp_ordered("<", r2, builder.fmul(builder.fmul(_splat(0.25), s), s))
            builder.store(builder.add(builder.load(bad), builder.zext(far, ibad)), bad)
            r2s = builder.select(on, r2, _splat(1.0))
            ir_ = builder.fdiv(_splat(1.0), builder.call(sqrt, [r2s]))
            g = builder.select(on, builder.fsub(ir_, invs), _splat(0.0))
            c = builder.select(on, builder.fmul(builder.fmul(ir_, ir_), ir_), _splat(0.0))
            xi = builder.fsub(s, builder.fmul(r2s, ir_))
            kxx = builder.fsub(g, builder.fmul(builder.fmul(c, dx), dx))
            kxy = builder.fmul(builder.fmul(builder.fsub(_splat(0.0), c), dx), dy)
            kyy = builder.fsub(g, builder.fmul(builder.fmul(c, dy), dy))
            a = builder.fmul(vhr, dy)
            e = builder.select(on, builder.fmul(builder.fmul(_splat(0.5), xi), builder.fmul(xi, invs)), _splat(0.0))
            q = [builder.fmul(g, dx), builder.fmul(g, dy), kxx, kxy, kyy,
                 builder.fmul(kxx, a), builder.fmul(kxy, a), e]
            # 8 x 8 transpose: quantity-major lanes -> one row per pair
            tt = [None] * 8
            for k in (0, 2, 4, 6):
                tt[k] = _shuffle(builder, q[k], q[k + 1], [0, 8, 2, 10, 4, 12, 6, 14])
                tt[k + 1] = _shuffle(builder, q[k], q[k + 1], [1, 9, 3, 11, 5, 13, 7, 15])
            u = [None] * 8
            for k in (0, 1, 4, 5):
                u[k] = _shuffle(builder, tt[k], tt[k + 2], [0, 1, 8, 9, 4, 5, 12, 13])
                u[k + 2] = _shuffle(builder, tt[k], tt[k + 2], [2, 3, 10, 11, 6, 7, 14, 15])
            base = builder.mul(b, ir.Constant(_I64, 8))
            for k in range(4):
                lo = _shuffle(builder, u[k], u[k + 4], [0, 1, 2, 3, 8, 9, 10, 11])
                hi = _shuffle(builder, u[k], u[k + 4], [4, 5, 6, 7, 12, 13, 14, 15])
                builder.store(lo, _vptr(builder, ta.data, builder.add(base, ir.Constant(_I64, k))), align=8)
                builder.store(hi, _vptr(builder, ta.data, builder.add(base, ir.Constant(_I64, k + 4))), align=8)
        tot = ir.Constant(_I64, 0)
        vb = builder.load(bad)
        for k in range(8):
            tot = builder.add(tot, builder.extract_element(vb, ir.Constant(_I32, k)))
        return tot

    return sig, codegen


@intrinsic
def _pull_rows8(typingctx, rowptr, jptr, jq, t, acc, sign):
    """Vector body of :func:`pull_rows`."""
    sig = types.void(rowptr, jptr, jq, t, acc, sign)

    def codegen(context, builder, sig, args):
        ra, jpa, jqa, ta, aa, sa = [context.make_array(ty)(context, builder, v) for ty, v in zip(sig.args, args)]
        n = builder.sub(builder.extract_value(ra.shape, 0), ir.Constant(_I64, 1))
        sg = builder.load(builder.bitcast(sa.data, _V8.as_pointer()), align=8)
        one = ir.Constant(_I64, 1)

        def segment(lo, hi, v0, indexed):
            pre = builder.block
            hdr = builder.append_basic_block("pull.hdr")
            body = builder.append_basic_block("pull.body")
            done = builder.append_basic_block("pull.done")
            builder.branch(hdr)
            builder.position_at_end(hdr)
            s = builder.phi(_I64)
            acc_ = builder.phi(_V8)
            s.add_incoming(lo, pre)
            acc_.add_incoming(v0, pre)
            builder.cbranch(builder.icmp_signed("<", s, hi), body, done)
            builder.position_at_end(body)
            if indexed:
                row = builder.fmul(sg, builder.load(_vptr(builder, ta.data, builder.load(builder.gep(jqa.data, [s]))),
                                                    align=8))
            else:
                row = builder.load(_vptr(builder, ta.data, s), align=8)
            nxt = builder.fadd(acc_, row)
            s.add_incoming(builder.add(s, one), builder.block)
            acc_.add_incoming(nxt, builder.block)
            builder.branch(hdr)
            builder.position_at_end(done)
            return acc_

        with cgutils.for_range(builder, n) as loop:
            i = loop.index
            i1 = builder.add(i, one)
            vj = segment(builder.load(builder.gep(jpa.data, [i])), builder.load(builder.gep(jpa.data, [i1])),
                         _splat(0.0), True)
            vi = segment(builder.load(builder.gep(ra.data, [i])), builder.load(builder.gep(ra.data, [i1])),
                         _splat(0.0), False)
            builder.store(builder.fadd(vj, vi), _vptr(builder, aa.data, i), align=8)
        return context.get_dummy_value()

    return sig, codegen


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
    to a multiple of 8 pairs: a padded pair is never in contact), ``rowptr``
    (pairs ``rowptr[i]:rowptr[i+1]`` have ``pi == i``; the list is sorted by
    ``pi``), ``jptr, jq`` (``jq[jptr[i]:jptr[i+1]]`` are the pairs with
    ``pj == i``, in list order) and the (m8, 8) row buffer.
    """
    m = pi.size
    m8 = (m + 7) // 8 * 8
    S = np.zeros(m8)
    iS = np.zeros(m8)
    for q in range(m):
        s = radius[pi[q]] + radius[pj[q]]
        S[q] = s
        iS[q] = 1.0 / s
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
    return S, iS, rowptr, jptr, jq, aligned_rows(m8)


@jit
def gather_separations(pos, pi, pj, L, dxb, dyb):
    """Minimum-image ``r_i - r_j`` of every listed pair (x periodic, y not)."""
    halfL = 0.5 * L
    for q in range(pi.size):
        i = pi[q]
        j = pj[q]
        dx = pos[i, 0] - pos[j, 0]
        if dx > halfL:
            dx -= L
        elif dx < -halfL:
            dx += L
        dxb[q] = dx
        dyb[q] = pos[i, 1] - pos[j, 1]


@jit
def pair_rows(dxb, dyb, S, iS, hr, t):
    """Rows ``t[q]`` of every pair (vector lanes); returns the number of pairs overlapping by more than S/2.

    ``dxb, dyb, S, iS`` have a length that is a multiple of 8 (see
    :func:`pull_structure`); ``t`` is (len, 8).  Harmonic force (alpha = 2):
    ``F_ij = (1/r - 1/S) r_ij`` for ``r < S``.
    """
    return _pair_rows8(dxb, dyb, S, iS, hr, t)


@jit
def pull_rows(rowptr, jptr, jq, t, acc):
    """``acc[i] = sum_{q: pj[q] = i} PULL_SIGN * t[q] + sum_{q: pi[q] = i} t[q]`` in that order (vector)."""
    _pull_rows8(rowptr, jptr, jq, t, acc, PULL_SIGN)


@jit
def pair_rows_reference(dxb, dyb, S, iS, hr, t):
    """Scalar twin of :func:`pair_rows`, operation for operation (the tests' bitwise reference)."""
    bad = 0
    for q in range(dxb.size):
        dx = dxb[q]
        dy = dyb[q]
        s = S[q]
        invs = iS[q]
        r2 = dx * dx + dy * dy
        on = r2 < s * s
        if r2 < 0.25 * s * s:
            bad += 1
        r2s = r2 if on else 1.0
        ir = 1.0 / np.sqrt(r2s)
        g = ir - invs if on else 0.0
        c = ir * ir * ir if on else 0.0
        xi = s - r2s * ir
        kxx = g - c * dx * dx
        kxy = (0.0 - c) * dx * dy
        kyy = g - c * dy * dy
        a = hr * dy
        t[q, 0] = g * dx
        t[q, 1] = g * dy
        t[q, 2] = kxx
        t[q, 3] = kxy
        t[q, 4] = kyy
        t[q, 5] = kxx * a
        t[q, 6] = kxy * a
        t[q, 7] = (0.5 * xi) * (xi * invs) if on else 0.0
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


@jit
def energy_of_rows(acc):
    """Total elastic energy: the sum of the bubbles' shares, in bubble order."""
    e = 0.0
    for i in range(acc.shape[0]):
        e += acc[i, ROW_E]
    return e
