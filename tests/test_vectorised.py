"""The four-point kernels (:mod:`invcal.model.vectorised`) against CasADi's own evaluation.

The kernels perform CasADi's operations in CasADi's order, the same IEEE
operation per lane, with the C library's scalar transcendental functions,
so every comparison here is exact (tolerance 0, NaN equal to NaN): the
reference is CasADi's virtual machine (``Function`` called on ``DM``),
which calls the same C library, and CasADi's compiled map of one point at
a time. A kernel that rounded differently anywhere (a fused multiply-add,
a reordered sum, a vector sine) would fail these tests.
"""

from __future__ import annotations

import os

import casadi as ca
import numpy as np
import pytest
from conftest import area_targets

from invcal.compensate.compiled_inverse import CompiledInverse, newton_inverse_function
from invcal.model import compiled, vectorised
from invcal.model.compiled import BatchedFunction, cos_sin
from invcal.model.compiled_kinematics import CompiledKinematics, fk_jacobian_function
from invcal.model.puma560 import puma560_actual

needs_kernel = pytest.mark.skipif(compiled.compiler() is None or not compiled.cpu_has_avx2(),
                                  reason="no C compiler or no AVX2")


#: Every test: the module's temporary compile cache, compilation on (conftest).
pytestmark = pytest.mark.usefixtures("compile_on_in_module_cache")


def assert_same_bits(got, want):
    """Equal bit for bit: +0 and -0 told apart, every NaN taken as one (their payloads are not compared)."""
    got, want = np.asarray(got, dtype=float), np.asarray(want, dtype=float)
    assert got.shape == want.shape
    nan = np.isnan(got)
    np.testing.assert_array_equal(nan, np.isnan(want))
    np.testing.assert_array_equal(got[~nan].view(np.uint64), want[~nan].view(np.uint64))


def reference(function, *inputs):
    """CasADi's virtual machine at each point (rows of ``inputs``): a list of ``(N, nnz_out)`` arrays."""
    mapped = function.map(inputs[0].shape[0])
    out = mapped(*[np.asarray(x).T for x in inputs])
    out = out if isinstance(out, (list, tuple)) else [out]
    return [np.asarray(o).T.reshape(inputs[0].shape[0], -1) for o in out]


def run_kernel(kernel, inputs, sizes_out, extra_rows=3):
    """The kernel on ``inputs``; the output arrays have ``extra_rows`` sentinel rows after the points'."""
    N = inputs[0].shape[0]
    inputs = [np.ascontiguousarray(x, dtype=float) for x in inputs]
    outs = [np.full((N + extra_rows, s), 12345.0) for s in sizes_out]
    kernel(N, *[x.ctypes.data for x in inputs], *[o.ctypes.data for o in outs])
    for o in outs:
        assert np.all(o[N:] == 12345.0), "the kernel wrote past its points"
    return [o[:N] for o in outs]


def every_operation():
    """One function with each operation :mod:`invcal.model.vectorised` writes, including the logic."""
    x = ca.SX.sym("x", 2)
    a, b = x[0], x[1]
    out = [a + b, a - b, a * b, a / b, -a, a ** 2, a + a, 1 / b, ca.sqrt(b), ca.fabs(a), a < b, a <= b,
           a == b, a != b, ca.logic_and(a, b), ca.logic_or(a, b), ca.logic_not(a), ca.if_else(a < b, a, b),
           ca.fmin(a, b), ca.fmax(a, b), ca.sin(a), ca.cos(a), ca.tan(a), ca.asin(b / 10), ca.acos(b / 10),
           ca.atan(a), ca.exp(a / 10), ca.log(ca.fabs(b) + 1), 1.5, np.inf, -np.inf, np.nan, a]
    return ca.Function("every_op", [x], [ca.vertcat(*out)], ["x"], ["y"])


