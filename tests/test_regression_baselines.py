"""The practitioner's regression baselines: the shared encoding, the polynomial over all joints, GP and MLP.

References are independent of the code under test, tolerances are stated where each is used:

* the encoding is the old ``PiSigma(training="lm")`` formula written out inline; equal bit for bit, because
  the same floating-point operations in the same order must give the same bits, and equal encoded training
  inputs make the (unchanged) training reproduce every weight;
* the polynomial's least squares and ridge are checked against explicitly built monomials and numpy's
  ``lstsq`` / the closed-form ridge solution;
* the GP and the MLP are checked on smooth functions against what they must achieve, and for bit-identical
  reruns with the same seed.
"""

import itertools
import subprocess
import sys
import tomllib
import warnings
from pathlib import Path

import numpy as np
import pytest

from invcal.compensate.base import CompensationResult
from invcal.compensate.encoding import JointEncoder, wrap_angle
from invcal.compensate.pisigma import PiSigma
from invcal.compensate.polynomial import PolynomialCompensator, monomials
from invcal.compensate.regression import GaussianProcessCompensator, MLPCompensator

ROOT = Path(__file__).resolve().parents[1]
UNITS_MM = ("rad", "rad", "mm", "rad", "rad", "rad")


def joints(rng, P, prismatic=False):
    """``(P, 6)`` joints about a Puma-like pose; joint 6 straddles ±π (where a wrap matters); with
    ``prismatic`` joint 3 is a length of 100-400 mm."""
    q = rng.uniform(-1.0, 1.0, (P, 6)) + np.array([0.4, -2.9, -0.2, 1.6, -1.2, 3.0])
    if prismatic:
        q[:, 2] = rng.uniform(100.0, 400.0, P)
    return q


def corrections(q):
    """Smooth corrections of a few mrad of ``q`` ``(P, 6)``."""
    s = np.sin(q[:, [0, 1, 3, 4, 5]])
    c = np.cos(q[:, 2] / 100.0)
    return 1e-3 * np.stack([s[:, 0] * c, 1 + s[:, 1] * s[:, 2], s[:, 3] - c, 2 * s[:, 4] * s[:, 0], c * s[:, 2],
                            s[:, 1] + 0.5 * s[:, 4] ** 2], axis=1)


def old_lm_encoding(q_train, units):
    """The encoding of ``PiSigma(training="lm")`` before the refactoring, written out: a function of joints
    ``(..., n)`` returning the standardised inputs, with the operations in the old code's order."""

    def wrap(v):  # the old wrap_angle
        k = np.ceil((v - np.pi) * (0.5 / np.pi))
        k *= 2.0 * np.pi
        return v - k

    lin = np.flatnonzero([u == "mm" for u in units])
    centre = np.arctan2(np.sin(q_train).mean(axis=0), np.cos(q_train).mean(axis=0))
    half = np.ones(q_train.shape[1])
    if lin.size:
        lo, hi = q_train[:, lin].min(axis=0), q_train[:, lin].max(axis=0)
        centre[lin] = 0.5 * (lo + hi)
        half[lin] = np.where(hi > lo, 0.5 * (hi - lo), 1.0)

    def raw(q):
        X = np.sin(0.5 * wrap(np.asarray(q, dtype=float) - centre))
        if lin.size:
            X[..., lin] = (np.asarray(q, dtype=float)[..., lin] - centre[lin]) / half[lin]
        return X

    S = raw(q_train)
    mean, scale = S.mean(axis=0), np.where(S.std(axis=0) > 0, S.std(axis=0), 1.0)
    return lambda q: (raw(q) - mean) / scale


