"""Elementary functions for the compiled kernels: sin/cos and log written out in arithmetic.

``math.sin``, ``math.cos`` and ``math.log`` compile to calls into the C library, which stop a loop
over robots from being vectorised; the disturbance sinusoids, the references and the sensor noise
evaluate several of them per robot and RK4 stage. These versions are branch-free arithmetic (the
branches are selects), so that a loop over a block of robots vectorises, and they give the same
bits in a vectorised loop as in a scalar one (no fused multiply-adds: numba compiles without
fastmath), so a batch of N and N single environments stay bit-identical. Each is compiled once,
as a function of its own; LLVM inlines it into the loops that call it (the tuned pipeline,
:mod:`mecanum_env._jit_tuned`).

Accuracy (tested against ``math``): sin/cos within 2 ulp for |x| < 2^30 (Cephes' Cody-Waite
reduction; beyond, the reduction loses precision, as Cephes' ``lossth``), log within 1 ulp for
normal x > 0 (fdlibm's e_log.c; x <= 0, subnormals, inf and NaN are not handled: the kernels only
take logarithms of numbers in (0, 1]).
"""

from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

from .jit import kernel

__all__ = ["BLOCK", "SIN_COS_MAX", "at_most_block", "load_rows", "log_pos", "sin_cos"]

#: Robots per block of the compiled step: its scratch arrays are flat, row r of a block at r * BLOCK.
BLOCK = 128

#: Largest |x| for which :func:`sin_cos` is accurate (2^30).
SIN_COS_MAX = 1073741824.0

_FOPI = 1.27323954473516268615  # 4/π
_DP1 = 7.85398125648498535156e-1  # π/4 in three parts
_DP2 = 3.77489470793079817668e-8
_DP3 = 2.69515142907905952645e-15
_S0, _S1, _S2 = 1.58962301576546568060e-10, -2.50507477628578072866e-8, 2.75573136213857245213e-6
_S3, _S4, _S5 = -1.98412698295895385996e-4, 8.33333333332211858878e-3, -1.66666666666666307295e-1
_C0, _C1, _C2 = -1.13585365213876817300e-11, 2.08757008419747316778e-9, -2.75573141792967388112e-7
_C3, _C4, _C5 = 2.48015872888517045348e-5, -1.38888888888730564116e-3, 4.16666666666665929218e-2


@kernel(inline="always", cache=True, nogil=True)
def at_most_block(m: int) -> int:
    """``m`` (a count of robots, 0 <= m <= BLOCK), in a form that tells the compiler it is at most BLOCK.

    A loop over a block's robots reads and writes several rows of one flat array (row r at
    r * BLOCK). Knowing m <= BLOCK, the compiler can tell that those rows do not overlap, and
    vectorises the loop without run-time overlap checks, of which it only makes a few before it
    leaves a loop scalar. Every compiled function that loops over a block's robots starts with
    ``m = at_most_block(m)``.
    """
    return m if m < BLOCK else BLOCK  # noqa: FURB136 (min() compiles an overload)


@kernel(inline="always", cache=True, nogil=True)
def load_rows(rows: np.ndarray, idx: np.ndarray, m: int, out: np.ndarray) -> None:
    """Copy the rows ``idx[:m]`` of ``rows`` (N, C) into the block layout ``out`` (C rows of BLOCK):
    column c of robot j goes to ``out[c * BLOCK + j]``."""
    # robot by robot, a row's columns at a time: small code (column by column, the compiler emits
    # a gathering loop per column, which compiles slower and runs no faster)
    for j in range(m):
        i = idx[j]
        for c in range(rows.shape[1]):
            out[c * BLOCK + j] = rows[i, c]


@intrinsic
def _floor(typingctx, x):
    """floor of a float64, as ``np.floor`` compiles it (llvm.floor), without typing a ufunc at every use."""
    if x != types.float64:
        return None

    def codegen(context, builder, sig, args):
        fn = builder.module.declare_intrinsic("llvm.floor", [ir.DoubleType()])
        return builder.call(fn, args)

    return types.float64(types.float64), codegen


@kernel(cache=True, nogil=True)
def sin_cos(x: float) -> tuple[float, float]:
    """(sin x, cos x) [-], x in rad (Cephes sin.c / cos.c, with the octant selection as selects)."""
    ax = abs(x)
    y = _floor(ax * _FOPI)
    y += y - 2.0 * _floor(0.5 * y)  # to the even octant above an odd one
    q = y - 8.0 * _floor(0.125 * y)  # octant 0, 2, 4 or 6
    z = ((ax - y * _DP1) - y * _DP2) - y * _DP3
    zz = z * z
    ps = z + z * zz * (((((_S0 * zz + _S1) * zz + _S2) * zz + _S3) * zz + _S4) * zz + _S5)
    pc = 1.0 - 0.5 * zz + zz * zz * (((((_C0 * zz + _C1) * zz + _C2) * zz + _C3) * zz + _C4) * zz + _C5)
    swap = (q == 2.0) | (q == 6.0)
    s = pc if swap else ps
    c = ps if swap else pc
    s_neg = (q >= 4.0) != (x < 0.0)
    c_neg = (q == 2.0) | (q == 4.0)
    return (-s if s_neg else s), (-c if c_neg else c)


@intrinsic
def _bits(typingctx, x):
    """The IEEE-754 bits of a float64 as an int64."""
    if x != types.float64:
        return None

    def codegen(context, builder, sig, args):
        return builder.bitcast(args[0], ir.IntType(64))

    return types.int64(types.float64), codegen


@intrinsic
def _from_bits(typingctx, n):
    """The float64 whose IEEE-754 bits are the int64 ``n``."""
    if n != types.int64:
        return None

    def codegen(context, builder, sig, args):
        return builder.bitcast(args[0], ir.DoubleType())

    return types.float64(types.int64), codegen


_LG1, _LG2, _LG3 = 6.666666666666735130e-01, 3.999999999940941908e-01, 2.857142874366239149e-01
_LG4, _LG5, _LG6 = 2.222219843214978396e-01, 1.818357216161805012e-01, 1.531383769920937332e-01
_LG7 = 1.479819860511658591e-01
_LN2_HI, _LN2_LO = 6.93147180369123816490e-01, 1.90821492927058770002e-10
_MANT = 0x000FFFFFFFFFFFFF


@kernel(cache=True, nogil=True)
def log_pos(x: float) -> float:
    """ln x for a normal, finite x > 0 (fdlibm e_log.c, with its branches as selects)."""
    hx = _bits(x)
    k = (hx >> 52) - 1023
    hm = hx & _MANT
    i = (hm + 0x95F6400000000) & 0x10000000000000
    f = _from_bits(hm | (i ^ 0x3FF0000000000000)) - 1.0  # x or x/2 scaled into [√2/2, √2), minus 1
    k += i >> 52
    s = f / (2.0 + f)
    dk = float(k)
    z = s * s
    w = z * z
    t1 = w * (_LG2 + w * (_LG4 + w * _LG6))
    t2 = z * (_LG1 + w * (_LG3 + w * (_LG5 + w * _LG7)))
    r = t2 + t1
    hi = hm >> 32
    far = ((hi - 0x6147A) | (0x6B851 - hi)) > 0  # f outside about ±0.25: the more accurate of two forms
    hfsq = 0.5 * f * f
    a = dk * _LN2_HI - ((hfsq - (s * (hfsq + r) + dk * _LN2_LO)) - f)
    b = dk * _LN2_HI - ((s * (f - r) - dk * _LN2_LO) - f)
    return a if far else b
