"""The 2-D mean-field steps (explicit, block trapezoid, Jacobi trapezoid) in group form: eight bubbles per vector.

:mod:`simcore.accel.pairpass` evaluates each pair of the half Verlet list once, in
the lanes of a vector, transposes the eight terms into a row per pair, and
sums the rows per bubble in a second pass (the pull).  Timed alone, the
transpose and the row stores cost as much as the pair arithmetic, and the
pull and the step's transpose back come on top.  This module does the
opposite trade: **each pair is evaluated from both sides**, with the lanes of
a vector holding eight bubbles (a *group*) and a loop over their
neighbours, so that

- the sums come out quantity-major, one vector per quantity with a lane per
  bubble, which is what the step needs: no transpose, no row buffer, no pull;
- the displacement, the move into the second position buffer and the
  Verlet rebuild test follow in registers (:class:`pairpass.MoveLanes`, the
  arithmetic of :func:`pairpass.step_move`), so the step is one pass over
  the list and the bubbles.

The cost is twice the pair arithmetic, plus the padding of the groups (a
group loops as many times as its bubble with the most neighbours).  To keep
the padding small the lanes are not the bubbles in index order: ``perm``
sorts them by neighbour count within windows of ``GROUP_WINDOW`` = 64
bubbles (the bulk first, then the walls), which cuts the padding from 1.28
to 1.05 slots per neighbour for the paper's w = 0.75 packings, at the price
of gathering the group's own positions and scattering its new ones.

Tables (:func:`neighbour_groups`, once per list rebuild): the bubble
``i = perm[p]`` of lane ``p`` (group ``g = p // 8``, lane ``l = p % 8``) has
its ``k``-th neighbour in slot ``(off[g] + k) * 8 + l`` of ``nbr`` (int32)
with the contact distance ``S``, its inverse ``iS`` and the periodic image
``X`` of the pair (the shift that takes ``x_i - x_j`` to the nearest image
when the tables were built: it holds until the next rebuild, see
:func:`fixed_images_valid`); its neighbours are those of the half list where
it is the second partner, in list order, then those where it is the first,
in list order; a slot past its last neighbour holds the bubble itself with
``S = iS = X = 0``, which is never in contact and adds exact zeros, and the
tables end in one spare slot of zeros (each slot's loads are issued one
slot ahead).

The pair arithmetic is :meth:`pairpass.PairLanes.group_terms`: the terms of
:func:`pairpass.row_terms`, with the image from ``X`` instead of a test at
every step and with each product that a sum takes fused into a multiply-add
(``llvm.fma``, one rounding, the same bits on every target).  The group
kernels evaluate each pair twice, so this arithmetic is their cost
(docs/performance.md).  For the pair taken as
``(i, j)`` the separation ``r_i - r_j`` is exactly minus that of ``(j, i)``
and every operation is odd or even in it, so bubble ``j`` gets exactly the
opposite force (Newton's third law to the bit).  Each bubble's sum runs over
its slots in order, so the result does not depend on the vector width, and
the scalar twin :func:`bubble_sums_reference` does the same operations in
the same order (tested bit for bit).  The energy takes each pair once, from
the side of its first partner (``j > i``), as twice the pair's energy, halved
at the end (exact); it is summed per bubble, then per lane (lane ``l`` holds
the bubbles ``perm[p]``, ``p = l mod 8``, in order) and then over the lanes.
The deep-overlap count is taken on both sides of each pair (both see the same
``r^2`` and ``S^2`` to the bit) and halved.

Each bubble's terms are added in the order in which the scalar pass
``steppers.meanfield.mf_pass_2d`` scatters them (a bubble's pairs as second partner
come earlier in the list), but that pass rounds each product on its own, so
the two agree to round-off (about 1e-16 of the pair terms), as do this
module's sums and :mod:`simcore.accel.pairpass`'s.

Entry points (``accel.GROUP_MIN_BUBBLES`` says where the vector steppers take them):

- :func:`bubble_step`: the explicit or block-trapezoid step, sums and move in
  one pass (the explicit one without the block terms it does not use);
- :func:`jacobi_step`: ``trapezoid-jacobi``.  :func:`jacobi_start` computes
  the sums, stores each slot's pair block ``K_ij`` (quantity-major, no
  transpose) and solves the blocks; :func:`jacobi_sweep` is one block-Jacobi
  sweep ``du_i <- A_i (b_i - h/2 sum_j K_ij du_j)`` gathering the partners'
  iterates; :func:`jacobi_step` runs the start, the sweeps and the move in one
  pipelined loop, each stage :func:`group_lag` groups behind the previous
  one, so that the blocks and iterates in flight stay in L2 (at N = 300 the
  passes one after the other stream about 300 bytes per bubble per sweep
  from L3).  The same bits either way;
- :func:`bubble_sums`: the sums alone (tests, analysis);
- :func:`bubble_forces`: the force and the energy alone, every bubble's force
  stored (the stages of ``rkc``).

Each has a scalar twin (``*_reference``) that the tests compare bit for bit.
"""
from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba.core import cgutils, types
from numba.extending import intrinsic

from ..config import jit, jit_glue
from .lanes import (I32, I64, V2, V8, broadcast, fma, gather, gather_rows, require, scatter, shuffle, splat,
                    transpose8, vfma, vptr)
from .pairpass import (ROW_BXX, ROW_E, STEP_AFFINE, STEP_BLOCK, STEP_EULER, MoveLanes, PairLanes, block_solve,
                       group_terms_reference, lane_count, lane_total, step_move, step_move_lanes,
                       step_move_reference)

#: the other kinds of :func:`_group_pass8`: the sums only, or the force and the energy only, stored for every bubble
SUMS_ONLY, FORCES_ONLY = -1, -2


#: the lanes of a group are bubbles of similar neighbour counts, sorted within windows of this many
#: (in index order, bulk and walls apart): it cuts the groups' padding from 1.28 to 1.05 slots per
#: neighbour at w = 0.75 while keeping a group's bubbles, and so the rows they read, close together
GROUP_WINDOW = 64