# ---------------------------------------------------------------------------------------------- encoding
@pytest.mark.parametrize("prismatic", [False, True])
def test_encoder_is_the_old_pisigma_lm_encoding_bit_for_bit(rng, prismatic):
    units = UNITS_MM if prismatic else None
    q, q_new = joints(rng, 144, prismatic), joints(rng, 50, prismatic)
    q_new[:5, 5] += 2 * np.pi  # the same joint positions one turn on: they encode alike (to the wrap's rounding)
    old = old_lm_encoding(q, units or ("rad",) * 6)
    enc = JointEncoder().fit(q, units)
    assert np.array_equal(enc.transform(q), old(q))
    assert np.array_equal(enc.transform(q_new), old(q_new))
    assert np.array_equal(enc.transform(q_new[:3].reshape(3, 1, 6)), old(q_new[:3]).reshape(3, 1, 6))
    assert np.array_equal(enc.raw_rows(q_new.T), enc.raw(q_new).T)  # the row layout: the same numbers
    np.testing.assert_allclose(enc.transform(q_new[:5] - [0, 0, 0, 0, 0, 2 * np.pi]), enc.transform(q_new[:5]),
                               rtol=0, atol=1e-12)  # one turn is a multiple of 2π up to ~1e-15 rad of rounding
    assert np.allclose(enc.transform(q).mean(axis=0), 0, atol=1e-12)
    assert np.allclose(enc.transform(q).std(axis=0), 1, atol=1e-12)
    if prismatic:
        assert enc.prismatic_.tolist() == [False, False, True, False, False, False]
        assert np.abs(enc.raw(q)[:, 2]).max() == pytest.approx(1.0)  # the training range onto [-1, 1]


@pytest.mark.parametrize("ridge, prismatic", [(0.0, False), (0.1, False), (0.1, True)])
def test_pisigma_lm_uses_the_encoder_and_its_numbers_are_unchanged(rng, ridge, prismatic):
    """The network's encoded training inputs equal the old formula's bit for bit, so its (unchanged) training
    gives the old weights; its prediction equals the old formula evaluated on those weights bit for bit
    (``predict_reference``) and to rounding (``predict``, folded weights, 1e-13 of the largest value as the
    repository's own check of the fold); and the saved format has the old keys and loads to the same numbers."""
    units = UNITS_MM if prismatic else None
    q, q_new = joints(rng, 144, prismatic), joints(rng, 60, prismatic)
    dq = corrections(q)
    net = PiSigma(hidden=6, training="lm", epochs=30, seed=1, ridge=ridge).fit(q, dq, joint_units=units)
    old = old_lm_encoding(q, units or ("rad",) * 6)
    Xa = np.concatenate([old(q), np.ones((144, 1))], axis=1)
    assert np.array_equal(net._inputs(q), Xa)
    enc = net.encoder()
    assert np.array_equal(enc.transform(q_new), old(q_new))
    Xn = np.concatenate([old(q_new), np.ones((60, 1))], axis=1)
    y_old = np.stack([np.prod(Xn @ W.T, axis=1) for W in net.weights_], axis=1) * net.output_scale_
    assert np.array_equal(net.predict_reference(q_new), y_old)
    np.testing.assert_allclose(net.predict(q_new), y_old, rtol=0, atol=1e-13 * np.abs(y_old).max())
    data = net.to_dict()
    assert set(data) == {"format", "hyper_parameters", "encoding", "input_units", "input_range_mm",
                         "input_centre_rad", "input_mean", "input_scale", "output_scale_rad", "weights"}
    assert np.array_equal(PiSigma.from_dict(data).predict(q_new), net.predict(q_new))
    # the shared encoder fitted on its own has the network's arrays
    fresh = JointEncoder().fit(q, units)
    for mine, theirs in ((fresh.centre_, net.input_centre_), (fresh.half_range_, net.input_range_),
                         (fresh.mean_, net.input_mean_), (fresh.scale_, net.input_scale_)):
        assert np.array_equal(mine, theirs)


def test_pisigma_lms_keeps_sin_q_and_has_no_shared_encoder(rng):
    q = joints(rng, 60)
    net = PiSigma(hidden=2, training="lms", epochs=3).fit(q, corrections(q))
    assert np.array_equal(net._inputs(q)[:, :-1], np.sin(q))  # the paper's x = sin(q), unscaled
    with pytest.raises(ValueError, match="lm"):
        net.encoder()


