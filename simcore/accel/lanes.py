"""Portable LLVM vector IR for the numba intrinsics of the hot loops (pairpass.py, bubblepass.py, cells8.py).

Building blocks only: vector types, splats and shuffles, gathers of the rows
of an (n, 2) array, the 8 x 8 transpose, a segment-sum loop, and the
typing-time check that an intrinsic's array arguments are what its raw
memory accesses assume.  Nothing here is target-specific: LLVM lowers it to
AVX-512, AVX2, SSE or NEON as the host allows.
"""
from __future__ import annotations

from llvmlite import ir
from numba.core import cgutils, types
from numba.extending import intrinsic

D = ir.DoubleType()
V8 = ir.VectorType(D, 8)
F8 = ir.VectorType(ir.FloatType(), 8)
I64 = ir.IntType(64)
I32 = ir.IntType(32)


def require(ty, ndim, dtype, name):
    """Typing-time check for the intrinsics: they read raw memory, so only C-contiguous arrays of the exact dtype."""
    from numba.core.errors import TypingError

    if not (isinstance(ty, types.Array) and ty.ndim == ndim and ty.dtype == dtype and ty.layout == "C"):
        raise TypingError(f"vector intrinsic: {name} must be a C-contiguous {ndim}-d {dtype} array, got {ty}")


def vptr(builder, base, index):
    """Pointer to the 8 doubles starting at element ``8 * index`` of ``base``."""
    return builder.bitcast(builder.gep(base, [builder.mul(index, ir.Constant(I64, 8))]), V8.as_pointer())


def splat(value):
    return ir.Constant(V8, [value] * 8)


def shuffle(builder, a, b, mask):
    return builder.shuffle_vector(a, b, ir.Constant(ir.VectorType(I32, 8), mask))


def _row_ptrs(builder, base_int, index, offset):
    vi64 = ir.VectorType(I64, 8)
    b = builder.insert_element(ir.Constant(vi64, ir.Undefined), base_int, ir.Constant(I32, 0))
    b = shuffle(builder, b, b, [0] * 8)
    addr = builder.add(builder.add(b, builder.mul(index, ir.Constant(vi64, [16] * 8))), ir.Constant(vi64, [offset] * 8))
    return builder.inttoptr(addr, ir.VectorType(ir.PointerType(), 8))


def _gather_ptrs(builder, ptrs):
    """``<8 x double>`` loaded from the ``<8 x ptr>`` ``ptrs`` (``llvm.masked.gather``, every lane on)."""
    fn = cgutils.get_or_insert_function(
        builder.module, ir.FunctionType(V8, [ptrs.type, I32, ir.VectorType(ir.IntType(1), 8), V8]),
        "llvm.masked.gather.v8f64.v8p0")
    return builder.call(fn, [ptrs, ir.Constant(I32, 8), ir.Constant(ir.VectorType(ir.IntType(1), 8), [1] * 8),
                             ir.Constant(V8, ir.Undefined)])


def gather(builder, base_int, index, offset):
    """``<8 x double>`` loaded from ``base + 16 index + offset`` (rows of a (n, 2) float64 array)."""
    return _gather_ptrs(builder, _row_ptrs(builder, base_int, index, offset))


def _vgep(builder, base_int, index32, column):
    """``<8 x ptr>`` to ``base + 8 (2 index + column)`` for ``<8 x i32>`` indices: a vector getelementptr, which
    x86 lowers into the gather's own addressing (32-bit indices, scale 8), with no vector integer arithmetic
    but the doubling of the index (llvmlite's builder has no vector GEP, so the instruction is made here)."""
    # llvmlite internals (GEPInstr made by hand, IRBuilder._insert), written against llvmlite 0.50: every
    # group kernel compiles through here, so a change in them fails the test suite at its first compile
    from llvmlite.ir import instructions

    base = builder.inttoptr(builder.add(base_int, ir.Constant(I64, 8 * column)), ir.PointerType())
    idx = builder.shl(index32, ir.Constant(ir.VectorType(I32, 8), [1] * 8), flags=("nsw",))
    gep = instructions.GEPInstr.__new__(instructions.GEPInstr)
    instructions.Instruction.__init__(gep, builder.block, ir.VectorType(ir.PointerType(), 8), "getelementptr",
                                      [base, idx], name="")
    gep.pointer, gep.indices, gep.inbounds, gep.source_etype = base, [idx], True, D
    builder._insert(gep)
    return gep


def gather_rows(builder, base_int, index32, column):
    """``<8 x double>`` of column ``column`` of the rows ``index32`` (``<8 x i32>``) of a C-contiguous (n, 2)
    float64 array at ``base_int``: :func:`gather` with the addressing left to the gather instruction."""
    return _gather_ptrs(builder, _vgep(builder, base_int, index32, column))


def scatter(builder, value, base_int, index, offset):
    """Store the lanes of ``value`` at ``base + 16 index + offset`` (rows of a (n, 2) float64 array; lanes in
    order, so a repeated index keeps the last lane's value)."""
    ptrs = _row_ptrs(builder, base_int, index, offset)
    fn = cgutils.get_or_insert_function(
        builder.module, ir.FunctionType(ir.VoidType(), [V8, ptrs.type, I32, ir.VectorType(ir.IntType(1), 8)]),
        "llvm.masked.scatter.v8f64.v8p0")
    builder.call(fn, [value, ptrs, ir.Constant(I32, 8), ir.Constant(ir.VectorType(ir.IntType(1), 8), [1] * 8)])


