"""The vector candidate test of the 2-D list build: :func:`simcore.cells._run` eight candidates at a time.

``build_pairs_lanes`` is :func:`simcore.cells.build_pairs` with this test; the
list is the same, pair for pair and in the same order.
"""
from __future__ import annotations

import collections

from llvmlite import ir
from numba.core import cgutils, types
from numba.extending import intrinsic

from ..cells import pairs_2d_with
from ..config import jit
from .lanes import I32, I64, V8, VB, VI64, broadcast, require, splat

#: selects :func:`run` in :func:`simcore.cells.pairs_2d_with`
LaneCandidates = collections.namedtuple("LaneCandidates", ["width"])


@jit
def build_pairs_lanes(pos, radius, L, skin, exclude_group):
    """:func:`simcore.cells.build_pairs` with the candidates tested in vector lanes."""
    return pairs_2d_with(LaneCandidates(8), pos, radius, L, skin, exclude_group)


@intrinsic
def _candidates8(typingctx, i, xi, yi, ri, gi, lo, hi, member, sx, sy, sr, sg, L, invL, pi, pj, m):
    """Vector body of :func:`run`: eight candidates per vector, accepted ones compress-stored in order."""
    for a, name in ((member, "member"), (sg, "sg"), (pi, "pi"), (pj, "pj")):
        require(a, 1, types.int64, name)
    for a, name in ((sx, "sx"), (sy, "sy"), (sr, "sr")):
        require(a, 1, types.float64, name)
    sig = types.int64(i, xi, yi, ri, gi, lo, hi, member, sx, sy, sr, sg, L, invL, pi, pj, m)

    def codegen(context, builder, sig, args):
        i, xi, yi, ri, gi, lo, hi = args[:7]
        ma, xa, ya, ra, ga = [context.make_array(t)(context, builder, v) for t, v in zip(sig.args[7:12], args[7:12])]
        pia, pja = [context.make_array(t)(context, builder, v) for t, v in zip(sig.args[14:16], args[14:16])]
        mod = builder.module
        load_d = cgutils.get_or_insert_function(mod, ir.FunctionType(V8, [V8.as_pointer(), I32, VB, V8]),
                                                "llvm.masked.load.v8f64.p0")
        load_i = cgutils.get_or_insert_function(mod, ir.FunctionType(VI64, [VI64.as_pointer(), I32, VB, VI64]),
                                                "llvm.masked.load.v8i64.p0")
        compress = cgutils.get_or_insert_function(mod, ir.FunctionType(ir.VoidType(), [VI64, I64.as_pointer(), VB]),
                                                  "llvm.masked.compressstore.v8i64")
        floor = cgutils.get_or_insert_function(mod, ir.FunctionType(V8, [V8]), "llvm.floor.v8f64")
        ctpop = cgutils.get_or_insert_function(mod, ir.FunctionType(ir.IntType(8), [ir.IntType(8)]), "llvm.ctpop.i8")
        vxi, vyi, vri, vL, vinvL = [broadcast(builder, x) for x in (xi, yi, ri, args[12], args[13])]

        def splat_i(x):
            v = builder.insert_element(ir.Constant(VI64, ir.Undefined), x, ir.Constant(I32, 0))
            return builder.shuffle_vector(v, v, ir.Constant(ir.VectorType(I32, 8), [0] * 8))

        vi, vgi = splat_i(i), splat_i(gi)
        lane = ir.Constant(VI64, list(range(8)))
        mptr = cgutils.alloca_once_value(builder, args[16])
        nit = builder.sdiv(builder.add(builder.sub(hi, lo), ir.Constant(I64, 7)), ir.Constant(I64, 8))
        with cgutils.for_range(builder, nit) as loop:
            k = builder.add(lo, builder.mul(loop.index, ir.Constant(I64, 8)))
            live = builder.icmp_signed("<", lane, splat_i(builder.sub(hi, k)))  # the run's last vector is partial

            def ld(arr, fn, ty):
                p = builder.bitcast(builder.gep(arr.data, [k]), ty.as_pointer())
                return builder.call(fn, [p, ir.Constant(I32, 8), live, ir.Constant(ty, None)])

            j = ld(ma, load_i, VI64)
            # the operations of _run, lane by lane
            u = builder.fsub(vxi, ld(xa, load_d, V8))
            u = builder.fsub(u, builder.fmul(vL, builder.call(floor, [builder.fadd(builder.fmul(u, vinvL), splat(0.5))])))
            v = builder.fsub(vyi, ld(ya, load_d, V8))
            cut = builder.fadd(vri, ld(ra, load_d, V8))
            near = builder.fcmp_ordered("<", builder.fadd(builder.fmul(u, u), builder.fmul(v, v)), builder.fmul(cut, cut))
            free = builder.icmp_signed("==", builder.and_(vgi, ld(ga, load_i, VI64)), ir.Constant(VI64, [0] * 8))
            ok = builder.and_(builder.and_(builder.and_(builder.icmp_signed(">", j, vi), free), near), live)
            mm = builder.load(mptr)
            builder.store(vi, builder.bitcast(builder.gep(pia.data, [mm]), VI64.as_pointer()), align=8)
            builder.call(compress, [j, builder.gep(pja.data, [mm]), ok])
            cnt = builder.zext(builder.call(ctpop, [builder.bitcast(ok, ir.IntType(8))]), I64)
            builder.store(builder.add(mm, cnt), mptr)
        return builder.load(mptr)

    return sig, codegen


@jit
def run(i, xi, yi, ri, gi, lo, hi, member, sx, sy, sr, sg, L, invL, pi, pj, m):
    """:func:`simcore.cells._run` in vector lanes; writes up to 8 entries past the returned count (the buffers must hold them)."""
    return _candidates8(i, xi, yi, ri, gi, lo, hi, member, sx, sy, sr, sg, L, invL, pi, pj, m)