# -------------------------------------------------------------------------------------------- polynomial
def explicit_monomials(Z, order):
    """``[1, z_i, z_i z_j (i <= j), ...]`` built by loops, independently of :func:`monomials`."""
    cols = [np.ones(len(Z))]
    for degree in range(1, order + 1):
        for combo in itertools.combinations_with_replacement(range(Z.shape[1]), degree):
            col = np.ones(len(Z))
            for j in combo:
                col = col * Z[:, j]
            cols.append(col)
    return np.stack(cols, axis=1)


def test_polynomial_default_is_the_original_method_bit_for_bit(rng):
    """Default ``inputs="sin"``, ``ridge=0``: the original fit, written out (same operations, same bits)."""
    q, q_new = joints(rng, 144), joints(rng, 30)
    dq = corrections(q)
    X = np.sin(q)
    mean, scale = X.mean(axis=0), np.where(X.std(axis=0) > 0, X.std(axis=0), 1.0)
    expected = np.zeros((30, 6))
    for g in ((0, 1, 2), (3, 4, 5)):
        g = list(g)
        coef = np.linalg.lstsq(monomials((X[:, g] - mean[g]) / scale[g], 3), dq[:, g], rcond=None)[0]
        expected[:, g] = monomials((np.sin(q_new)[:, g] - mean[g]) / scale[g], 3) @ coef
    fit = PolynomialCompensator(order=3).fit(q, dq)
    assert np.array_equal(fit.predict(q_new), expected)
    assert np.array_equal(PolynomialCompensator(order=3, inputs="sin", ridge=0.0).fit(q, dq).predict(q_new),
                          expected)


def test_polynomial_all_reencoded_without_ridge_is_lstsq_on_explicit_monomials(rng):
    """Same feature span, both solved by SVD least squares on a well-conditioned 60 x 10 problem: equal to
    1e-12 of the largest prediction (rounding of the two solves' different term orders)."""
    q = rng.uniform(-1.0, 1.0, (60, 3)) + [0.3, 2.9, -1.0]
    q_new = rng.uniform(-1.0, 1.0, (20, 3)) + [0.3, 2.9, -1.0]
    dq = 1e-3 * np.stack([np.sin(q[:, 0] * q[:, 1]), np.cos(q[:, 2]), q[:, 0] ** 3], axis=1)
    old = old_lm_encoding(q, ("rad",) * 3)
    coef = np.linalg.lstsq(explicit_monomials(old(q), 2), dq, rcond=None)[0]
    expected = explicit_monomials(old(q_new), 2) @ coef
    fit = PolynomialCompensator(order=2, groups="all", inputs="reencoded").fit(q, dq)
    assert fit.groups_ == ((0, 1, 2),)
    np.testing.assert_allclose(fit.predict(q_new), expected, rtol=0, atol=1e-12 * np.abs(expected).max())


@pytest.mark.parametrize("inputs", ["reencoded", "sin"])
def test_polynomial_ridge_is_the_closed_form(rng, inputs):
    """``(F^T F + λ D)^-1 F^T y`` with ``λ = ridge P`` and ``D = diag(0, 1, ..., 1)`` (the constant free), on a
    tiny problem (P = 30, 6 terms, condition number ~10): the normal equations lose nothing there, so the
    augmented least squares must agree to 1e-10 relative."""
    q = rng.uniform(-1.0, 1.0, (30, 2)) + [0.5, -2.0]
    q_new = rng.uniform(-1.0, 1.0, (10, 2)) + [0.5, -2.0]
    dq = 1e-3 * np.stack([np.sin(2 * q[:, 0]) + q[:, 1], np.cos(q[:, 0] * q[:, 1])], axis=1)
    if inputs == "reencoded":
        standardise = old_lm_encoding(q, ("rad", "rad"))
    else:
        X = np.sin(q)

        def standardise(v):
            return (np.sin(v) - X.mean(axis=0)) / X.std(axis=0)

    F = explicit_monomials(standardise(q), 2)
    ridge = 0.05
    lam = ridge * len(q)
    D = np.diag([0.0] + [1.0] * (F.shape[1] - 1))
    coef = np.linalg.solve(F.T @ F + lam * D, F.T @ dq)
    expected = explicit_monomials(standardise(q_new), 2) @ coef
    fit = PolynomialCompensator(order=2, groups="all", inputs=inputs, ridge=ridge).fit(q, dq)
    np.testing.assert_allclose(fit.predict(q_new), expected, rtol=1e-10, atol=0)
    plain = PolynomialCompensator(order=2, groups="all", inputs=inputs).fit(q, dq)
    assert np.abs(fit.coefficients_[0][1:]).sum() < np.abs(plain.coefficients_[0][1:]).sum()  # it shrinks


