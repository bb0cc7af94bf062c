"""The Bratu problems (issue 10, item 1): folds against the continuum values and the engine.

* ``Bratu1D.extended_fold`` / ``Bratu2D.extended_fold`` (Newton on the extended
  system with SuperLU, no engine code) are checked to be folds (``R = 0``,
  ``R_u v = 0``, by a dense numpy computation here), and to converge to the
  continuum fold at second order in ``h``: the order fitted by least squares on
  log-log, the value extrapolated (Richardson, eliminating ``h^2`` and ``h^4``)
  against the continuum value (1-D: the closed form ``8 (a^2 - 1)``, ``a = coth a``,
  recomputed here; 2-D: the literature value 6.80812442, known to 9 digits);
* the engine's fold (``continue_branch`` from ``u = 0, lam = 0``) against the
  extended solve, at small sizes by default (the dense engine, ``jacobian="auto"``
  below n = 200), up to n = 10,000 (the sparse engine) slow-marked;
* bad input.
"""

import math
import pickle

import numpy as np
import pytest
from scipy.optimize import brentq

from flexkin.continuation import continue_branch
from flexkin.errors import InputError, InputTypeError
from flexkin.models import Bratu1D, Bratu2D

LAM1 = 3.513830719125161  # the issue's continuum value, checked against the closed form below
LAM2 = 6.80812442          # Boyd (1986), 9 significant digits


def dense_laplacian_1d(n):
    """Second differences times h^2 (1, -2, 1), written independently of the model."""
    return np.diag(-2.0 * np.ones(n)) + np.diag(np.ones(n - 1), 1) + np.diag(np.ones(n - 1), -1)


def dense_laplacian_2d(N):
    """The 5-point stencil times h^2 on the row-major N x N grid, entry by entry."""
    A = np.zeros((N * N, N * N))
    for i in range(N):
        for j in range(N):
            k = i * N + j
            A[k, k] = -4.0
            for di, dj in ((-1, 0), (1, 0), (0, -1), (0, 1)):
                if 0 <= i + di < N and 0 <= j + dj < N:
                    A[k, (i + di) * N + j + dj] = 1.0
    return A


def fitted_order(ns, lams, ref):
    h = 1.0 / (np.asarray(ns, dtype=float) + 1.0)
    return float(np.polyfit(np.log(h), np.log(np.abs(np.asarray(lams) - ref)), 1)[0])


def richardson(ns, lams):
    """lam(h) = lam* + c2 h^2 + c4 h^4 through three sizes: lam*."""
    h = 1.0 / (np.asarray(ns, dtype=float) + 1.0)
    return float(np.linalg.solve(np.stack([np.ones(3), h ** 2, h ** 4], 1), lams)[0])


# --- the continuum values -----------------------------------------------------------------
def test_the_1d_continuum_value_is_the_closed_form():
    a = brentq(lambda t: t - 1.0 / math.tanh(t), 1.0, 1.5, xtol=1e-16, rtol=1e-15)
    assert abs(8.0 * (a * a - 1.0) - LAM1) <= 4e-16 * LAM1
    assert Bratu1D.continuum_fold() == LAM1 and Bratu2D.continuum_fold() == LAM2


# --- the extended solve is a fold --------------------------------------------------------
@pytest.mark.parametrize("model, A", [(Bratu1D(10), dense_laplacian_1d(10)),
                                      (Bratu1D(60), dense_laplacian_1d(60)),
                                      (Bratu2D(7), dense_laplacian_2d(7))])
def test_the_extended_solve_is_a_fold(model, A):
    u, lam, v = model.extended_fold()
    h2 = model.h ** 2
    assert np.max(np.abs(A @ u + h2 * lam * np.exp(u))) <= 1e-14
    J = A + h2 * lam * np.diag(np.exp(u))
    assert abs(np.linalg.norm(v) - 1.0) <= 1e-14 and v.sum() > 0
    assert np.max(np.abs(J @ v)) <= 1e-13
    s = np.linalg.svd(J, compute_uv=False)
    assert s[-1] <= 1e-12 * s[0] and s[-2] >= 1e-3 * s[0]  # a simple zero singular value
    # a fold, not a bifurcation: R_lam is not in the range of J (psi^T R_lam != 0)
    psi = np.linalg.svd(J)[0][:, -1]
    assert abs(psi @ (h2 * np.exp(u))) >= 1e-3 * h2 * np.linalg.norm(np.exp(u))


