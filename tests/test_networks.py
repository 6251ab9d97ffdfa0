"""Pi-sigma networks, the polynomial reference and the hybrid."""

import json

import numpy as np
import pytest

from invcal.compensate.pisigma import (
    PiSigma,
    network_output,
    product_except,
    units,
    weight_gradient,
)
from invcal.compensate.polynomial import PolynomialCompensator, monomials


def data(rng, P=144):
    """Smooth corrections of a few mrad that a pi-sigma network can represent:
    products of two linear forms in x = sin(q)."""
    q = rng.uniform(-1.0, 1.0, (P, 6)) + np.array([0.4, -2.9, -0.2, 1.6, -1.2, 3.0])
    X = np.sin(q)
    a, b = rng.normal(size=(2, 6, 6))
    dq = 1e-3 * (1.0 + 0.3 * X @ a.T) * (0.5 + 0.2 * X @ b.T)
    return q, dq


def test_weight_gradient_against_central_differences():
    rng = np.random.default_rng(0)
    W = rng.normal(size=(6, 7))
    Xa = np.concatenate([rng.normal(size=(30, 6)), np.ones((30, 1))], axis=1)
    t = rng.normal(size=30)

    def loss(W):
        return 0.5 * np.mean((network_output(W, Xa) - t) ** 2)

    G = weight_gradient(W, Xa, t)
    # central differences, step 1e-6 on weights of order 1: truncation ~1e-12
    # times the third derivative, rounding ~1e-16 |loss| / 1e-6; 1e-6 relative bounds both
    h = 1e-6
    fd = np.zeros_like(W)
    for idx in np.ndindex(W.shape):
        E = np.zeros_like(W)
        E[idx] = h
        fd[idx] = (loss(W + E) - loss(W - E)) / (2 * h)
    assert np.abs(G - fd).max() <= 1e-6 * np.abs(fd).max()
    # the single-unit rows the LMS training steps with are the same rows (same products, one unit at a time)
    for k in range(W.shape[0]):
        row, others = weight_gradient(W, Xa, t, unit=k)
        np.testing.assert_allclose(row, G[k], rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(others, product_except(units(W, Xa))[:, k], rtol=1e-14)
    # the leave-one-out products are exact, also with a zero unit
    H = units(W, Xa)
    H[0, 2] = 0.0
    np.testing.assert_allclose(product_except(H)[0, 2], np.prod(np.delete(H[0], 2)), rtol=1e-14)


@pytest.mark.parametrize("training, epochs, fraction", [("lms", 500, 0.7), ("lm", 60, 0.25)])
def test_training_is_deterministic_and_learns(training, epochs, fraction):
    q, dq = data(np.random.default_rng(1))
    a = PiSigma(training=training, epochs=epochs, seed=3).fit(q, dq)
    b = PiSigma(training=training, epochs=epochs, seed=3).fit(q, dq)
    np.testing.assert_array_equal(a.weights_, b.weights_)
    assert a.n_weights == 252 and a.weights_.shape == (6, 6, 7)
    curve = a.learning_curve_
    assert curve.shape == (epochs + 1, 6)
    # every network learns: its final RMS error (deg) is a fraction of the
    # spread of its targets. LMS is slow (as in the paper's Fig. 4: 500 epochs
    # take it below 0.7 of the spread); LM, on its re-encoded inputs in which
    # these targets are no longer exact products, gets below a quarter.
    spread = np.degrees(dq.std(axis=0))
    assert np.all(curve[-1] < fraction * spread)
    if training == "lm":  # LM never accepts a step that raises the error
        assert np.all(np.diff(curve, axis=0) <= 1e-15)


def test_save_and_load_round_trip(tmp_path):
    q, dq = data(np.random.default_rng(2))
    net = PiSigma(training="lm", epochs=20).fit(q, dq)
    path = tmp_path / "net.json"
    net.save(path)
    text = path.read_text()
    assert json.loads(text)["format"] == "invcal.compensate.pisigma/1"  # plain JSON, no pickle
    back = PiSigma.load(path)
    np.testing.assert_array_equal(back.predict(q), net.predict(q))
    (tmp_path / "bad.json").write_text('{"format": "other"}')
    with pytest.raises(ValueError, match="not an invcal pi-sigma"):
        PiSigma.load(tmp_path / "bad.json")


def test_polynomial_recovers_a_polynomial_exactly():
    rng = np.random.default_rng(4)
    q = rng.uniform(-1.2, 1.2, (200, 6))
    X = np.sin(q)
    Xs = (X - X.mean(axis=0)) / X.std(axis=0)
    # a target that is a degree-6 polynomial of the standardised sines of joints 1-3
    coef = rng.normal(size=(monomials(Xs[:, :3], 6).shape[1], 3))
    dq = np.zeros((200, 6))
    dq[:, :3] = monomials(Xs[:, :3], 6) @ coef
    fit = PolynomialCompensator().fit(q, dq)
    # 84 unknowns from 200 samples: recovered to rounding of the (conditioned) least-squares solve
    assert np.abs(fit.predict(q) - dq).max() < 1e-8 * np.abs(dq).max()
    assert monomials(Xs[:, :3], 6).shape[1] == 84