@jit
def neighbour_groups(pi, pj, radius, n, nb, pos, L):
    """The per-rebuild tables ``off, nbr, S, iS, X, perm`` of the pass (module docstring) from the half list
    ``pi < pj`` of ``n`` bubbles, the first ``nb`` of them the bulk, at the (n, 2) positions ``pos`` in a
    box periodic in x with period ``L``.

    ``X`` holds each slot's periodic image, the shift (``-L``, 0 or ``L``) that takes ``x_i - x_j`` to the
    nearest image at these positions (:func:`cells.min_image`).  The passes add it instead of testing
    for the nearest image at every step, so the tables are valid while no listed pair's ``|x_i - x_j|``
    reaches ``L / 2`` at its image: between list rebuilds a listed pair's separation changes by less than
    the skin, so :func:`fixed_images_valid` says when a system may use them.

    ``perm[p]`` is the bubble in lane ``p % 8`` of group ``p // 8``: the bulk first, then the walls, each
    in windows of ``GROUP_WINDOW`` bubbles sorted by neighbour count (stable).  ``off`` has ``ng + 2``
    entries for ``ng = ceil(n / 8)`` groups: the slot offsets, then ``n`` itself, which every call checks
    against the positions it is given.
    """
    if n >= 2 ** 30:  # the gathers double the index in int32 (lanes.gather_rows)
        raise ValueError("neighbour_groups: the neighbour table holds int32 indices (under 2^30 bubbles)")
    if nb < 0 or nb > n:
        raise ValueError("neighbour_groups: 0 <= nb <= n")
    m = pi.size
    deg = np.zeros(n, np.int64)
    for q in range(m):
        deg[pi[q]] += 1
        deg[pj[q]] += 1
    perm = np.empty(n, np.int32)
    top = 0
    for i in range(n):
        top = max(top, deg[i])
    count = np.zeros(top + 2, np.int64)
    for lo, hi in ((0, nb), (nb, n)):
        for w in range(lo, hi, GROUP_WINDOW):  # a stable counting sort of the window by degree
            e = min(w + GROUP_WINDOW, hi)
            count[:] = 0
            for i in range(w, e):
                count[deg[i] + 1] += 1
            for d in range(1, top + 2):
                count[d] += count[d - 1]
            for i in range(w, e):
                perm[w + count[deg[i]]] = i
                count[deg[i]] += 1
    ng = (n + 7) // 8
    off = np.zeros(ng + 2, np.int64)
    for g in range(ng):
        c = 0
        for p in range(8 * g, min(8 * g + 8, n)):
            c = max(c, deg[perm[p]])
        off[g + 1] = off[g] + c
    off[ng + 1] = n  # what the tables were built for (checked at each call)
    slots = (off[ng] + 1) * 8  # a spare slot at the end: the passes load slot k + 1 while they work on slot k
    nbr = np.zeros(slots, np.int32)
    S = np.zeros(slots)
    iS = np.zeros(slots)
    X = np.zeros(slots)
    at0 = np.empty(n, np.int64)  # bubble i's first slot
    for g in range(ng):
        for lane in range(8):
            p = 8 * g + lane
            if p < n:
                at0[perm[p]] = off[g] * 8 + lane
            for k in range(off[g], off[g + 1]):
                nbr[k * 8 + lane] = perm[p] if p < n else 0
    fill = np.zeros(n, np.int64)
    sq = np.empty(m)
    isq = np.empty(m)
    xq = np.empty(m)  # the image of x_pi - x_pj, as cells.min_image takes it: dx + X is its dx -+ L, to the bit
    for q in range(m):
        sq[q] = radius[pi[q]] + radius[pj[q]]
        isq[q] = 1.0 / sq[q]
        dx = pos[pi[q], 0] - pos[pj[q], 0]
        xq[q] = -L if dx > 0.5 * L else (L if dx < -0.5 * L else 0.0)
    for side in range(2):  # first the pairs where the bubble is second, then those where it is first
        for q in range(m):
            i = pj[q] if side == 0 else pi[q]
            j = pi[q] if side == 0 else pj[q]
            at = at0[i] + 8 * fill[i]
            fill[i] += 1
            nbr[at] = j
            S[at] = sq[q]
            iS[at] = isq[q]
            X[at] = xq[q] if side == 1 else -xq[q]  # min_image is odd in dx
    return off, nbr, S, iS, X, perm


@jit
def fixed_images_valid(L, rmax, skin):
    """Whether the group tables' fixed periodic images (:func:`neighbour_groups`) hold between list rebuilds.

    A listed pair is closer than ``2 rmax + skin`` at the rebuild and its separation changes by less than
    ``skin`` before the next (cells.py's rebuild rule), so its image stays the nearest one while
    ``2 rmax + 2 skin < L / 2``.  Only tiny systems fail it (about 4 x 4 bubbles and below, w = 0.75);
    they take the pair-row pass, which finds the image at every step.
    """
    return 2.0 * (2.0 * rmax + 2.0 * skin) < L