def test_polynomial_order3_all_recovers_a_cubic_of_the_reencoded_inputs(rng):
    """84 terms from 144 poses, the targets exactly in the span: recovered to ~rounding of the SVD solve
    (1e-9 of the targets' size), also at poses it was not fitted on, also with a prismatic joint."""
    q, q_new = joints(rng, 144, prismatic=True), joints(rng, 40, prismatic=True)
    z = old_lm_encoding(q, UNITS_MM)

    def cubic(Z):
        return 1e-3 * np.stack([Z[:, 0] * Z[:, 1] * Z[:, 5] - 0.5 * Z[:, 2] ** 3 + Z[:, 3],
                                0.2 + Z[:, 4] ** 2 - Z[:, 0] * Z[:, 2], Z[:, 5] ** 3, Z[:, 1] * Z[:, 3] * Z[:, 4],
                                0.3 * Z[:, 0], Z[:, 2] ** 2 * Z[:, 5] + Z[:, 1]], axis=1)

    dq = cubic(z(q))
    fit = PolynomialCompensator(order=3, groups="all", inputs="reencoded").fit(q, dq, joint_units=UNITS_MM)
    assert fit.coefficients_[0].shape == (84, 6)
    expected = cubic(z(q_new))
    np.testing.assert_allclose(fit.predict(q_new), expected, rtol=0, atol=1e-9 * np.abs(expected).max())
    assert not hasattr(fit, "input_mean_")  # the sin-only real-time path cannot mistake it for a sin fit


def test_polynomial_refuses_bad_options_and_shapes(rng):
    q = joints(rng, 30)
    with pytest.raises(ValueError, match="inputs"):
        PolynomialCompensator(inputs="cos").fit(q, corrections(q))
    with pytest.raises(ValueError, match="ridge"):
        PolynomialCompensator(ridge=-1.0).fit(q, corrections(q))
    with pytest.raises(ValueError, match="groups"):
        PolynomialCompensator(groups="every").fit(q, corrections(q))
    with pytest.raises(ValueError, match=r"\(30, 6\) and \(30, 5\)"):
        PolynomialCompensator().fit(q, corrections(q)[:, :5])


# ------------------------------------------------------------------------------------- GP and MLP
def smooth_2joint(rng, P):
    """A smooth 2-joint correction (mrad) over ±1 rad about (0.5, 2.8) rad (joint 2 crossing ±π/2 and near π)."""
    q = rng.uniform(-1.0, 1.0, (P, 2)) + [0.5, 2.8]
    return q, 1e-3 * np.stack([np.sin(q[:, 0]) * np.cos(q[:, 1]), 0.5 + np.sin(q[:, 0] + 2 * q[:, 1])], axis=1)


def rms(a, axis=0):
    return np.sqrt(np.mean(np.square(a), axis=axis))


@pytest.mark.parametrize("per_joint", [False, True])
def test_gp_interpolates_within_its_noise_and_generalises(rng, per_joint):
    """Targets with 1e-6 rad of white noise: at the training points the posterior mean leaves a residual of
    at most the fitted noise (it is ``σ² (K + σ² I)^-1 y``; measured 0.6-1.0 times σ, so 1.5 σ is the bound),
    the fitted noise is the true one within a factor 2 (per joint, 80 samples), and on held-out points inside
    the training region the error is below 2 % of the mean predictor's (measured 0.1-0.2 %)."""
    q, f = smooth_2joint(rng, 80)
    q_new, f_new = smooth_2joint(rng, 200)
    dq = f + 1e-6 * rng.normal(size=f.shape)
    gp = GaussianProcessCompensator(kernel="rbf", n_restarts=1, seed=3, per_joint=per_joint).fit(q, dq)
    assert gp.noise_.shape == (2,)
    assert np.all(rms(gp.predict(q) - dq) <= 1.5 * gp.noise_)
    if per_joint:
        assert len(gp.models_) == 2
        assert np.all((gp.noise_ > 0.5e-6) & (gp.noise_ < 2e-6))
    assert np.all(rms(gp.predict(q_new) - f_new) < 0.02 * rms(f_new - dq.mean(axis=0)))
    mean, std = gp.predict(q_new[:7].reshape(7, 1, 2), return_std=True)
    assert mean.shape == std.shape == (7, 1, 2) and np.all(std > 0)
    again = GaussianProcessCompensator(kernel="rbf", n_restarts=1, seed=3, per_joint=per_joint).fit(q, dq)
    assert np.array_equal(again.predict(q_new), gp.predict(q_new))


