"""The interior dip probe of the sparse engine without factorisations (issue 10).

``DipDetector`` probes the determinant inside each segment; on the sparse engine it first
estimates the log-determinants from the factors the step already made
(``_SparseWorkspace.estimated_logdets``: Arnoldi on ``I - B_ref^-1 B(a)``) and factorises
the samples only when the estimate does not rule a dip out. These tests check the
estimate against independent determinants, that regular branches need no probe
factorisation, and that every diagram finds the same special points as a run that
forces the factorising probe (``detectors._DIP_PROBE = "factor"``).
"""

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

import flexkin.continuation.detectors as D
from flexkin.continuation import ANMContinuer, ANMOptions, Problem, explore
from flexkin.continuation._sparse import KRYLOV_CHECK_TOL, krylov_logdet
from flexkin.errors import InputError
from flexkin.models import (Beam, Bratu1D, Bratu2D, ThreeUS, circle, screw_motion_branches,
                            screw_motion_state, vertical)


_ORIG_INIT = D.DipDetector.__init__


class _Recorder:
    """Collects the DipDetectors made while it is installed (their probe counts)."""

    def __init__(self, monkeypatch):
        self.made = []
        orig = _ORIG_INIT
        rec = self

        def init(self, *a, **k):
            orig(self, *a, **k)
            rec.made.append(self)
        monkeypatch.setattr(D.DipDetector, "__init__", init)

    def total(self, key):
        return sum(d.probe_counts[key] for d in self.made)


def _unit(rng, m):
    v = rng.standard_normal(m)
    return v / np.linalg.norm(v)


# --- the estimate itself ---------------------------------------------------------------

@pytest.mark.parametrize("rank", [1, 3])
def test_krylov_logdet_is_exact_for_a_low_rank_change(rank):
    """B = B0 + (change of `rank` columns): the Krylov space of E = I - B0^-1 B becomes
    invariant at dimension <= rank + 1, and there the estimate is log|det B| -
    log|det B0| to rounding (reference: numpy's dense slogdet of both)."""
    rng = np.random.default_rng(1)
    m = 120
    B0 = sp.random(m, m, density=0.03, random_state=2) + sp.diags(np.full(m, 4.0))
    B0 = sp.csc_matrix(B0)
    dB = sp.lil_matrix((m, m))
    for j in rng.choice(m, rank, replace=False):
        dB[:, j] = rng.standard_normal((m, 1))
    B = sp.csc_matrix(B0 + dB)
    lu0 = spla.splu(B0)
    est, settled, k, _ = krylov_logdet(lu0, B, _unit(rng, m), tol=0.0)  # (to the breakdown)
    exact = np.linalg.slogdet(B.toarray())[1] - np.linalg.slogdet(B0.toarray())[1]
    assert settled and k <= rank + 1
    assert abs(est - exact) <= 1e-9 * max(1.0, abs(exact))


def test_krylov_logdet_sees_a_nearly_singular_matrix():
    """A near-singular B (one eigenvalue of B0^-1 B of 1e-6, the others 1 + 0.01 N(0, 1)):
    the estimate finds the outlier, log 1e-6 = -13.8 to 0.05; what it misses is the sum
    of the small logs of the bulk (about 0.01 sqrt(m) = 0.14 here)."""
    rng = np.random.default_rng(3)
    m = 200
    Q, _ = np.linalg.qr(rng.standard_normal((m, m)))
    lam = 1.0 + 0.01 * rng.standard_normal(m)
    lam[7] = 1e-6
    B0 = sp.csc_matrix(np.eye(m))
    B = sp.csc_matrix(Q @ np.diag(lam) @ Q.T)
    est, settled, _, mu = krylov_logdet(spla.splu(B0), B, _unit(rng, m))
    bulk = float(np.sum(np.log(np.abs(np.delete(lam, 7)))))
    assert settled
    assert abs(est - np.log(1e-6)) <= 0.05
    assert abs(mu - 1e-6) <= 1e-7
    assert abs(est - (np.log(1e-6) + bulk)) <= abs(bulk) + 0.05