class _GroupCode:
    """IR of one group's sums (set up once per call: broadcasts, accumulators)."""

    def __init__(self, builder, posa, nbra, sa, isa, offa, perma, L, hr, xa):
        self.builder = builder
        self.posa, self.nbra, self.sa, self.isa, self.xa = posa, nbra, sa, isa, xa
        self.offa, self.perma = offa, perma
        self.lanes = PairLanes(builder, L, hr)
        self.base = builder.ptrtoint(posa.data, I64)
        self.vi64 = ir.VectorType(I64, 8)
        self.deep = cgutils.alloca_once_value(builder, ir.Constant(self.vi64, [0] * 8))
        self.elanes = cgutils.alloca_once_value(builder, ir.Constant(V8, [0.0] * 8))
        self.sums = [cgutils.alloca_once(builder, V8) for _ in range(8)]
        self.slot = None  # the loads of the next slot, carried across iterations (allocas, see sums_of)

    def _fetch(self, k):
        """Slot ``k``'s neighbours (``<8 x i32>``), contact distances, inverses, images and the neighbours' x and y."""
        builder = self.builder
        vj = load_i32(builder, self.nbra, k)
        return [vj, builder.load(vptr(builder, self.sa.data, k), align=8),
                builder.load(vptr(builder, self.isa.data, k), align=8),
                builder.load(vptr(builder, self.xa.data, k), align=8),
                gather_rows(builder, self.base, vj, 0), gather_rows(builder, self.base, vj, 1)]

    def sums_of(self, g, full=True, kout=None):
        """The eight sums of group ``g`` (quantity-major, a lane per bubble), its bubbles' x and y, and their
        indices (``<8 x i64>``, from ``perm``).

        ``full=False`` (the explicit step): only the force and the energy; the other sums are zeros.
        ``kout``: an array for every slot's pair block (kxx, kxy, kyy at vectors ``3k, 3k+1, 3k+2``), the
        Jacobi sweeps' matrix.  The loads and gathers of slot ``k + 1`` are issued before the arithmetic of
        slot ``k`` (the tables end in a spare slot, so the last one is in bounds), which takes their latency
        off the chain of each slot.
        """
        builder, vi64 = self.builder, self.vi64
        ii32 = load_i32(builder, self.perma, g)
        ii = builder.sext(ii32, ir.VectorType(I64, 8))
        xi, yi = gather(builder, self.base, ii, 0), gather(builder, self.base, ii, 8)
        for a in self.sums:
            builder.store(ir.Constant(V8, [0.0] * 8), a)
        lo = builder.load(builder.gep(self.offa.data, [g]))
        hi = builder.load(builder.gep(self.offa.data, [builder.add(g, ir.Constant(I64, 1))]))
        first = self._fetch(lo)
        if self.slot is None:
            self.slot = [cgutils.alloca_once(builder, v.type) for v in first]
        for a, v in zip(self.slot, first):
            builder.store(v, a)
        with cgutils.for_range(builder, builder.sub(hi, lo)) as loop:
            k = builder.add(lo, loop.index)
            vj, s, invs, X, xj, yj = [builder.load(a) for a in self.slot]
            for a, v in zip(self.slot, self._fetch(builder.add(k, ir.Constant(I64, 1)))):
                builder.store(v, a)
            dx = builder.fadd(builder.fsub(xi, xj), X)
            dy = builder.fsub(yi, yj)
            upper = builder.icmp_signed(">", vj, ii32)  # the pair's own side: its energy once
            q, deep = self.lanes.group_terms(dx, dy, s, invs, upper, full)
            builder.store(builder.add(builder.load(self.deep), builder.zext(deep, vi64)), self.deep)  # both sides
            if kout is not None:
                k3 = builder.mul(k, ir.Constant(I64, 3))
                for m in range(3):
                    builder.store(q[ROW_BXX + m], vptr(builder, kout.data, builder.add(k3, ir.Constant(I64, m))),
                                  align=8)
            for acc, term in zip(self.sums, q):
                if isinstance(term, tuple):
                    builder.store(vfma(builder, term[0], term[1], builder.load(acc)), acc)
                elif term is not None:
                    builder.store(builder.fadd(builder.load(acc), term), acc)
        c = [builder.load(a) for a in self.sums]
        # the energy: twice each pair's, summed per bubble; into the lanes' totals once per group, and halved
        # (exactly) in the sums
        builder.store(builder.fadd(builder.load(self.elanes), c[ROW_E]), self.elanes)
        c[ROW_E] = builder.fmul(c[ROW_E], splat(0.5))
        return c, xi, yi, ii

    def store_sums(self, acca, ii, c):
        """The rows ``ii`` (the group's bubbles) of the (n, 8) sums: the transpose of ``c``."""
        builder = self.builder
        for k, row in enumerate(transpose8(builder, c)):
            builder.store(row, vptr(builder, acca.data, builder.extract_element(ii, ir.Constant(I32, k))), align=8)

    def store_forces(self, acca, ii, c):
        """Columns 0 and 1 of the rows ``ii`` of the (n, 8) sums: the force ``(c[0], c[1])`` of each bubble, as
        eight 16-byte stores (the other columns are not written)."""
        builder = self.builder
        halves = (shuffle(builder, c[0], c[1], [0, 8, 1, 9, 2, 10, 3, 11]),
                  shuffle(builder, c[0], c[1], [4, 12, 5, 13, 6, 14, 7, 15]))
        for k in range(8):
            src, j = halves[k // 4], 2 * (k % 4)
            pair = builder.shuffle_vector(src, src, ir.Constant(ir.VectorType(I32, 2), [j, j + 1]))
            row = vptr(builder, acca.data, builder.extract_element(ii, ir.Constant(I32, k)))
            builder.store(pair, builder.bitcast(row, V2.as_pointer()), align=8)


def load_i32(builder, arr, k):
    """Elements ``8k .. 8k+7`` of an int32 array (``nbr``, ``perm``: half the bytes of int64), as ``<8 x i32>``."""
    return builder.load(builder.bitcast(builder.gep(arr.data, [builder.mul(k, ir.Constant(I64, 8))]),
                                        ir.VectorType(I32, 8).as_pointer()), align=4)


def load_i32x8(builder, arr, k):
    """:func:`load_i32` widened to ``<8 x i64>``."""
    return builder.sext(load_i32(builder, arr, k), ir.VectorType(I64, 8))


def bulk_lanes(builder, ii, nb):
    """``<8 x i1>``: which of the bubbles ``ii`` are bulk bubbles (``i < nb``)."""
    return builder.icmp_signed("<", ii, broadcast_i64(builder, nb))


def broadcast_i64(builder, x):
    v = builder.insert_element(ir.Constant(ir.VectorType(I64, 8), ir.Undefined), x, ir.Constant(I32, 0))
    return builder.shuffle_vector(v, v, ir.Constant(ir.VectorType(I32, 8), [0] * 8))


def _move_lanes(builder, mv, ii, x, y, d, obase, rbase, bad, far):
    """IR of the move of bubbles ``ii`` from ``(x, y)`` by ``d = (d0, d1)``: the new positions scattered to
    ``out`` (at ``obase``), and the non-finite displacements and the bubbles past the rebuild threshold
    (against ``ref`` at ``rbase``) counted into the lane counters ``bad`` and ``far``."""
    vi64 = ir.VectorType(I64, 8)
    d0, d1 = d
    builder.store(builder.add(builder.load(bad), builder.zext(mv.bad(d0, d1), vi64)), bad)
    x1 = builder.fadd(x, d0)
    y1 = builder.fadd(y, d1)
    scatter(builder, x1, obase, ii, 0)
    scatter(builder, y1, obase, ii, 8)
    rx, ry = gather(builder, rbase, ii, 0), gather(builder, rbase, ii, 8)
    builder.store(builder.add(builder.load(far), builder.zext(mv.far(x1, y1, rx, ry), vi64)), far)


def _group_codegen(kind):
    def codegen(context, builder, sig, args):
        arrs = [context.make_array(ty)(context, builder, v) if isinstance(ty, types.Array) else None
                for ty, v in zip(sig.args, args)]
        posa, nbra, sa, isa, offa, _, _, acca, ela, refa, outa, _, _, _, _, _, _, _, cnta, perma, xa = arrs
        ngv, gmove = args[11], args[12]
        code = _GroupCode(builder, posa, nbra, sa, isa, offa, perma, args[5], args[6], xa)
        rbase, obase = builder.ptrtoint(refa.data, I64), builder.ptrtoint(outa.data, I64)
        vi64 = ir.VectorType(I64, 8)
        bad = cgutils.alloca_once_value(builder, ir.Constant(vi64, [0] * 8))
        far = cgutils.alloca_once_value(builder, ir.Constant(vi64, [0] * 8))
        mv = MoveLanes(builder, kind, *args[13:18]) if kind not in (SUMS_ONLY, FORCES_ONLY) else None
        with cgutils.for_range(builder, ngv) as loop:
            g = loop.index
            c, x, y, ii = code.sums_of(g, kind not in (STEP_EULER, FORCES_ONLY))
            if kind == FORCES_ONLY:
                code.store_forces(acca, ii, c)
            elif mv is None:
                code.store_sums(acca, ii, c)
            else:
                with builder.if_else(builder.icmp_signed("<", g, gmove)) as (move, keep):
                    with move:  # a group of bulk bubbles: the step, from the sums in registers
                        _move_lanes(builder, mv, ii, x, y, mv.displace(x, y, c=c), obase, rbase, bad, far)
                    with keep:  # walls, and the bulk bubbles of a group that holds walls: sums for later
                        code.store_sums(acca, ii, c)
        builder.store(builder.load(code.elanes), builder.bitcast(ela.data, V8.as_pointer()), align=8)
        for slot, val in enumerate((builder.load(code.deep), builder.load(bad), builder.load(far))):
            builder.store(lane_count(builder, val), builder.gep(cnta.data, [ir.Constant(I64, slot)]))
        return context.get_dummy_value()

    return codegen


def _group_intrinsic(kind):
    def typer(typingctx, pos, nbr, S, iS, off, L, hr, acc, elanes, ref, out, ngv, gmove, h, rate, halfH, dgamma,
              thr2, counts, perm, X):
        for a, nd, dt, name in ((pos, 2, types.float64, "pos"), (nbr, 1, types.int32, "nbr"),
                                (X, 1, types.float64, "X"),
                                (S, 1, types.float64, "S"), (iS, 1, types.float64, "iS"),
                                (off, 1, types.int64, "off"), (acc, 2, types.float64, "acc"),
                                (elanes, 1, types.float64, "elanes"), (ref, 2, types.float64, "ref"),
                                (out, 2, types.float64, "out"), (counts, 1, types.int64, "counts"),
                                (perm, 1, types.int32, "perm")):
            require(a, nd, dt, name)
        sig = types.void(pos, nbr, S, iS, off, L, hr, acc, elanes, ref, out, ngv, gmove, h, rate, halfH, dgamma,
                         thr2, counts, perm, X)
        return sig, _group_codegen(kind)

    typer.__name__ = f"_group_pass8_{kind}"
    return intrinsic(typer)


_group_sums8 = _group_intrinsic(SUMS_ONLY)
_group_forces8 = _group_intrinsic(FORCES_ONLY)
_group_euler8 = _group_intrinsic(STEP_EULER)
_group_block8 = _group_intrinsic(STEP_BLOCK)


@jit_glue
def _check(pos, off, nbr, S, iS, X, perm, acc):
    n = pos.shape[0]
    ng = (n + 7) // 8
    if pos.shape[1] != 2 or off.size != ng + 2 or off[ng + 1] != n or nbr.size != (off[ng] + 1) * 8 \
            or S.size != nbr.size or iS.size != nbr.size or X.size != nbr.size or perm.size != n \
            or acc.shape[0] != n or acc.shape[1] != 8:
        raise ValueError("bubblepass: use the tables of neighbour_groups for these (n, 2) positions and (n, 8) sums")


@jit_glue
def _sums_scalar(pos, off, nbr, S, iS, X, perm, L, hr, lo, hi, acc, elanes, full, kout):
    """The bubbles of lanes ``lo .. hi-1`` (``perm[lo..hi-1]``) in scalar: the operations of one lane of the
    vector pass.

    ``full=False``: the sums of the explicit step, the force and the energy only (zeros in columns 2-6).
    A non-empty ``kout`` receives each slot's pair block, as :meth:`_GroupCode.sums_of` stores it.  Adds
    twice the energy of the bubbles' pairs (as first partner) to ``elanes`` and returns the deep-overlap count
    over both sides of every pair (twice the pairs'); the callers halve both, exactly.
    """
    v = np.empty(8)
    deep = 0
    for p in range(lo, hi):
        i = perm[p]
        g = p // 8
        lane = p % 8
        v[:] = 0.0
        for k in range(off[g], off[g + 1]):
            at = k * 8 + lane
            j = nbr[at]
            dx = (pos[i, 0] - pos[j, 0]) + X[at]
            d, kxx, kxy, kyy = group_terms_reference(dx, pos[i, 1] - pos[j, 1], S[at], iS[at], hr, j > i, v, full)
            if kout.size > 0:
                kout[(3 * k) * 8 + lane] = kxx
                kout[(3 * k + 1) * 8 + lane] = kxy
                kout[(3 * k + 2) * 8 + lane] = kyy
            deep += d
        elanes[lane] += v[7]
        v[7] *= 0.5
        for a in range(8):
            acc[i, a] = v[a]
    return deep


@jit_glue
def _halved_totals(elanes, eout, deep):
    """The energy into ``eout[0]`` and the deep-overlap count returned, from the passes' lanes, which hold twice
    the energy (each pair's from its first partner, doubled) and count each pair on both sides: both halved,
    exactly."""
    eout[0] = 0.5 * lane_total(elanes)
    return deep // 2


@jit
def bubble_sums(pos, off, nbr, S, iS, X, perm, L, hr, acc, eout):
    """The sums ``acc[i] = (F, dF_i/dr_i, c_i, e_i)`` of every bubble (rows as :func:`pairpass.pull_rows`' but
    ``e_i`` the energy of the pairs where ``i`` is first), ``eout[0]`` the energy; returns the deep-overlap count.

    Full groups in vector lanes, the last partial group by the scalar twin's code.
    """
    _check(pos, off, nbr, S, iS, X, perm, acc)
    n = pos.shape[0]
    ngv = n // 8
    elanes = np.zeros(8)
    counts = np.zeros(3, np.int64)
    _group_sums8(pos, nbr, S, iS, off, np.float64(L), np.float64(hr), acc, elanes, pos, pos, ngv, np.int64(0),
                 0.0, 0.0, 0.0, 0.0, 0.0, counts, perm, X)
    deep = counts[0] + _sums_scalar(pos, off, nbr, S, iS, X, perm, L, hr, 8 * ngv, n, acc, elanes, True, np.empty(0))
    deep = _halved_totals(elanes, eout, deep)
    return deep


@jit_glue
def bubble_forces(pos, off, nbr, S, iS, X, perm, L, acc, eout, elanes, counts):
    """The force of every bubble in ``acc[i, :2]`` (the explicit step's sums; the other columns are left
    unspecified), ``eout[0]`` the energy; returns the deep-overlap count.  ``elanes`` (8,) and ``counts`` (3,)
    are work arrays.  The same bits as ``bubble_sums_reference(..., full=False)``."""
    _check(pos, off, nbr, S, iS, X, perm, acc)
    n = pos.shape[0]
    ngv = n // 8
    elanes[:] = 0.0
    _group_forces8(pos, nbr, S, iS, off, np.float64(L), 0.0, acc, elanes, pos, pos, ngv, np.int64(0),
                   0.0, 0.0, 0.0, 0.0, 0.0, counts, perm, X)
    deep = counts[0] + _sums_scalar(pos, off, nbr, S, iS, X, perm, L, 0.0, 8 * ngv, n, acc, elanes, False,
                                    np.empty(0))
    return _halved_totals(elanes, eout, deep)


@jit
def bubble_sums_reference(pos, off, nbr, S, iS, X, perm, L, hr, acc, eout, full=True):
    """Scalar twin of :func:`bubble_sums`, every bubble (the tests' bitwise reference); ``full=False``: only
    the force and the energy, as the explicit step computes them."""
    _check(pos, off, nbr, S, iS, X, perm, acc)
    elanes = np.zeros(8)
    deep = _sums_scalar(pos, off, nbr, S, iS, X, perm, L, hr, 0, pos.shape[0], acc, elanes, full, np.empty(0))
    deep = _halved_totals(elanes, eout, deep)
    return deep


@jit_glue
def bubble_step(kind, pos, off, nbr, S, iS, X, perm, L, hr, acc, eout, ref, out, nb, nw, h, rate, H, wall_dx, dgamma,
                thr2, elanes, counts):
    """One explicit (``pairpass.STEP_EULER``) or block-trapezoid (``STEP_BLOCK``) step in one pass.

    The sums of :func:`bubble_sums` and then :func:`pairpass.step_move` on
    them: new positions in ``out`` (``pos`` is left as it is), the energy in
    ``eout[0]``; returns ``(deep, bad, far)``, the deep-overlap count, the
    non-finite displacements and the bubbles past the rebuild threshold.
    The groups of bulk bubbles are moved from their sums in registers, and
    only the sums of the rest (walls, and the bulk bubbles of a group that
    holds walls) are stored, in ``acc`` (the walls' give the wall stress and
    pressure); the rows of the bubbles ``perm[:8 (nb // 8)]`` are not written,
    and the explicit step leaves columns 2-6 (the block and ``c``, which it
    does not use) at zero.
    ``elanes`` (8,) float64 and ``counts`` (3,) int64 are work arrays.  The
    same bits as :func:`bubble_step_reference`.
    """
    _check(pos, off, nbr, S, iS, X, perm, acc)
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
                      0.5 * H, dgamma, thr2, counts, perm, X)
    else:
        _group_block8(pos, nbr, S, iS, off, np.float64(L), np.float64(hr), acc, elanes, ref, out, ngv, gmove, h, rate,
                      0.5 * H, dgamma, thr2, counts, perm, X)
    deep = counts[0] + _sums_scalar(pos, off, nbr, S, iS, X, perm, L, hr, 8 * ngv, n, acc, elanes, kind != STEP_EULER,
                                    np.empty(0))
    deep = _halved_totals(elanes, eout, deep)
    bad, far = step_move_lanes(kind, acc, acc, pos, ref, out, perm, 8 * gmove, nb, nw, h, rate, H, wall_dx, dgamma,
                               thr2)
    return deep, counts[1] + bad, counts[2] + far


