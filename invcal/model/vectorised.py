"""C that evaluates a CasADi SX function at four points at once (AVX2), written from its instructions.

CasADi's generated C (:func:`invcal.model.compiled.compile_function`)
evaluates one point per call, one double per operation, so the processor's
256-bit registers hold one useful value in four. :func:`vector_source`
writes the function's operations, in CasADi's order, on ``__m256d``
values: lane ``k`` of every value belongs to point ``p + k``. Each
arithmetic operation is the same IEEE operation as CasADi's scalar C
(no fused multiply-add: ``-ffp-contract=off``), comparisons and logic give
1.0 or 0.0 as C does, ``fmin``/``fmax`` follow C's NaN rule, and the
transcendental functions (``sin``, ``cos``, ``acos``, ...) are the scalar
C library's, called lane by lane. A point's values are therefore those of
the scalar C bit for bit (a test checks it against CasADi's virtual
machine).

:func:`vector_kernel` compiles the source once (cached on disk as
:func:`~invcal.model.compiled.compile_function`'s libraries are) and
returns a ``ctypes`` function ``f(n, in_0, ..., out_0, ...)`` over ``n``
points in the :class:`~invcal.model.compiled.BatchedFunction` layout:
``in_i`` an ``(n, nnz_in(i))`` row-major array, ``out_j`` ``(n, nnz_out(j))``,
each row a point's nonzeros in CasADi's (column-major) order. A last group of
fewer than four points reads its last point again and writes only its own rows.
It is ``None`` without AVX2, without a compiler, when compilation is off, or
for a function with an operation this module does not write (then the caller
uses CasADi's C).
"""

from __future__ import annotations

import math
import platform
import sys
from functools import lru_cache
from pathlib import Path

import casadi as ca

from . import compiled as _c

#: The compiler flags: AVX2 (the kernel is only loaded on a processor that has it), no fused multiply-add
#: (each operation rounds as the scalar C's does).
FLAGS = ("-O2", "-mavx2", "-ffp-contract=off", "-shared", "-fPIC")

_BINARY = {ca.OP_ADD: "_mm256_add_pd({0}, {1})", ca.OP_SUB: "_mm256_sub_pd({0}, {1})",
           ca.OP_MUL: "_mm256_mul_pd({0}, {1})", ca.OP_DIV: "_mm256_div_pd({0}, {1})",
           ca.OP_LT: "B(_mm256_cmp_pd({0}, {1}, _CMP_LT_OQ))", ca.OP_LE: "B(_mm256_cmp_pd({0}, {1}, _CMP_LE_OQ))",
           ca.OP_EQ: "B(_mm256_cmp_pd({0}, {1}, _CMP_EQ_OQ))", ca.OP_NE: "B(_mm256_cmp_pd({0}, {1}, _CMP_NEQ_UQ))",
           ca.OP_AND: "B(_mm256_and_pd(NZ({0}), NZ({1})))", ca.OP_OR: "B(_mm256_or_pd(NZ({0}), NZ({1})))",
           ca.OP_IF_ELSE_ZERO: "_mm256_and_pd(NZ({0}), {1})", ca.OP_FMIN: "vfmin({0}, {1})",
           ca.OP_FMAX: "vfmax({0}, {1})"}
_UNARY = {ca.OP_NEG: "_mm256_xor_pd({0}, SIGN)", ca.OP_SQ: "_mm256_mul_pd({0}, {0})",
          ca.OP_TWICE: "_mm256_add_pd({0}, {0})", ca.OP_SQRT: "_mm256_sqrt_pd({0})",
          ca.OP_INV: "_mm256_div_pd(ONE, {0})",
          ca.OP_FABS: "_mm256_andnot_pd(SIGN, {0})", ca.OP_NOT: "B(_mm256_cmp_pd({0}, ZERO, _CMP_EQ_OQ))",
          ca.OP_ASSIGN: "{0}"}