def test_the_1d_extended_solve_at_n_10_is_the_issue_value():
    # the fold from scipy.optimize.fsolve in tests/test_accuracy_bratu.py (unscaled residual)
    assert abs(Bratu1D(10).extended_fold()[1] - 3.4986839365868) <= 1e-12


# --- second-order convergence to the continuum fold ---------------------------------------
def test_1d_fold_converges_at_second_order():
    ns = [10, 20, 40, 80, 160, 320]
    lams = [Bratu1D(n).extended_fold()[1] for n in ns]
    assert all(x < LAM1 for x in lams)  # from below, monotonically
    assert np.all(np.diff(lams) > 0)
    assert 1.9 <= fitted_order(ns, lams, LAM1) <= 2.1
    # measured: 5e-13 (h^6 and rounding)
    assert abs(richardson(ns[-3:], lams[-3:]) - LAM1) <= 1e-11


def test_2d_fold_converges_at_second_order():
    ns = [10, 20, 40]
    lams = [Bratu2D(N).extended_fold()[1] for N in ns]
    assert all(x < LAM2 for x in lams) and np.all(np.diff(lams) > 0)
    assert 1.9 <= fitted_order(ns, lams, LAM2) <= 2.1
    assert abs(richardson(ns, lams) - LAM2) <= 1e-7  # measured: 4.4e-8


@pytest.mark.slow
def test_1d_fold_converges_at_second_order_up_to_n_10000():
    ns = [10, 31, 100, 316, 1000, 3162, 10000]
    lams = [Bratu1D(n).extended_fold()[1] for n in ns]
    assert np.all(np.diff(lams) > 0)
    assert 1.9 <= fitted_order(ns, lams, LAM1) <= 2.1
    # error at n = 10,000: -1.83e-8 = -1.828 h^2; the extrapolation is at rounding (measured 1e-13)
    assert abs(lams[-1] - LAM1 + 1.828 * (1.0 / 10001) ** 2) <= 1e-11
    assert abs(richardson(ns[-5:-2], lams[-5:-2]) - LAM1) <= 1e-11


@pytest.mark.slow
def test_2d_fold_converges_at_second_order_up_to_n_10000():
    ns = [10, 20, 25, 50, 100]
    lams = dict(zip(ns, (Bratu2D(N).extended_fold()[1] for N in ns)))
    assert 1.9 <= fitted_order([10, 20, 50, 100], [lams[N] for N in (10, 20, 50, 100)],
                               LAM2) <= 2.1
    # the literature value has 9 digits (+-5e-9); measured difference 2.8e-9
    assert abs(richardson([25, 50, 100], [lams[25], lams[50], lams[100]]) - LAM2) <= 1e-8


# --- the engine's fold against the extended solve ------------------------------------------
def engine_fold(model, **kw):
    b = continue_branch(model.problem(**kw), np.zeros(model.n), 0.0, lam_range=(-1.0, 10.0),
                        max_steps=80)
    assert len(b.folds) == 1, (b.folds, b.rejected, b.message)
    return b.folds[0]


@pytest.mark.parametrize("model", [Bratu1D(10), Bratu1D(50), Bratu1D(50, "matrix"),
                                   Bratu1D(30, "loop"), Bratu2D(4), Bratu2D(6, "matrix"),
                                   Bratu2D(5, "loop"), Bratu2D(8)],
                         ids=lambda m: f"{type(m).__name__}-{m.n}-{m.form}")
def test_engine_fold_is_the_extended_fold(model, **kw):
    u, lam, _ = model.extended_fold()
    f = engine_fold(model, **kw)
    assert f.info["converged"] is True
    assert abs(f.lam - lam) <= 1e-9 * lam  # measured <= 1.3e-14
    assert np.max(np.abs(f.u - u)) <= 1e-9 * np.max(np.abs(u))


@pytest.mark.parametrize("model", [Bratu1D(50), Bratu2D(6), Bratu1D(40, "loop")],
                         ids=lambda m: f"{type(m).__name__}-{m.n}-{m.form}")
def test_sparse_engine_fold_is_the_extended_fold(model):
    test_engine_fold_is_the_extended_fold(model, jacobian="sparse")