@jit
def bubble_step_reference(kind, pos, off, nbr, S, iS, X, perm, L, hr, acc, eout, ref, out, nb, nw, h, rate, H, wall_dx,
                          dgamma, thr2):
    """Scalar twin of :func:`bubble_step`: :func:`bubble_sums_reference`, then :func:`pairpass.step_move_reference`."""
    deep = bubble_sums_reference(pos, off, nbr, S, iS, X, perm, L, hr, acc, eout, kind != STEP_EULER)
    bad, far = step_move_reference(kind, acc, acc, pos, ref, out, nb, nw, h, rate, H, wall_dx, dgamma, thr2)
    return deep, bad, far


# --- trapezoid-jacobi: the block solve and the Jacobi sweeps in group form

@jit
def jacobi_tables(off):
    """Work arrays of the Jacobi pass for the tables ``off`` of :func:`neighbour_groups`: ``K`` (every slot's pair
    block, 3 vectors per slot) and ``gq`` (per group: the inverse block ``a00, a01, a10, a11`` and ``b = h F + h/2 c``,
    6 vectors)."""
    ng = off.size - 2
    return np.zeros(off[ng] * 24), np.zeros(ng * 48)


def _jstart_group(builder, code, mv, acca, ka, gqa, dua, nb, gmove, g):
    """IR of the Jacobi start of group ``g``: sums and pair blocks, block solve into ``gq`` and ``du``."""
    c, _, _, ii = code.sums_of(g, True, ka)
    sol = mv.solve(c)
    g6 = builder.mul(g, ir.Constant(I64, 6))
    for m in range(6):
        builder.store(sol[m], vptr(builder, gqa.data, builder.add(g6, ir.Constant(I64, m))), align=8)
    bulk = bulk_lanes(builder, ii, nb)  # walls: no iterate (they move rigidly)
    dbase = builder.ptrtoint(dua.data, I64)
    scatter(builder, builder.select(bulk, sol[6], splat(0.0)), dbase, ii, 0)
    scatter(builder, builder.select(bulk, sol[7], splat(0.0)), dbase, ii, 8)
    with builder.if_then(builder.icmp_signed(">=", g, gmove)):  # a group with walls: its sums, for sigma and P
        code.store_sums(acca, ii, c)