def test_estimates_agree_with_factorised_logdets_on_bratu():
    """Where the estimate is conclusive it agrees with the sparse LU's log|det| at the
    same samples to the check's tolerance (1-D Bratu, n = 400, lower branch)."""
    p = Bratu1D(400).problem()
    cont = ANMContinuer(p, np.zeros(p.n), 0.0,
                        options=ANMOptions(bifurcations="record", lam_range=(0.0, 3.3),
                                           max_step=2.0))
    checked = 0
    while cont.step() is not None:
        if len(cont.segments) < 2:
            continue
        # (after a step: ws.lu factors its start = the previous segment's end, ws.lu_prev
        # the previous segment's start)
        seg = cont.segments[-2]
        a = D.DIP_SAMPLES * seg.a_max
        est, exact = np.empty(a.size), np.empty(a.size)
        refs = [(0.0, cont.ws.lu_prev), (seg.a_max, cont.ws.lu)]
        ok = cont._probe.estimated_logdets(seg.coeffs, a, refs, est)
        cont._probe.bordered_logdets(seg.coeffs, a, exact)
        if ok.all():
            checked += 1
            assert np.max(np.abs(est - exact)) <= KRYLOV_CHECK_TOL
    assert checked >= 5


def test_probe_option_is_validated():
    p = Bratu1D(300).problem()
    cont = ANMContinuer(p, np.zeros(p.n), 0.0)
    with pytest.raises(InputError, match="`probe` must be one of"):
        D.DipDetector(cont, probe="lu")


# --- no factorisation on regular branches ---------------------------------------------

@pytest.mark.parametrize("model, lam_max", [(Bratu1D(1000), 3.4), (Bratu2D(20), 6.6)],
                         ids=["bratu1d", "bratu2d"])
def test_regular_lower_branch_probes_without_factorisations(model, lam_max, monkeypatch):
    """On the lower Bratu branches (no special point but the fold, determinant regular)
    most segments are probed from the step's own factors: the probe factorises at most
    one segment in four (a long first step may fail the a posteriori check)."""
    rec = _Recorder(monkeypatch)
    cont = ANMContinuer(model.problem(), np.zeros(model.n), 0.0,
                        options=ANMOptions(bifurcations="record", lam_range=(0.0, lam_max),
                                           max_steps=60, max_step=0.1 * np.sqrt(model.n)))
    cont.run()
    segs = rec.total("segments")
    assert segs >= 5
    assert rec.total("estimated") >= 0.75 * segs
    assert rec.total("factorisations") <= 3 * 0.25 * segs


# --- the same special points as the factorising probe ----------------------------------

def _points(dg):
    pts = [((p.kind, float(p.lam)), p.U) for p in dg.points if p.kind != "start"]
    return sorted(pts, key=lambda q: (q[0], tuple(np.round(q[1], 6))))


def _same(a, b, tol=1e-8):
    assert [k for k, _ in a] == [k for k, _ in b] or \
        [k[0] for k, _ in a] == [k[0] for k, _ in b]
    assert len(a) == len(b)
    for (ka, Ua), (kb, Ub) in zip(a, b):
        assert ka[0] == kb[0]
        assert abs(ka[1] - kb[1]) <= tol
        assert np.max(np.abs(Ua - Ub)) <= tol


def _both(monkeypatch, run):
    """``run()`` with the estimating probe and with the factorising one; the points."""
    out = []
    for probe in ("estimate", "factor"):
        rec = _Recorder(monkeypatch)
        monkeypatch.setattr(D, "_DIP_PROBE", probe)
        out.append((run(), rec))
    return out


R, ALPHA = 10.0, np.pi / 2


@pytest.mark.parametrize("engine", ["dense", "sparse"])
def test_3us_vertical_diagram_same_points(monkeypatch, engine):
    """The 3-US vertical diagram (its two multiple points at z = 0 are even crossings),
    on the dense engine (compiled LU probes, unchanged) and forced onto the sparse one:
    the same branches and special points with either probe."""
    p = ThreeUS(R, ALPHA).problem(vertical(rho=0.0, phi=0.0)).with_jacobian(engine)
    u0 = screw_motion_state(*screw_motion_branches(5.0, R, ALPHA)["plus_zero"])
    (de, re), (df, rf) = _both(monkeypatch, lambda: explore(p, u0, 5.0, lam_range=(-20.0, 20.0)))
    assert len(de.branches) == len(df.branches) == 17
    _same(_points(de), _points(df))
    assert sum(b.kind == "multiple bifurcation" for b in de.bifurcation_points) == 2
    if engine == "dense":
        assert re.total("estimated") == 0  # (the dense engine keeps its compiled LU)
    else:
        assert re.total("estimated") > 0.5 * re.total("segments")
        assert re.total("factorisations") < rf.total("factorisations")