def test_the_test_function_has_every_operation_the_writer_knows():
    f = every_operation()
    used = {f.instruction_id(k) for k in range(f.n_instructions())}
    written = set(vectorised._BINARY) | set(vectorised._UNARY) | set(vectorised._LIBM)
    missing = written - used - {ca.OP_ASSIGN}  # CasADi emits no assignment in an SX function's algorithm
    assert not missing, sorted(missing)


@needs_kernel
def test_every_operation_equals_casadi_bit_for_bit_including_nan_and_inf(rng):
    f = every_operation()
    special = [np.nan, np.inf, -np.inf, 0.0, -0.0, 1.0, -1.0, 1e-300, 3.0]
    pairs = np.array([(u, v) for u in special for v in special])  # NaN rules of fmin, fmax, comparisons
    X = np.vstack([pairs, rng.normal(0, 3, (37, 2))])  # 118 points: 29 groups of 4 and a part
    kernel = vectorised.vector_kernel(f)
    assert kernel is not None
    with np.errstate(all="ignore"):
        (got,) = run_kernel(kernel, [X], [f.nnz_out(0)])
        (casadi_c,) = BatchedFunction(f, 8, vector=False)(X)  # CasADi's C of one point at a time
        (vm,) = reference(f, X)
    assert_same_bits(got, casadi_c)  # the signs of zeros included (fmin, fmax, negation of 0)
    # and the virtual machine's, but for fmin and fmax of +0 and -0, whose sign IEEE 754 leaves open: the C
    # library's (and the kernel's) is the second argument's, CasADi's virtual machine's the first's
    tie = (X[:, 0] == 0) & (X[:, 1] == 0) & (np.signbit(X[:, 0]) != np.signbit(X[:, 1]))
    columns = [18, 19]  # fmin, fmax in every_operation
    assert np.all(np.signbit(got[tie][:, columns]) == np.signbit(X[tie][:, [1]]))
    vm[np.ix_(tie, columns)] = got[np.ix_(tie, columns)]
    assert_same_bits(got, vm)


@needs_kernel
@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 7, 9])
def test_a_partial_group_writes_its_own_rows_only(n, rng):
    f = fk_jacobian_function(puma560_actual(), trig=True)
    kernel = vectorised.vector_kernel(f)
    c, s = cos_sin(rng.uniform(-3, 3, (n, 6)))
    got = run_kernel(kernel, [c, s], [16, 36])  # the sentinel rows are checked there
    for g, w in zip(got, reference(f, c, s)):
        assert_same_bits(g, w)


@needs_kernel
def test_vector_sines_and_cosines_are_within_glibcs_bound_of_the_scalar_ones(rng):
    x = ca.SX.sym("x", 2)
    f = ca.Function("trig_only", [x], [ca.vertcat(ca.sin(x[0]), ca.cos(x[1]), ca.sin(x[1]) * 2.0)])
    assert "_ZGVdN4v_sin(w" in vectorised.vector_source(f, "t", vector_trig=True)
    X = np.vstack([rng.uniform(-10, 10, (401, 2)), [[0.0, np.pi], [1e-300, -np.pi / 2], [np.nan, np.inf]]])
    with np.errstate(all="ignore"):
        (got,) = run_kernel(vectorised.vector_kernel(f, vector_trig=True), [X], [3])
        (want,) = reference(f, X)
    # libmvec's documented bound is 4 ulp; values of at most 1 (2 for the doubled sine): 4 x 2.2e-16 x 2
    np.testing.assert_allclose(got, want, rtol=0, atol=2e-15, equal_nan=True)
    assert np.all(np.isnan(got[-1]))  # sin NaN and cos inf are NaN, as the scalar ones