def _jstart_codegen(context, builder, sig, args):
    arrs = [context.make_array(ty)(context, builder, v) if isinstance(ty, types.Array) else None
            for ty, v in zip(sig.args, args)]
    posa, nbra, sa, isa, offa, _, _, acca, ela, ka, gqa, dua, _, _, _, _, cnta, perma, xa = arrs
    ngv, nb = args[12], args[13]
    code = _GroupCode(builder, posa, nbra, sa, isa, offa, perma, args[5], args[6], xa)
    mv = MoveLanes(builder, STEP_BLOCK, args[14], args[15], args[14], args[14], args[14])  # h, rate (others unused)
    gmove = builder.sdiv(nb, ir.Constant(I64, 8))
    with cgutils.for_range(builder, ngv) as loop:
        _jstart_group(builder, code, mv, acca, ka, gqa, dua, nb, gmove, loop.index)
    builder.store(builder.load(code.elanes), builder.bitcast(ela.data, V8.as_pointer()), align=8)
    builder.store(lane_count(builder, builder.load(code.deep)), builder.gep(cnta.data, [ir.Constant(I64, 0)]))
    return context.get_dummy_value()


@intrinsic
def _jacobi_start8(typingctx, pos, nbr, S, iS, off, L, hr, acc, elanes, K, gq, du, ngv, nb, h, rate, counts, perm,
                   X):
    for a, nd, dt, name in ((pos, 2, types.float64, "pos"), (nbr, 1, types.int32, "nbr"), (S, 1, types.float64, "S"),
                            (X, 1, types.float64, "X"),
                            (iS, 1, types.float64, "iS"), (off, 1, types.int64, "off"),
                            (acc, 2, types.float64, "acc"), (elanes, 1, types.float64, "elanes"),
                            (K, 1, types.float64, "K"), (gq, 1, types.float64, "gq"), (du, 2, types.float64, "du"),
                            (counts, 1, types.int64, "counts"), (perm, 1, types.int32, "perm")):
        require(a, nd, dt, name)
    return (types.void(pos, nbr, S, iS, off, L, hr, acc, elanes, K, gq, du, ngv, nb, h, rate, counts, perm, X),
            _jstart_codegen)