@pytest.mark.slow
def test_3us_circle_diagram_same_points_on_the_sparse_engine(monkeypatch):
    """The 3-US circle diagram forced onto the sparse engine: the same 24 crossings."""
    m = ThreeUS(R, ALPHA)
    p = m.problem(circle(10.0, 10.0)).with_jacobian("sparse")
    (de, _), (df, _) = _both(monkeypatch,
                             lambda: explore(p, m.gyration(np.pi / 6, (1, 1, 1)), np.pi / 6))
    _same(_points(de), _points(df))
    assert len(_points(de)) == 24


@pytest.mark.slow
def test_3us_circle_diagram_same_points_dense(monkeypatch):
    m = ThreeUS(R, ALPHA)
    p = m.problem(circle(10.0, 10.0))
    (de, _), (df, _) = _both(monkeypatch,
                             lambda: explore(p, m.gyration(np.pi / 6, (1, 1, 1)), np.pi / 6))
    _same(_points(de), _points(df))
    assert len(_points(de)) == 24


def test_beam_diagram_same_points(monkeypatch):
    """The beam's pitchfork and both post-buckled branches on the sparse engine."""
    p = Beam(N=40).problem().with_jacobian("sparse")
    (de, _), (df, _) = _both(monkeypatch,
                             lambda: explore(p, np.zeros(40), 0.0, lam_range=(0.0, 4.0)))
    _same(_points(de), _points(df))
    assert len(de.branches) == len(df.branches) == 4


@pytest.mark.parametrize("model, steps, crossings",
                         [pytest.param(Bratu1D(300), 80, 0, id="bratu1d"),
                          pytest.param(Bratu2D(15), 80, 0, id="bratu2d-15"),
                          pytest.param(Bratu2D(30), 40, 1, id="bratu2d-30",
                                       marks=pytest.mark.slow)])
def test_bratu_branch_same_points(monkeypatch, model, steps, crossings):
    """The Bratu branch from (0, 0) through the fold onto the upper branch (where the
    bordered matrix becomes badly scaled; in 2-D at N = 30 (slow) the upper branch has a multiple
    bifurcation, a double mode of the square that the determinant only touches: an even
    crossing, and a simple one): the same special points and the same end with either
    probe."""
    def run():
        cont = ANMContinuer(model.problem(), np.zeros(model.n), 0.0,
                            options=ANMOptions(bifurcations="record", max_steps=steps))
        br = cont.run()
        return br, cont.bifurcations
    (e, re), (f, _) = _both(monkeypatch, run)
    (be, pe), (bf, pf) = e, f
    assert be.termination == bf.termination
    assert len(be.folds) == len(bf.folds) >= 1
    assert [q.kind for q in pe] == [q.kind for q in pf]
    assert [q.info["detected_by"] for q in pe] == [q.info["detected_by"] for q in pf]
    assert sum(q.info["detected_by"] == "determinant minimum (even crossing)"
               for q in pe) == crossings
    for q, r in zip(pe, pf):
        assert np.max(np.abs(q.U - r.U)) <= 1e-8
    np.testing.assert_allclose(be.segments[-1].end, bf.segments[-1].end, atol=1e-8)
    assert re.total("estimated") > 0


def _two_pitchforks(nb=300):
    """Two identical pitchforks ``p (lam - 1) - p^3`` at lam = 1 on the trivial branch,
    coupled to a 1-D Bratu background of ``nb`` unknowns: ``det R_u ~ (lam - 1)^2``,
    an even crossing (kernel of dimension 3 of the n x (n+1) Jacobian)."""
    h = 1.0 / (nb + 1)

    def res(u, lam):
        q = u[:2]
        b = u[2:]
        return np.concatenate([q * (lam - 1.0) - q ** 3,
                               np.diff(np.pad(b, 1), 2) + (h * h) * lam * np.exp(b)])
    return Problem(res, nb + 2, jacobian="sparse")


def test_synthetic_even_crossing_is_found_on_the_sparse_engine(monkeypatch):
    """The even crossing lies inside a segment (steps of at most 0.6): the estimate does
    not rule it out, the samples are factorised, and the point is found at lam = 1 as
    with the factorising probe."""
    p = _two_pitchforks()

    def run():
        cont = ANMContinuer(p, np.zeros(p.n), 0.0,
                            options=ANMOptions(bifurcations="record", lam_range=(0.0, 2.5),
                                               max_step=0.6))
        cont.run()
        return cont.bifurcations
    (pe, re), (pf, _) = _both(monkeypatch, run)
    assert len(pe) == len(pf) == 1
    assert pe[0].kind == pf[0].kind == "multiple bifurcation"
    assert pe[0].info["detected_by"] == "determinant minimum (even crossing)"
    assert pe[0].info["kernel_dim"] == 3
    assert abs(pe[0].U[-1] - 1.0) <= 1e-10
    assert np.max(np.abs(pe[0].U - pf[0].U)) <= 1e-12
    # (the estimate did not rule it out: the factorised samples decided)
    assert re.total("near") + re.total("fallback") >= 1
    assert re.total("estimated") >= 1