def segment_sum(builder, lo, hi, vtype, term, name):
    """IR of ``acc = 0; for s in range(lo, hi): acc += term(s)`` for a vector ``acc``; returns ``acc``."""
    pre = builder.block
    hdr = builder.append_basic_block(name + ".hdr")
    body = builder.append_basic_block(name + ".body")
    done = builder.append_basic_block(name + ".done")
    builder.branch(hdr)
    builder.position_at_end(hdr)
    s = builder.phi(I64)
    acc = builder.phi(vtype)
    s.add_incoming(lo, pre)
    acc.add_incoming(ir.Constant(vtype, [0.0] * vtype.count), pre)
    builder.cbranch(builder.icmp_signed("<", s, hi), body, done)
    builder.position_at_end(body)
    nxt = builder.fadd(acc, term(s))
    s.add_incoming(builder.add(s, ir.Constant(I64, 1)), builder.block)
    acc.add_incoming(nxt, builder.block)
    builder.branch(hdr)
    builder.position_at_end(done)
    return acc


def vfma(builder, a, b, c):
    """``a * b + c`` in each lane with one rounding (``llvm.fma.v8f64``): the IEEE fused multiply-add, so the same
    bits on any target (a machine without FMA units gets libm's exact software fma)."""
    fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(V8, [V8, V8, V8]), "llvm.fma.v8f64")
    return builder.call(fn, [a, b, c])


@intrinsic
def fma(typingctx, a, b, c):
    """Scalar ``a * b + c`` with one rounding (``llvm.fma.f64``), for the scalar twins of code using :func:`vfma`."""
    for x in (a, b, c):
        if x != types.float64:
            from numba.core.errors import TypingError

            raise TypingError(f"fma: float64 arguments only, got {x}")

    def codegen(context, builder, sig, args):
        fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(D, [D, D, D]), "llvm.fma.f64")
        return builder.call(fn, list(args))

    return types.float64(a, b, c), codegen


def broadcast(builder, x):
    v = builder.insert_element(ir.Constant(V8, ir.Undefined), x, ir.Constant(I32, 0))
    return shuffle(builder, v, v, [0] * 8)


def transpose8(builder, q):
    """8 x 8 in-register transpose of the vectors ``q[0..7]`` (its own inverse): element k of result m is q[k][m]."""
    tt = [None] * 8
    for k in (0, 2, 4, 6):
        tt[k] = shuffle(builder, q[k], q[k + 1], [0, 8, 2, 10, 4, 12, 6, 14])
        tt[k + 1] = shuffle(builder, q[k], q[k + 1], [1, 9, 3, 11, 5, 13, 7, 15])
    u = [None] * 8
    for k in (0, 1, 4, 5):
        u[k] = shuffle(builder, tt[k], tt[k + 2], [0, 1, 8, 9, 4, 5, 12, 13])
        u[k + 2] = shuffle(builder, tt[k], tt[k + 2], [2, 3, 10, 11, 6, 7, 14, 15])
    out = [None] * 8
    for k in range(4):
        out[k] = shuffle(builder, u[k], u[k + 4], [0, 1, 2, 3, 8, 9, 10, 11])
        out[k + 4] = shuffle(builder, u[k], u[k + 4], [4, 5, 6, 7, 12, 13, 14, 15])
    return out


V4 = ir.VectorType(D, 4)
V2 = ir.VectorType(D, 2)
VI64 = ir.VectorType(I64, 8)
VB = ir.VectorType(ir.IntType(1), 8)


def shuffle4(builder, a, b, mask):
    return builder.shuffle_vector(a, b, ir.Constant(ir.VectorType(I32, 4), mask))


def deinterleave(builder, ptr2, b):
    """x and y of bubbles ``8b..8b+7`` of a C-contiguous (n, 2) float64 array."""
    p0 = builder.load(vptr(builder, ptr2, builder.mul(b, ir.Constant(I64, 2))), align=8)
    p1 = builder.load(vptr(builder, ptr2, builder.add(builder.mul(b, ir.Constant(I64, 2)), ir.Constant(I64, 1))),
                      align=8)
    return (shuffle(builder, p0, p1, [0, 2, 4, 6, 8, 10, 12, 14]),
            shuffle(builder, p0, p1, [1, 3, 5, 7, 9, 11, 13, 15]))


def interleave(builder, ptr2, b, x, y):
    """Store the x and y lanes of bubbles ``8b..8b+7`` into a C-contiguous (n, 2) float64 array (the inverse
    of :func:`deinterleave`)."""
    o2 = builder.mul(b, ir.Constant(I64, 2))
    builder.store(shuffle(builder, x, y, [0, 8, 1, 9, 2, 10, 3, 11]), vptr(builder, ptr2, o2), align=8)
    builder.store(shuffle(builder, x, y, [4, 12, 5, 13, 6, 14, 7, 15]),
                  vptr(builder, ptr2, builder.add(o2, ir.Constant(I64, 1))), align=8)