class _SweepCode:
    """IR of one Jacobi sweep, group by group (set up once per call)."""

    def __init__(self, builder, nbra, offa, ka, gqa, perma, nb, h):
        self.builder, self.nbra, self.offa, self.ka, self.gqa, self.nb = builder, nbra, offa, ka, gqa, nb
        self.perma = perma
        self.hh = builder.fmul(splat(0.5), broadcast(builder, h))
        self.sx = cgutils.alloca_once(builder, V8)
        self.sy = cgutils.alloca_once(builder, V8)

    def group(self, g, din, dout):
        """``out`` rows of group ``g`` from the iterate ``du`` (data pointers ``din``, ``dout``)."""
        builder, sx, sy = self.builder, self.sx, self.sy
        base = builder.ptrtoint(din, I64)
        builder.store(splat(0.0), sx)
        builder.store(splat(0.0), sy)
        lo = builder.load(builder.gep(self.offa.data, [g]))
        hi = builder.load(builder.gep(self.offa.data, [builder.add(g, ir.Constant(I64, 1))]))
        with cgutils.for_range(builder, builder.sub(hi, lo)) as inner:
            k = builder.add(lo, inner.index)
            vj = load_i32(builder, self.nbra, k)
            k3 = builder.mul(k, ir.Constant(I64, 3))
            kxx, kxy, kyy = [builder.load(vptr(builder, self.ka.data, builder.add(k3, ir.Constant(I64, m))), align=8)
                             for m in range(3)]
            ux, uy = gather_rows(builder, base, vj, 0), gather_rows(builder, base, vj, 1)
            # s += K_ij du_j as two multiply-adds per component (the twin: fma(kxx, ux, fma(kxy, uy, sx)))
            builder.store(vfma(builder, kxx, ux, vfma(builder, kxy, uy, builder.load(sx))), sx)
            builder.store(vfma(builder, kxy, ux, vfma(builder, kyy, uy, builder.load(sy))), sy)
        g6 = builder.mul(g, ir.Constant(I64, 6))
        a00, a01, a10, a11, b0, b1 = [builder.load(vptr(builder, self.gqa.data, builder.add(g6, ir.Constant(I64, m))),
                                                   align=8) for m in range(6)]
        r0 = builder.fsub(b0, builder.fmul(self.hh, builder.load(sx)))
        r1 = builder.fsub(b1, builder.fmul(self.hh, builder.load(sy)))
        u0 = builder.fadd(builder.fmul(a00, r0), builder.fmul(a01, r1))
        u1 = builder.fadd(builder.fmul(a10, r0), builder.fmul(a11, r1))
        ii = load_i32x8(builder, self.perma, g)
        bulk = bulk_lanes(builder, ii, self.nb)  # walls: no iterate
        obase = builder.ptrtoint(dout, I64)
        scatter(builder, builder.select(bulk, u0, splat(0.0)), obase, ii, 0)
        scatter(builder, builder.select(bulk, u1, splat(0.0)), obase, ii, 8)


def _jsweep_codegen(context, builder, sig, args):
    nbra, offa, ka, gqa, dia, doa = [context.make_array(ty)(context, builder, v)
                                     for ty, v in zip(sig.args[:6], args[:6])]
    perma = context.make_array(sig.args[9])(context, builder, args[9])
    code = _SweepCode(builder, nbra, offa, ka, gqa, perma, args[7], args[8])
    with cgutils.for_range(builder, args[6]) as loop:
        code.group(loop.index, dia.data, doa.data)
    return context.get_dummy_value()


@intrinsic
def _jacobi_sweep8(typingctx, nbr, off, K, gq, du, out, ngb, nb, h, perm):
    for a, nd, dt, name in ((nbr, 1, types.int32, "nbr"), (off, 1, types.int64, "off"), (K, 1, types.float64, "K"),
                            (gq, 1, types.float64, "gq"), (du, 2, types.float64, "du"),
                            (out, 2, types.float64, "out"), (perm, 1, types.int32, "perm")):
        require(a, nd, dt, name)
    return types.void(nbr, off, K, gq, du, out, ngb, nb, h, perm), _jsweep_codegen


@jit_glue
def _check_jacobi(pos, off, K, gq, du, nb):
    ng = off.size - 2
    if K.size != off[ng] * 24 or gq.size != ng * 48 or du.shape[0] != pos.shape[0] or du.shape[1] != 2 \
            or nb < 0 or nb > pos.shape[0]:
        raise ValueError("bubblepass: use the work arrays of jacobi_tables and (n, 2) iterates")


@jit
def _jstart_scalar(acc, gq, du, perm, lo, hi, nb, h, rate):
    """Block solve of the bubbles of lanes ``lo .. hi-1`` (their sums in ``acc``) into ``gq`` and ``du``, in
    scalar."""
    hh = 0.5 * h
    for p in range(lo, hi):
        i = perm[p]
        g, lane = p // 8, p % 8
        a00, a01, a10, a11, u0, u1 = block_solve(acc, i, h, hh, rate)
        vals = (a00, a01, a10, a11, h * acc[i, 0] + hh * acc[i, 5], h * acc[i, 1] + hh * acc[i, 6])
        for m in range(6):
            gq[(6 * g + m) * 8 + lane] = vals[m]
        du[i, 0] = u0 if i < nb else 0.0
        du[i, 1] = u1 if i < nb else 0.0


@jit
def jacobi_start(pos, off, nbr, S, iS, X, perm, L, hr, acc, eout, K, gq, du, nb, h, rate, elanes, counts):
    """The force pass of ``trapezoid-jacobi`` in group form, and the start of its sweeps.

    The sums of :func:`bubble_sums` (stored in ``acc`` only for the groups that
    hold walls, and for the last partial group), each slot's pair block into
    ``K``, and for every bubble the block solve of :func:`pairpass.block_solve`:
    the inverse block and ``b = h F + h/2 c`` into ``gq``, the block-trapezoid
    displacement into ``du`` (zero for the walls).  ``eout[0]``: the energy;
    returns the deep-overlap count.  ``elanes`` (8,), ``counts`` (3,): work arrays.
    """
    _check(pos, off, nbr, S, iS, X, perm, acc)
    _check_jacobi(pos, off, K, gq, du, nb)
    n = pos.shape[0]
    ngv = n // 8
    elanes[:] = 0.0
    h, rate = np.float64(h), np.float64(rate)
    _jacobi_start8(pos, nbr, S, iS, off, np.float64(L), np.float64(hr), acc, elanes, K, gq, du, ngv, np.int64(nb),
                   h, rate, counts, perm, X)
    deep = counts[0] + _sums_scalar(pos, off, nbr, S, iS, X, perm, L, hr, 8 * ngv, n, acc, elanes, True, K)
    _jstart_scalar(acc, gq, du, perm, 8 * ngv, n, nb, h, rate)
    deep = _halved_totals(elanes, eout, deep)
    return deep