#: Unary operations evaluated lane by lane with the C library's scalar function.
_LIBM = {ca.OP_SIN: "sin", ca.OP_COS: "cos", ca.OP_TAN: "tan", ca.OP_ASIN: "asin", ca.OP_ACOS: "acos",
         ca.OP_ATAN: "atan", ca.OP_EXP: "exp", ca.OP_LOG: "log"}

_PRELUDE = r"""
#define _GNU_SOURCE
#include <immintrin.h>
#include <math.h>
typedef __m256d V;
#define B(m) _mm256_and_pd((m), ONE)
#define NZ(x) _mm256_cmp_pd((x), ZERO, _CMP_NEQ_UQ)
static inline V vfmin(V a, V b) {  /* C's fmin: a NaN operand gives the other */
  V r = _mm256_min_pd(a, b);  /* b where either is NaN */
  return _mm256_blendv_pd(r, a, _mm256_cmp_pd(b, b, _CMP_UNORD_Q));
}
static inline V vfmax(V a, V b) {
  V r = _mm256_max_pd(a, b);
  return _mm256_blendv_pd(r, a, _mm256_cmp_pd(b, b, _CMP_UNORD_Q));
}
#define LANES(f) static inline V v_##f(V x) { double t[4]; _mm256_storeu_pd(t, x); \
  t[0] = f(t[0]); t[1] = f(t[1]); t[2] = f(t[2]); t[3] = f(t[3]); return _mm256_loadu_pd(t); }
LANES(sin) LANES(cos) LANES(tan) LANES(asin) LANES(acos) LANES(atan) LANES(exp) LANES(log)
/* Four 4-vectors transposed: a[k] lane l <- a[l] lane k. */
static inline void tr4(V *a) {
  V t0 = _mm256_unpacklo_pd(a[0], a[1]), t1 = _mm256_unpackhi_pd(a[0], a[1]);
  V t2 = _mm256_unpacklo_pd(a[2], a[3]), t3 = _mm256_unpackhi_pd(a[2], a[3]);
  a[0] = _mm256_permute2f128_pd(t0, t2, 0x20); a[1] = _mm256_permute2f128_pd(t1, t3, 0x20);
  a[2] = _mm256_permute2f128_pd(t0, t2, 0x31); a[3] = _mm256_permute2f128_pd(t1, t3, 0x31);
}
/* Rows r[0..3] (points) of an (., s) array into lanes: x[j] lane k = a[r[k] * s + j], j < s. */
static inline void gather_rows(const double *a, long s, const long *r, V *x) {
  long j = 0;
  for (; j + 4 <= s; j += 4) {
    V b[4] = {_mm256_loadu_pd(a + r[0] * s + j), _mm256_loadu_pd(a + r[1] * s + j),
              _mm256_loadu_pd(a + r[2] * s + j), _mm256_loadu_pd(a + r[3] * s + j)};
    tr4(b); x[j] = b[0]; x[j + 1] = b[1]; x[j + 2] = b[2]; x[j + 3] = b[3];
  }
  for (; j < s; j++) x[j] = _mm256_set_pd(a[r[3] * s + j], a[r[2] * s + j], a[r[1] * s + j], a[r[0] * s + j]);
}
/* The reverse for the first m points: a[(p + k) * s + j] = x[j] lane k. */
static inline void scatter_rows(double *a, long s, long p, long m, V *x) {
  long j = 0;
  for (; j + 4 <= s; j += 4) {
    V b[4] = {x[j], x[j + 1], x[j + 2], x[j + 3]};
    tr4(b);
    for (long k = 0; k < m; k++) _mm256_storeu_pd(a + (p + k) * s + j, b[k]);
  }
  for (; j < s; j++) {
    double t[4]; _mm256_storeu_pd(t, x[j]);
    for (long k = 0; k < m; k++) a[(p + k) * s + j] = t[k];
  }
}
static inline void v_sincos(V x, V *s, V *c) {
  double t[4], u[4], v[4]; _mm256_storeu_pd(t, x);
  for (int k = 0; k < 4; k++) sincos(t[k], u + k, v + k);
  *s = _mm256_loadu_pd(u); *c = _mm256_loadu_pd(v);
}
"""