def test_sincos_pairs_only_while_the_argument_is_unchanged():
    SIN, COS, MUL, OUT = ca.OP_SIN, ca.OP_COS, ca.OP_MUL, ca.OP_OUTPUT
    pairs = vectorised._sincos_pairs
    assert pairs([(SIN, [3], [5]), (COS, [3], [6])]) == {0: None, 1: 0}
    assert pairs([(SIN, [3], [5]), (OUT, [5], [0, 0]), (COS, [3], [6])]) == {0: None, 2: 0}  # an output writes no register
    assert pairs([(SIN, [3], [5]), (MUL, [3, 2], [3]), (COS, [3], [6])]) == {}  # w3 overwritten in between
    assert pairs([(SIN, [3], [3]), (COS, [3], [6])]) == {}  # the sine overwrites its own argument
    assert pairs([(COS, [3], [5]), (SIN, [3], [3])]) == {0: None, 1: 0}  # the partner may: it reads w3 first
    assert pairs([(SIN, [3], [5]), (SIN, [3], [6]), (COS, [3], [7])]) == {0: None, 2: 0}
    assert pairs([(SIN, [3], [5]), (COS, [4], [6])]) == {}  # other arguments


@needs_kernel
def test_sine_and_cosine_of_one_value_share_a_sincos_call_only_while_it_is_unchanged():
    x = ca.SX.sym("x", 2)
    f = ca.Function("pairs", [x], [ca.vertcat(ca.sin(x[0]), ca.cos(x[0]), ca.cos(x[1]))])
    source = vectorised.vector_source(f, "pairs")
    assert source.count("v_sincos(w") == 1 and source.count("v_cos(w") == 1  # x[1] has no sine
    X = np.array([[0.3, 1.1], [2.0, -0.4], [-7.0, 1e5]])
    (got,) = run_kernel(vectorised.vector_kernel(f), [X], [3])
    assert_same_bits(got, reference(f, X)[0])


@needs_kernel
def test_the_newton_inverse_kernel_equals_casadi_compiled_map_and_the_virtual_machine(rng):
    robot = puma560_actual()
    T, q0 = area_targets(robot, 203, rng)
    q0 = q0 + rng.normal(0, 0.05, q0.shape)  # some points need more than the compiled steps
    f = newton_inverse_function(robot)
    T16 = T.reshape(len(T), 16)
    vector = BatchedFunction(f, 64)
    casadi_c = BatchedFunction(f, 64, vector=False)
    assert vector.engine == "vector" and casadi_c.engine == "casadi_c"
    got, want_c, want_vm = vector(T16, q0), casadi_c(T16, q0), reference(f, T16, q0)
    assert 0 < got[1].mean() < 1  # both verdicts occur
    for g, c, v in zip(got, want_c, want_vm):
        assert_same_bits(g, c)
        assert_same_bits(g, v)


@needs_kernel
def test_engines_choose_the_kernel_and_give_the_scalar_engines_values(rng):
    robot = puma560_actual()
    q = rng.uniform(-3, 3, (1003, 6))  # one thread's whole chunks, the other's, and a tail
    fast, scalar = CompiledKinematics(robot, chunk=250), CompiledKinematics(robot, chunk=250, vector=False)
    assert fast.engine == "vector" and scalar.engine == "casadi_c"
    assert fast._batched.threads == min(2, os.cpu_count() or 1)
    # the kernel takes cos q and sin q from libmvec itself, CasADi's C by angle addition from cos_sin's
    # (libmvec too): different roundings, each trig value within 4 ulp (about 4.4e-16) of the exact one,
    # which six links of at most 1 m carry into at most about 6 x 4 x 4.4e-16 x 1000 = 1e-11 mm
    (T_fast, J_fast), (T_scalar, J_scalar) = fast.fk_jacobian(q), scalar.fk_jacobian(q)
    np.testing.assert_allclose(T_fast, T_scalar, rtol=0, atol=1e-11)
    np.testing.assert_allclose(J_fast, J_scalar, rtol=0, atol=1e-11)
    T_ref, J_ref = robot.fk_jacobian(q)  # the numpy engine, the reference
    np.testing.assert_allclose(T_fast, T_ref, rtol=0, atol=1e-11)
    np.testing.assert_allclose(J_fast, J_ref, rtol=0, atol=1e-11)
    T, q0 = area_targets(robot, 300, rng)
    inv, inv_c = CompiledInverse(robot), CompiledInverse(robot, vector=False)
    assert inv.engine == "vector" and inv_c.engine == "casadi_c"
    for a, b in zip(inv.solve(T, q0), inv_c.solve(T, q0)):
        assert_same_bits(a, b)