@jit
def _jsweep_scalar(off, nbr, perm, K, gq, du, out, lo, hi, h):
    """Jacobi sweep of the bulk bubbles of lanes ``lo .. hi-1`` in scalar: the operations of one lane of the
    vector sweep."""
    hh = 0.5 * h
    for p in range(lo, hi):
        i = perm[p]
        g, lane = p // 8, p % 8
        sx = 0.0
        sy = 0.0
        for k in range(off[g], off[g + 1]):
            j = nbr[k * 8 + lane]
            kxx, kxy, kyy = K[(3 * k) * 8 + lane], K[(3 * k + 1) * 8 + lane], K[(3 * k + 2) * 8 + lane]
            sx = fma(kxx, du[j, 0], fma(kxy, du[j, 1], sx))
            sy = fma(kxy, du[j, 0], fma(kyy, du[j, 1], sy))
        at = 48 * g + lane
        r0 = gq[at + 32] - hh * sx
        r1 = gq[at + 40] - hh * sy
        out[i, 0] = gq[at] * r0 + gq[at + 8] * r1
        out[i, 1] = gq[at + 16] * r0 + gq[at + 24] * r1


@jit
def jacobi_sweep(off, nbr, perm, K, gq, du, out, nb, h):
    """One block-Jacobi sweep towards the full trapezoid system, in group form (:func:`pairpass.jacobi_rows`).

    ``out_i = A_i (b_i - h/2 sum_j K_ij du_j)`` for the bulk bubbles, with
    ``A_i, b_i`` from ``gq`` and the pair blocks from ``K`` (both from
    :func:`jacobi_start`); the walls' rows of ``out`` are left as they are
    (zeros: walls have no iterate).  Each bubble's sum runs over its slots in
    order; the same bits as :func:`jacobi_sweep_reference`.
    """
    n = du.shape[0]
    ng = off.size - 2
    if off[ng + 1] != n or nbr.size != (off[ng] + 1) * 8 or K.size != off[ng] * 24 or gq.size != ng * 48 \
            or perm.size != n or du.shape[1] != 2 or out.shape[0] != n or out.shape[1] != 2 or nb < 0 or nb > n:
        raise ValueError("jacobi_sweep: use the tables of neighbour_groups and jacobi_start, (n, 2) iterates")
    ngv = n // 8
    ngb = min(ngv, (nb + 7) // 8)
    _jacobi_sweep8(nbr, off, K, gq, du, out, ngb, np.int64(nb), np.float64(h), perm)
    _jsweep_scalar(off, nbr, perm, K, gq, du, out, 8 * ngb, nb, h)


@jit
def jacobi_start_reference(pos, off, nbr, S, iS, X, perm, L, hr, acc, eout, K, gq, du, nb, h, rate):
    """Scalar twin of :func:`jacobi_start` (every bubble's sums are stored in ``acc``)."""
    _check(pos, off, nbr, S, iS, X, perm, acc)
    _check_jacobi(pos, off, K, gq, du, nb)
    elanes = np.zeros(8)
    deep = _sums_scalar(pos, off, nbr, S, iS, X, perm, L, hr, 0, pos.shape[0], acc, elanes, True, K)
    _jstart_scalar(acc, gq, du, perm, 0, pos.shape[0], nb, h, rate)
    deep = _halved_totals(elanes, eout, deep)
    return deep


@jit
def jacobi_sweep_reference(off, nbr, perm, K, gq, du, out, nb, h):
    """Scalar twin of :func:`jacobi_sweep`."""
    _jsweep_scalar(off, nbr, perm, K, gq, du, out, 0, nb, h)


# --- trapezoid-jacobi in one pipelined pass: start, sweeps and move, each a fixed number of groups behind

@jit
def group_lag(off, nbr, perm, nb):
    """The largest distance, in groups, between two bulk bubbles that are neighbours (the pipeline's lag)."""
    n = perm.size
    where = np.empty(n, np.int64)  # the group of each bubble
    for p in range(n):
        where[perm[p]] = p // 8
    lag = 0
    ng = off.size - 2
    for g in range(ng):
        for k in range(off[g], off[g + 1]):
            for lane in range(8):
                p = 8 * g + lane
                j = nbr[k * 8 + lane]
                if p < n and perm[p] < nb and j < nb:
                    lag = max(lag, abs(where[j] - g))
    return lag


def _jpipe_codegen(context, builder, sig, args):
    arrs = [context.make_array(ty)(context, builder, v) if isinstance(ty, types.Array) else None
            for ty, v in zip(sig.args, args)]
    (posa, nbra, sa, isa, offa, _, _, acca, ela, ka, gqa, dua, du2a, refa, outa, _, _, _, _, _, _, _, _, _,
     cnta, perma, xa) = arrs
    ngv, nb, h, rate, halfH, dgamma, thr2, sweeps, lag = args[15:24]
    one = ir.Constant(I64, 1)
    code = _GroupCode(builder, posa, nbra, sa, isa, offa, perma, args[5], args[6], xa)
    solver = MoveLanes(builder, STEP_BLOCK, h, rate, h, h, h)
    mv = MoveLanes(builder, STEP_AFFINE, h, rate, halfH, dgamma, thr2)
    sweep = _SweepCode(builder, nbra, offa, ka, gqa, perma, nb, h)
    pbase, rbase, obase = [builder.ptrtoint(a.data, I64) for a in (posa, refa, outa)]
    gmove = builder.sdiv(nb, ir.Constant(I64, 8))
    ngb = builder.select(builder.icmp_signed("<", ngv, builder.sdiv(builder.add(nb, ir.Constant(I64, 7)),
                                                                     ir.Constant(I64, 8))),
                         ngv, builder.sdiv(builder.add(nb, ir.Constant(I64, 7)), ir.Constant(I64, 8)))
    vi64 = ir.VectorType(I64, 8)
    bad = cgutils.alloca_once_value(builder, ir.Constant(vi64, [0] * 8))
    far = cgutils.alloca_once_value(builder, ir.Constant(vi64, [0] * 8))
    final = builder.select(builder.icmp_signed("==", builder.srem(sweeps, ir.Constant(I64, 2)), one), du2a.data,
                           dua.data)
    span = builder.add(ngv, builder.mul(sweeps, lag))

    def in_range(g, hi):
        return builder.and_(builder.icmp_signed(">=", g, ir.Constant(I64, 0)), builder.icmp_signed("<", g, hi))

    with cgutils.for_range(builder, span) as loop:
        t = loop.index
        with builder.if_then(builder.icmp_signed("<", t, ngv)):
            _jstart_group(builder, code, solver, acca, ka, gqa, dua, nb, gmove, t)
        with cgutils.for_range(builder, sweeps) as sl:  # sweep k + 1, lag (k + 1) groups behind; in order of k
            k = sl.index
            g = builder.sub(t, builder.mul(builder.add(k, one), lag))
            odd = builder.icmp_signed("==", builder.srem(k, ir.Constant(I64, 2)), ir.Constant(I64, 0))
            with builder.if_then(in_range(g, ngb)):
                sweep.group(g, builder.select(odd, dua.data, du2a.data), builder.select(odd, du2a.data, dua.data))
        g = builder.sub(t, builder.mul(sweeps, lag))
        with builder.if_then(in_range(g, gmove)):  # the move of a group of bulk bubbles, its iterate final
            ii = load_i32x8(builder, perma, g)
            x, y = gather(builder, pbase, ii, 0), gather(builder, pbase, ii, 8)
            fbase = builder.ptrtoint(final, I64)
            d = mv.displace(x, y, du=(gather(builder, fbase, ii, 0), gather(builder, fbase, ii, 8)))
            _move_lanes(builder, mv, ii, x, y, d, obase, rbase, bad, far)
    builder.store(builder.load(code.elanes), builder.bitcast(ela.data, V8.as_pointer()), align=8)
    for slot, val in enumerate((builder.load(code.deep), builder.load(bad), builder.load(far))):
        builder.store(lane_count(builder, val), builder.gep(cnta.data, [ir.Constant(I64, slot)]))
    return context.get_dummy_value()


@intrinsic
def _jacobi_pipe8(typingctx, pos, nbr, S, iS, off, L, hr, acc, elanes, K, gq, du, du2, ref, out, ngv, nb, h, rate,
                  halfH, dgamma, thr2, sweeps, lag, counts, perm, X):
    for a, nd, dt, name in ((pos, 2, types.float64, "pos"), (nbr, 1, types.int32, "nbr"), (S, 1, types.float64, "S"),
                            (X, 1, types.float64, "X"),
                            (iS, 1, types.float64, "iS"), (off, 1, types.int64, "off"),
                            (acc, 2, types.float64, "acc"), (elanes, 1, types.float64, "elanes"),
                            (K, 1, types.float64, "K"), (gq, 1, types.float64, "gq"), (du, 2, types.float64, "du"),
                            (du2, 2, types.float64, "du2"), (ref, 2, types.float64, "ref"),
                            (out, 2, types.float64, "out"), (counts, 1, types.int64, "counts"),
                            (perm, 1, types.int32, "perm")):
        require(a, nd, dt, name)
    sig = types.void(pos, nbr, S, iS, off, L, hr, acc, elanes, K, gq, du, du2, ref, out, ngv, nb, h, rate, halfH,
                     dgamma, thr2, sweeps, lag, counts, perm, X)
    return sig, _jpipe_codegen


@jit_glue
def jacobi_step(pos, off, nbr, S, iS, X, perm, L, hr, acc, eout, K, gq, du, du2, ref, out, nb, nw, h, rate, H, wall_dx,
                dgamma, thr2, sweeps, lag, elanes, counts):
    """One ``trapezoid-jacobi`` step in a single pass: :func:`jacobi_start`, ``sweeps`` times
    :func:`jacobi_sweep`, and :func:`pairpass.step_move` on the last iterate, pipelined.

    Group ``t``'s start, sweep ``k`` of group ``t - k lag`` and the move of
    group ``t - sweeps lag`` run in the same iteration, in that order; with
    ``lag`` at least :func:`group_lag` (no bulk bubble has a bulk neighbour
    more than ``lag`` groups away), every stage finds the iterates it needs
    already written and not yet overwritten, so the result is that of the
    passes one after the other, bit for bit, while the pair blocks, the
    solves and the iterates of the groups in flight stay in cache.  New
    positions go to ``out``; ``du`` and ``du2`` are the two iterate buffers
    (zero wall rows).  Returns ``(deep, bad, far)`` as :func:`bubble_step`.
    Where the last partial group holds bulk bubbles (tiny systems) the
    passes run one after the other.
    """
    _check(pos, off, nbr, S, iS, X, perm, acc)
    _check_jacobi(pos, off, K, gq, du, nb)
    n = pos.shape[0]
    if du2.shape[0] != n or du2.shape[1] != 2 or ref.shape[0] != n or out.shape[0] != n or nb + 2 * nw != n \
            or sweeps < 0 or lag < 0 or elanes.size != 8 or counts.size < 3:
        raise ValueError("jacobi_step: (n, 2) iterates, ref and out, nb + 2 nw = n, sweeps and lag >= 0")
    ngv = n // 8
    h, rate, dgamma, thr2 = np.float64(h), np.float64(rate), np.float64(dgamma), np.float64(thr2)
    final = du2 if sweeps % 2 == 1 else du
    if 8 * ngv < nb:
        deep = jacobi_start(pos, off, nbr, S, iS, X, perm, L, hr, acc, eout, K, gq, du, nb, h, rate, elanes, counts)
        for k in range(sweeps):
            if k % 2 == 0:
                jacobi_sweep(off, nbr, perm, K, gq, du, du2, nb, h)
            else:
                jacobi_sweep(off, nbr, perm, K, gq, du2, du, nb, h)
        bad, far = step_move(STEP_AFFINE, acc, final, pos, ref, out, nb, nw, h, rate, H, wall_dx, dgamma, thr2)
        return deep, bad, far
    elanes[:] = 0.0
    _jacobi_pipe8(pos, nbr, S, iS, off, np.float64(L), np.float64(hr), acc, elanes, K, gq, du, du2, ref, out, ngv,
                  np.int64(nb), h, rate, 0.5 * H, dgamma, thr2, np.int64(sweeps), np.int64(lag), counts, perm, X)
    deep = counts[0] + _sums_scalar(pos, off, nbr, S, iS, X, perm, L, hr, 8 * ngv, n, acc, elanes, True, K)  # walls
    deep = _halved_totals(elanes, eout, deep)
    gmove = nb // 8
    bad, far = step_move_lanes(STEP_AFFINE, acc, final, pos, ref, out, perm, 8 * gmove, nb, nw, h, rate, H, wall_dx,
                               dgamma, thr2)
    return deep, counts[1] + bad, counts[2] + far