class Unsupported(ValueError):
    """The function has an operation (or a sparse output) :func:`vector_source` does not write."""


def _literal(value: float) -> str:
    if math.isnan(value):
        return "NAN"
    if math.isinf(value):
        return "INFINITY" if value > 0 else "-INFINITY"
    return value.hex()  # exact: a C99 hexadecimal floating constant


def vector_source(function: ca.Function, symbol: str, vector_trig: bool = False) -> str:
    """C of ``void symbol(long n, const double *in_0, ..., double *out_0, ...)``: ``function`` at ``n`` points.

    ``vector_trig``: sines and cosines by glibc's vector functions (``libmvec``, four lanes a call, within
    4 ulp of the scalar ones) instead of the scalar C library's lane by lane: then not bit for bit CasADi's C.

    Raises :class:`Unsupported` for an SX function with an operation this module does not write, or an
    output nonzero no instruction writes; ``ValueError`` for a function that is not SX.
    """
    if not function.is_a("SXFunction"):
        raise ValueError(f"{function.name()}: only SX functions are written as vector C")
    n_in, n_out = function.n_in(), function.n_out()
    sizes_in = [function.nnz_in(i) for i in range(n_in)]
    sizes_out = [function.nnz_out(i) for i in range(n_out)]
    ops = [(function.instruction_id(k), function.instruction_input(k), function.instruction_output(k))
           for k in range(function.n_instructions())]
    partner = _sincos_pairs(ops)
    body, written = [], set()
    for k, (op, args, res) in enumerate(ops):
        if op == ca.OP_INPUT:
            body.append(f"w{res[0]} = x{args[0]}[{args[1]}];")
        elif op == ca.OP_OUTPUT:
            body.append(f"y{res[0]}[{res[1]}] = w{args[0]};")
            written.add((res[0], res[1]))
        elif op == ca.OP_CONST:
            body.append(f"w{res[0]} = _mm256_set1_pd({_literal(function.instruction_constant(k))});")
        elif vector_trig and op in (ca.OP_SIN, ca.OP_COS):
            body.append(f"w{res[0]} = _ZGVdN4v_{'sin' if op == ca.OP_SIN else 'cos'}(w{args[0]});")
        elif k in partner:  # one of a sine and cosine of the same value: one sincos for both
            first = partner[k]
            if first is None:
                body.append(f"V s{k}, c{k}; v_sincos(w{args[0]}, &s{k}, &c{k});")
                body.append(f"w{res[0]} = {'s' if op == ca.OP_SIN else 'c'}{k};")
            else:
                body.append(f"w{res[0]} = {'s' if op == ca.OP_SIN else 'c'}{first};")
        elif op in _BINARY:
            body.append(f"w{res[0]} = " + _BINARY[op].format(f"w{args[0]}", f"w{args[1]}") + ";")
        elif op in _UNARY:
            body.append(f"w{res[0]} = " + _UNARY[op].format(f"w{args[0]}") + ";")
        elif op in _LIBM:
            body.append(f"w{res[0]} = v_{_LIBM[op]}(w{args[0]});")
        else:
            raise Unsupported(f"{function.name()}: CasADi operation {op} has no vector form here")
    missing = [(j, z) for j in range(n_out) for z in range(sizes_out[j]) if (j, z) not in written]
    if missing:
        raise Unsupported(f"{function.name()}: output nonzeros {missing[:3]} are written by no instruction")
    params = ["long n"] + [f"const double *i{i}" for i in range(n_in)] + [f"double *o{j}" for j in range(n_out)]
    work = ", ".join(f"w{i}" for i in range(max(function.sz_w(), 1)))
    return "\n".join([
        _PRELUDE,
        "V _ZGVdN4v_sin(V x);\nV _ZGVdN4v_cos(V x);" if vector_trig else "",
        f"void {symbol}({', '.join(params)}) {{",
        "  const V ONE = _mm256_set1_pd(1.0), ZERO = _mm256_setzero_pd(), SIGN = _mm256_set1_pd(-0.0);",
        f"  V {work};",
        *(f"  V x{i}[{max(sizes_in[i], 1)}];" for i in range(n_in)),
        *(f"  V y{j}[{max(sizes_out[j], 1)}];" for j in range(n_out)),
        "  for (long p = 0; p < n; p += 4) {",
        "    const long m = n - p < 4 ? n - p : 4;  /* points in this group; the rest read the last again */",
        "    const long r[4] = {p, p + (m > 1), p + (m > 2 ? 2 : m - 1), p + (m > 3 ? 3 : m - 1)};",
        *(f"    gather_rows(i{i}, {sizes_in[i]}, r, x{i});" for i in range(n_in)),
        *("    " + line for line in body),
        *(f"    scatter_rows(o{j}, {sizes_out[j]}, p, m, y{j});" for j in range(n_out)),
        "  }",
        "  (void)ONE; (void)ZERO; (void)SIGN;",
        "}",
        ""])


