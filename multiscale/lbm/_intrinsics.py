"""Compile-time helpers of the LBM kernels: a software prefetch that numba does not expose.

The odd in-place step of :mod:`multiscale.lbm._kernels` (like the two-array pull step before it)
reads each node's 19 populations from up to three planes of the lattice; in float64, presumably,
the out-of-order core does not look far enough ahead to hide the misses of the leading plane, and
the hardware prefetchers lose the nine row streams of the compressed (fluid-only) storage at every
4 KiB page. Asking, 64 nodes ahead, for the lines of the node that link 8 will first read removes
most of that wait: 1.29-2.16x in float64 on the pull step (the 128^3 packing and the demo's and the
paper's DEM cells; ``benchmarks/bench_lbm_prefetch.py`` up to commit d152ded). On the odd
in-place step it gains 1.16-1.30x at 128^3 (halfway and sub-voxel walls, 1 and 2 threads) and
0.97-1.04x on the DEM cells, which the single array's rows now mostly find in cache
(``benchmarks/bench_lbm_inplace.py``).
"""

from llvmlite import ir
from numba.core import cgutils, types
from numba.extending import intrinsic

__all__ = ["prefetch_at", "prefetch_at_float64", "prefetch_row"]

_LINE = 64  # bytes per cache line on x86-64 and most AArch64 cores


def _request(builder, pointer) -> None:
    """Emit ``llvm.prefetch`` of the line at ``pointer``: read, keep in all levels, data cache."""
    byte = ir.IntType(8).as_pointer()
    int32 = ir.IntType(32)
    fn = cgutils.get_or_insert_function(
        builder.module, ir.FunctionType(ir.VoidType(), [byte, int32, int32, int32]), "llvm.prefetch.p0i8")
    builder.call(fn, [builder.bitcast(pointer, byte), int32(0), int32(3), int32(1)])


@intrinsic
def prefetch_row(typingctx, array, row):  # pragma: no cover - runs inside the compiler
    """``prefetch_row(h, i)``: ask for the cache lines of row ``i`` of the C-contiguous 2-D array
    ``h`` (``llvm.prefetch``: read, keep in all levels, data cache), if ``h`` holds 64-bit
    floats; no code otherwise. Rows of up to 193 bytes (24 values) are covered whole, the
    152 bytes of a D3Q19 row among them; of a longer row, its first 192 bytes and its last line.

    A prefetch never faults and changes no value, so the kernel computes the same bits with or
    without it. float32 rows are left alone: a float32 prefetch made the step 0.92-0.95x as fast
    on the demo's DEM cells (48^3) and 1.04-1.11x on the 128^3 packing.
    """
    if not (isinstance(array, types.Array) and array.ndim == 2 and array.layout == "C"
            and isinstance(row, types.Integer)):
        return None
    sig = types.void(array, row)

    def codegen(context, builder, signature, args):
        aryty, rowty = signature.args
        if aryty.dtype != types.float64:
            return context.get_dummy_value()
        ary = context.make_array(aryty)(context, builder, args[0])
        i = context.cast(builder, args[1], rowty, types.intp)
        ptr = cgutils.get_item_pointer2(context, builder, data=ary.data,
                                        shape=cgutils.unpack_tuple(builder, ary.shape),
                                        strides=cgutils.unpack_tuple(builder, ary.strides),
                                        layout=aryty.layout, inds=[i, context.get_constant(types.intp, 0)],
                                        wraparound=False)
        base = builder.bitcast(ptr, ir.IntType(8).as_pointer())
        width = builder.extract_value(ary.shape, 1)
        last = builder.sub(builder.mul(width, context.get_constant(types.intp, 8)),
                           context.get_constant(types.intp, 1))
        # the lines of bytes 0, 64, 128 and the row's last byte: a 152-byte row spans 3 or 4 lines;
        # a second request for a line costs one instruction
        for offset in [context.get_constant(types.intp, k * _LINE) for k in range(3)] + [last]:
            _request(builder, builder.gep(base, [offset]))
        return context.get_dummy_value()

    return sig, codegen


def _line_request(context, builder, aryty, indexty, ary_value, index_value):
    """Emit a prefetch of the line of element ``index`` of a 1-D array."""
    ary = context.make_array(aryty)(context, builder, ary_value)
    i = context.cast(builder, index_value, indexty, types.intp)
    _request(builder, builder.gep(ary.data, [i]))


def _prefetch_at(float64_only: bool):
    def typer(typingctx, array, index):
        if not (isinstance(array, types.Array) and array.ndim == 1 and isinstance(index, types.Integer)):
            return None

        def codegen(context, builder, signature, args):
            if not float64_only or signature.args[0].dtype == types.float64:
                _line_request(context, builder, *signature.args, *args)
            return context.get_dummy_value()

        return types.void(array, index), codegen

    return typer


#: ``prefetch_at(a, i)``: ask for the cache line that holds element ``i`` of the 1-D array ``a``,
#: whatever its type. The odd step of the blocked layout (:mod:`multiscale.lbm._kernels`) reads
#: each population of a node from its own line, so it asks for one line per link. A prefetch never
#: faults and changes no value.
prefetch_at = intrinsic(_prefetch_at(False))
#: ``prefetch_at_float64(a, i)``: :data:`prefetch_at` if ``a`` holds 64-bit floats, no code
#: otherwise. On the 128^3 packing (one and two threads), the odd step asking for all 18 links'
#: lines against the 5 leading ones ran 1.07-1.6x as fast in float64, 0.84-0.98x in float32.
prefetch_at_float64 = intrinsic(_prefetch_at(True))