@pytest.mark.filterwarnings("ignore::sklearn.exceptions.ConvergenceWarning")
@pytest.mark.parametrize("kernel", ["matern32", "matern52"])
def test_gp_matern_kernels_fit_and_rerun_identically(rng, kernel):
    q, f = smooth_2joint(rng, 60)
    q_new, f_new = smooth_2joint(rng, 100)
    a = GaussianProcessCompensator(kernel=kernel, n_restarts=1, seed=5).fit(q, f)
    b = GaussianProcessCompensator(kernel=kernel, n_restarts=1, seed=5).fit(q, f)
    assert np.array_equal(a.predict(q_new), b.predict(q_new))
    assert a.models_[0].kernel_.k1.k2.nu == {"matern32": 1.5, "matern52": 2.5}[kernel]
    assert np.all(rms(a.predict(q_new) - f_new) < 0.05 * rms(f_new - f.mean(axis=0)))  # measured < 1 %


def test_mlp_same_seed_same_numbers_and_learns_a_smooth_function(rng):
    """Same seed: bit-identical predictions (L-BFGS from the same initial weights is deterministic); another
    seed: other weights. Held-out error below 5 % of the mean predictor's (measured 0.5-1.4 % for 80 noise-free
    samples over five seeds), and the fit reports convergence."""
    q, f = smooth_2joint(rng, 80)
    q_new, f_new = smooth_2joint(rng, 200)
    a = MLPCompensator(hidden=(32,), alpha=1e-3, seed=11).fit(q, f)
    b = MLPCompensator(hidden=(32,), alpha=1e-3, seed=11).fit(q, f)
    assert np.array_equal(a.predict(q_new), b.predict(q_new))
    assert not np.array_equal(MLPCompensator(seed=12).fit(q, f).predict(q_new), a.predict(q_new))
    assert a.converged_ and 0 < a.n_iter_ < a.max_iter and a.fit_warnings_ == []
    assert np.all(rms(a.predict(q_new) - f_new) < 0.05 * rms(f_new - f.mean(axis=0)))


def test_mlp_non_convergence_is_reported_not_swallowed(rng):
    from sklearn.exceptions import ConvergenceWarning

    q, f = smooth_2joint(rng, 40)
    with pytest.warns(ConvergenceWarning):
        mlp = MLPCompensator(max_iter=3, seed=0).fit(q, f)
    assert not mlp.converged_ and mlp.n_iter_ == 3
    assert any(w.startswith("ConvergenceWarning") for w in mlp.fit_warnings_)
    res = mlp.compensate(np.broadcast_to(np.eye(4), (40, 4, 4)), q)
    assert np.all(res.status == "ok") and np.all(np.isfinite(res.q))


# ------------------------------------------------------------------------------- compensate and inputs
@pytest.fixture(scope="module")
def fitted():
    rng = np.random.default_rng(4)
    q = joints(rng, 60)
    dq = corrections(q)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return {
            "gp": GaussianProcessCompensator(n_restarts=0).fit(q, dq),
            "mlp": MLPCompensator(hidden=(8,), max_iter=200).fit(q, dq),
            "polynomial": PolynomialCompensator(order=2, groups="all", inputs="reencoded", ridge=1e-3).fit(q, dq),
        }