@pytest.mark.slow
@pytest.mark.parametrize("model", [Bratu1D(100), Bratu1D(200), Bratu1D(400), Bratu2D(10),
                                   Bratu2D(15), Bratu2D(20)],
                         ids=lambda m: f"{type(m).__name__}-{m.n}")
def test_engine_fold_is_the_extended_fold_larger(model):
    test_engine_fold_is_the_extended_fold(model)


@pytest.mark.slow
@pytest.mark.parametrize("n", [1000, 10000])
def test_engine_fold_at_large_n(n):
    """The sparse engine (``jacobian="auto"`` picks it from n = 200 on a banded problem).

    Before the fold refinement's fix merged from h-sparse, the fold at n = 1000 was dropped
    as a non-converged "fold candidate" (the refinement's absolute tolerance on the root)."""
    model = Bratu1D(n)
    assert model.problem().sparse
    test_engine_fold_is_the_extended_fold(model)


# --- the three forms are one residual ---------------------------------------------------------
@pytest.mark.parametrize("cls, size, A", [(Bratu1D, 9, dense_laplacian_1d(9)),
                                          (Bratu2D, 4, dense_laplacian_2d(4))])
def test_the_forms_are_the_same_residual(cls, size, A):
    rng = np.random.default_rng(3)
    u = rng.normal(size=A.shape[0])
    lam = 2.7
    h2 = cls(size).h ** 2
    expected = A @ u + h2 * lam * np.exp(u)
    for form in ("stencil", "matrix", "loop"):
        p = cls(size, form).problem()
        assert np.max(np.abs(p.residual(u, lam) - expected)) <= 1e-14, form
        J = p.jacobian(u, lam)
        assert np.max(np.abs(J[:, :-1] - (A + h2 * lam * np.diag(np.exp(u))))) <= 1e-14, form
        assert np.max(np.abs(J[:, -1] - h2 * np.exp(u))) <= 1e-15, form


def test_problem_keywords_pass_through_and_pickle():
    p = Bratu1D(5).problem(lam_name="mu", name="mine")
    assert (p.lam_name, p.name, p.n) == ("mu", "mine", 5)
    q = Bratu2D(3).problem()
    assert q.state_names[1] == "u(1,2)" and q.params["N"] == 3
    r = pickle.loads(pickle.dumps(Bratu2D(3, "matrix").problem().func))
    assert np.allclose(r(np.zeros(9), 1.0), (1.0 / 16) * np.ones(9), rtol=0, atol=1e-15)
    with pytest.raises(TypeError):
        Bratu1D(5).problem(no_such_option=1)


# --- bad input ----------------------------------------------------------------------------------
@pytest.mark.parametrize("cls, name", [(Bratu1D, "n"), (Bratu2D, "N")])
@pytest.mark.parametrize("bad", [0, -3, 2.5, 10.0, True, "10", None, np.float64(4.0)])
def test_bad_size(cls, name, bad):
    with pytest.raises(InputError, match=f"`{name}` must be an integer"):
        cls(bad)


@pytest.mark.parametrize("cls", [Bratu1D, Bratu2D])
def test_bad_form(cls):
    with pytest.raises(InputError, match="`form` must be one of"):
        cls(4, "dense")
    with pytest.raises(InputTypeError, match="`form` must be a string"):
        cls(4, 1)


def test_models_are_frozen_and_sizes_normalised():
    b = Bratu1D(np.int64(7))
    assert type(b.n) is int and b.h == 1.0 / 8
    with pytest.raises(AttributeError):
        b.n = 8
    assert Bratu2D(3).n == 9 and Bratu2D(3).grid()[0].shape == (9,)


def test_the_readme_example_at_n_1000():
    """The README's large-problem example, as written there: the sparse engine is chosen by
    "auto", and the fold equals the model's independent extended-system solve."""
    from flexkin.continuation import continue_branch
    model = Bratu1D(1000)
    p = model.problem()
    assert p.sparse
    b = continue_branch(p, np.zeros(1000), 0.0, lam_range=(0.0, 4.0), max_steps=60)
    (fold,) = b.folds
    lam_x = model.extended_fold()[1]
    assert abs(fold.lam - lam_x) <= 1e-9 * lam_x
    h = 1.0 / 1001
    assert 0.0 < 3.513830719125161 - fold.lam < 2.0 * h * h  # below the continuum, O(h^2)