@needs_kernel
def test_the_kinematics_kernel_is_written_once(monkeypatch):
    """CompiledKinematics asks for the kernel through BatchedFunction.four_point, which keeps the one it
    made: its source is written once per engine (it was twice)."""
    written = []
    real = vectorised.vector_source
    monkeypatch.setattr(vectorised, "vector_source", lambda *a, **k: written.append(a[1]) or real(*a, **k))
    engine = CompiledKinematics(puma560_actual())
    assert engine.engine == "vector" and written == ["invcal_vec_fk_jacobian_mvec"]


def test_four_point_gives_the_kernel_engine_or_nothing_at_all(monkeypatch):
    fused = fk_jacobian_function(puma560_actual())
    if compiled.compiler() is not None and compiled.cpu_has_avx2():
        assert BatchedFunction.four_point(fused, vector_trig=True).engine == "vector"
    monkeypatch.setenv(compiled.SWITCH, "0")
    mapped = []
    monkeypatch.setattr(ca.Function, "map", lambda *a, **k: mapped.append(a) or None)
    assert BatchedFunction.four_point(fused, vector_trig=True) is None and mapped == []  # no map built


@needs_kernel
def test_the_kernel_is_cached_on_disk_and_loaded_from_it(monkeypatch, tmp_path):
    monkeypatch.setenv(compiled.CACHE, str(tmp_path))
    x = ca.SX.sym("x", 3)
    f = ca.Function("cached_op", [x], [ca.sin(x) * 3.25])
    vectorised._kernel.cache_clear()
    assert vectorised.vector_kernel(f) is not None
    assert compiled.EVENTS[-1][0] == "invcal_vec_cached_op" and compiled.EVENTS[-1][2] == "compiled"
    libraries = sorted(p.name for p in tmp_path.iterdir() if p.suffix == ".so")
    assert len(libraries) == 1 and libraries[0].startswith("invcal_vec_cached_op_")
    vectorised._kernel.cache_clear()  # as a new process: from the disk, not compiled again
    assert vectorised.vector_kernel(f) is not None
    assert compiled.EVENTS[-1][2] == "loaded"


def test_no_kernel_when_compilation_is_off_or_the_processor_lacks_avx2(monkeypatch, rng):
    f = fk_jacobian_function(puma560_actual(), trig=True)
    monkeypatch.setenv(compiled.SWITCH, "0")
    assert vectorised.vector_kernel(f) is None
    batched = BatchedFunction(f, 16)
    assert batched.engine == "casadi_vm" and not batched.compiled
    monkeypatch.delenv(compiled.SWITCH)
    monkeypatch.setattr(compiled, "cpu_has_avx2", lambda: False)
    assert vectorised.vector_kernel(f) is None
    if compiled.compiler() is not None:
        assert BatchedFunction(f, 16).engine == "casadi_c"


def test_an_operation_it_does_not_write_leaves_the_function_to_casadi(rng):
    x = ca.SX.sym("x", 2)
    f = ca.Function("atan2_op", [x], [ca.atan2(x[0], x[1])])
    with pytest.raises(vectorised.Unsupported, match="atan2_op"):
        vectorised.vector_source(f, "atan2_op")
    batched = BatchedFunction(f, 8)
    assert batched.engine != "vector"
    X = rng.normal(size=(11, 2))
    assert_same_bits(batched(X)[0], reference(f, X)[0])


def test_an_mx_function_is_refused_by_the_writer():
    x = ca.MX.sym("x", 2)
    with pytest.raises(ValueError, match="only SX"):
        vectorised.vector_source(ca.Function("mx", [x], [2 * x]), "mx")