# --- the sparse Jacobian accessor (issue 10: jacobian_U was dense on the sparse engine) ---

@pytest.mark.parametrize("engine", ["sparse", "dense"])
def test_jacobian_U_sparse_accessor(engine):
    """``jacobian_U(U, sparse=True)`` gives a CSR array with the tape's structure (3 n - 2
    entries of the tridiagonal R_u plus the n of R_lam for 1-D Bratu), equal to the
    closed-form Jacobian; the default still returns the dense array."""
    n = 300
    b = Bratu1D(n)
    p = b.problem(jacobian=engine)
    rng = np.random.default_rng(5)
    u = 0.3 * rng.standard_normal(n)
    lam = 1.7
    U = np.append(u, lam)
    r, J = p.jacobian_U(U, sparse=True)
    assert sp.issparse(J) and J.format == "csr" and J.shape == (n, n + 1)
    assert J.nnz == (3 * n - 2) + n
    h2 = b.h ** 2
    ref = sp.diags([np.ones(n - 1), -2.0 + h2 * lam * np.exp(u), np.ones(n - 1)], [-1, 0, 1])
    ref = sp.hstack([ref, (h2 * np.exp(u))[:, None]]).toarray()
    np.testing.assert_allclose(J.toarray(), ref, rtol=1e-14, atol=1e-15)
    r2, Jd = p.jacobian_U(U)
    assert isinstance(Jd, np.ndarray) and Jd.shape == (n, n + 1)
    np.testing.assert_array_equal(Jd, J.toarray())
    np.testing.assert_array_equal(r, r2)


def test_jacobian_U_sparse_flag_is_validated():
    from flexkin.errors import InputTypeError
    p = Bratu1D(300).problem()
    with pytest.raises(InputTypeError, match="`sparse` must be a bool"):
        p.jacobian_U(np.zeros(301), sparse="yes")


# --- explore on the beam without lam_range (issue 10: Beam(N=1000) did not finish) ------

def test_beam_explore_without_lam_range_steps_over_every_buckling_load():
    """The mechanism behind the unbounded beam exploration, at N = 10: the trivial branch
    theta = 0 is a straight line, its series is exact, so each step is max_step = 1000
    long; the chain's N buckling loads P_k (eigenvalues of the linearised energy form
    D^T C D / g, computed here with numpy) all lie inside the first step, an even number
    of determinant sign changes: no bifurcation is seen and both directions run the whole
    step budget out to |P| = max_steps * max_step. (At larger N the loads above 1000 are
    found, each spawning post-buckled branches that run to the budget too: about
    max_branches * max_steps steps.) With lam_range = (0, 4) the first load is found."""
    N = 10
    b = Beam(N)
    c = 2.0 * np.ones(N)
    c[1:] = 1.0  # l k_j / EI
    D = np.eye(N) - np.eye(N, k=-1)
    P_k = np.linalg.eigvalsh(D.T @ np.diag(c) @ D) / (b.l ** 2 / b.EI)
    assert abs(P_k[0] - b.buckling_load()) <= 1e-9 * P_k[0]
    assert P_k[-1] < 4.0 * N ** 2 * b.EI / b.L ** 2 < 1000.0 and N % 2 == 0
    p = b.problem()
    dg = explore(p, np.zeros(N), 0.0, max_steps=50)
    assert not [q for q in dg.points if "bifurcation" in q.kind]
    assert len(dg.branches) == 2
    for br in dg.branches:
        assert br.branch.termination.name == "MAX_STEPS"
        assert abs(abs(br.branch.segments[-1].end[-1]) - 50 * 1000.0) <= 1e-6
    dg = explore(p, np.zeros(N), 0.0, lam_range=(0.0, 4.0))
    bif = [q for q in dg.points if "bifurcation" in q.kind]
    assert len(bif) == 1 and abs(bif[0].lam - P_k[0]) <= 1e-9