def _sincos_pairs(ops):
    """``{k: None}`` for the first of a sine and a cosine of the same work value (not overwritten between
    them) and ``{j: k}`` for its partner ``j``."""
    pairs = {}
    for k, (op, args, res) in enumerate(ops):
        if op not in (ca.OP_SIN, ca.OP_COS) or k in pairs or res[0] == args[0]:
            continue
        want = ca.OP_COS if op == ca.OP_SIN else ca.OP_SIN
        for j in range(k + 1, len(ops)):
            op_j, args_j, res_j = ops[j]
            if op_j == want and args_j[0] == args[0] and j not in pairs:
                pairs[k], pairs[j] = None, k
                break
            if op_j != ca.OP_OUTPUT and res_j and res_j[0] == args[0]:
                break  # the value is overwritten
    return pairs


@lru_cache(maxsize=64)
def _kernel(source: str, symbol: str, n_args: int, cc: tuple, libraries: tuple = ("-lm",)):
    """The compiled ``source`` (its ``symbol``) by the compiler ``cc`` (:func:`~invcal.model.compiled.compiler`),
    loaded once per process and compiler."""
    import ctypes

    key = _c.cache_key(source, cc[1], " ".join(FLAGS + libraries), sys.platform, platform.machine())

    def generate(build):
        path = Path(build) / f"{symbol}.c"
        path.write_text(source)
        return path

    function, failure = _c.cached_library(symbol, key, generate, list(cc[0]), FLAGS, libraries,
                                          lambda library: getattr(ctypes.CDLL(str(library)), symbol))
    if failure is not None:
        _c.EVENTS.append((symbol, failure, "fallback", 0.0))
        return None
    function.argtypes = [ctypes.c_long] + [ctypes.c_void_p] * n_args
    function.restype = None
    return function


def vector_kernel(function: ca.Function, vector_trig: bool = False):
    """The compiled four-point kernel of ``function`` (see the module's notes), or ``None``.

    ``vector_trig``: as :func:`vector_source` (linked with ``libmvec``).

    ``None`` when compilation is off (``INVCAL_COMPILE=0``), without a compiler, on a processor without
    AVX2, for a function that is not SX or has an operation :func:`vector_source` does not write, or when
    compiling fails (recorded in :data:`~invcal.model.compiled.EVENTS`).
    """
    if not _c.enabled() or not _c.cpu_has_avx2():
        return None
    cc = _c.compiler()
    if cc is None:
        return None  # CasADi's map falls back too, and says so
    symbol = f"invcal_vec_{function.name()}" + ("_mvec" if vector_trig else "")
    try:
        source = vector_source(function, symbol, vector_trig)
    except (Unsupported, ValueError) as exc:
        _c.EVENTS.append((symbol, str(exc), "fallback", 0.0))
        return None
    return _kernel(source, symbol, function.n_in() + function.n_out(), (tuple(cc[0]), cc[1]),
                   ("-lmvec", "-lm") if vector_trig else ("-lm",))