@pytest.mark.parametrize("name", ["gp", "mlp", "polynomial"])
def test_compensate_is_q0_plus_the_prediction_for_batches(fitted, name, rng):
    comp = fitted[name]
    q0 = joints(rng, 6).reshape(2, 3, 6)
    T = np.broadcast_to(np.eye(4), (2, 3, 4, 4))
    res = comp.compensate(T, q0)
    assert isinstance(res, CompensationResult)
    assert res.q.shape == res.dq.shape == (2, 3, 6) and res.status.shape == (2, 3)
    assert np.all(res.status == "ok") and np.all(res.success)
    np.testing.assert_allclose(res.dq, comp.predict(q0), rtol=0, atol=0)
    np.testing.assert_allclose(res.q, q0 + comp.predict(q0), rtol=0, atol=0)
    np.testing.assert_allclose(comp.predict(q0).reshape(6, 6), comp.predict(q0.reshape(6, 6)), rtol=1e-13,
                               atol=1e-18)  # batching changes nothing but, for sklearn's GEMMs, rounding
    one = comp.compensate(np.eye(4), q0[0, 0])  # one pose, no batch axis
    assert one.q.shape == (6,) and one.status.shape == ()
    broadcast = comp.compensate(np.eye(4), q0)  # one pose matrix for many joint rows
    assert broadcast.q.shape == (2, 3, 6)


@pytest.mark.parametrize("name", ["gp", "mlp", "polynomial"])
def test_mismatched_shapes_are_refused_naming_them(fitted, name, rng):
    comp = fitted[name]
    with pytest.raises(ValueError, match=r"\(5, 4\)"):
        comp.predict(np.zeros((5, 4)))
    with pytest.raises(ValueError, match=r"\(5, 4\)"):
        comp.compensate(np.broadcast_to(np.eye(4), (5, 4, 4)), np.zeros((5, 4)))
    with pytest.raises(ValueError, match=r"\(5, 3, 3\)"):
        comp.compensate(np.zeros((5, 3, 3)), np.zeros((5, 6)))
    with pytest.raises(ValueError, match=r"shape"):  # T (2, 4, 4) and q0 (3, 6) do not broadcast
        comp.compensate(np.broadcast_to(np.eye(4), (2, 4, 4)), np.zeros((3, 6)))
    unfitted = type(comp)(**({"order": 2} if name == "polynomial" else {}))
    with pytest.raises(ValueError, match=r"\(10, 6\) and \(9, 6\)"):
        unfitted.fit(np.zeros((10, 6)), np.zeros((9, 6)))


def test_learned_estimators_refuse_bad_hyper_parameters_and_inputs(rng):
    q, f = smooth_2joint(rng, 20)
    with pytest.raises(ValueError, match="kernel"):
        GaussianProcessCompensator(kernel="linear").fit(q, f)
    with pytest.raises(ValueError, match="n_restarts"):
        GaussianProcessCompensator(n_restarts=-1).fit(q, f)
    for est in (GaussianProcessCompensator(seed=None), MLPCompensator(seed=None)):
        with pytest.raises(ValueError, match="seed"):  # no randomness without an explicit seed
            est.fit(q, f)
    with pytest.raises(ValueError, match="hidden"):
        MLPCompensator(hidden=(0,)).fit(q, f)
    with pytest.raises(ValueError, match="finite"):
        MLPCompensator().fit(np.where(q > 1.0, np.nan, q), f)
    with pytest.raises(ValueError, match="joint_units"):
        MLPCompensator().fit(q, f, joint_units=("rad", "deg"))
    with pytest.raises(ValueError, match=r"\(3, 7\)"):
        JointEncoder().fit(q).transform(np.zeros((3, 7)))


def test_sklearn_is_imported_lazily_and_is_a_declared_dependency():
    code = ("import sys, invcal, invcal.compensate.regression, invcal.compensate.polynomial, "
            "invcal.compensate.encoding, invcal.compensate.pisigma; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] == 'sklearn'))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    assert out.stdout.strip() == "[]"
    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    assert "scikit-learn>=1.3" in deps


def test_wrap_angle_is_re_exported_where_it_was():
    from invcal.compensate import pisigma

    assert pisigma.wrap_angle is wrap_angle
