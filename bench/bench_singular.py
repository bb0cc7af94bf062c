"""Measurements for continuation along curves of singular points (3-US, circle (10, 10)).

Run:  cd /work/main && PYTHONPATH=. python bench/bench_singular.py

Prints (no plots):

1. rank of ``[R_u R_lam]`` and ``R_u`` along the self-motion, and at the crossings;
2. conditioning of the bordered original vs extended Jacobians along the curve;
3. Gauss-Newton on R vs Newton on the extended system, iteration by iteration;
4. a full 2 pi circle of the self-motion: steps, time, anchors, accuracy, mu;
5. fixed anchors (no re-anchoring) along the circle;
6. the plain ANM on the original problem;
7. the other (sinusoidal) branch from random guesses; the 8 leg-mode curves;
8. the crossings located on both branches;
9. the per-step split of ``continue_singular`` on the 8 loops (CPU a step unprofiled, then
   cProfile shares of the compiled kernels, the residual bound, the per-step diagnostics,
   the closure test and the re-anchoring). ``--steps`` runs this part only.
"""

from __future__ import annotations

import time

import numpy as np

from flexkin.continuation import ANMContinuer, ANMOptions, ConvergenceError, solve
from flexkin.continuation.singular import (continue_singular, kernel_analysis, least_squares_corrector,
                                   singular_curve_problem, solve_singular)
from flexkin.models import ThreeUS, circle

TWO_PI = 2.0 * np.pi


def wrap(x):
    return np.mod(np.asarray(x) + np.pi, TWO_PI) - np.pi


def other_mode(m, phi):
    th = m.self_motion(phi)[..., 1::2]
    out = np.empty(np.shape(phi) + (6,))
    out[..., 0::2] = np.pi / 2 + 2.0 * np.arctan(m.L2 / m.L1 * np.sin(th))
    out[..., 1::2] = -th
    return out


def timed(f, repeat=5):
    f()
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        out = f()
        best = min(best, time.perf_counter() - t)
    return out, best


def step_split(m, p, eps=1e-6, phi0=0.4):
    """Section 9: where a step of ``continue_singular`` goes (the 8 leg-mode loops)."""
    import cProfile
    import itertools
    import pstats

    starts = [m.gyration(phi0, modes) for modes in itertools.product((0, 1), repeat=3)]

    def run():
        return sum(continue_singular(p, u, phi0, eps=eps).counters.steps for u in starts)

    run()
    best = np.inf
    for _ in range(5):
        c0 = time.process_time()
        steps = run()
        best = min(best, time.process_time() - c0)
    print(f"8 loops from phi = {phi0}, eps = {eps:g}: {steps} steps, best CPU {best:.3f} s, "
          f"{1e3 * best / steps:.3f} ms a step (unprofiled)")
    pr = cProfile.Profile()
    pr.enable()
    run()
    pr.disable()
    st = pstats.Stats(pr).stats

    def cum(name, suffix):
        return sum(v[3] for (f, _, nm), v in st.items() if nm == name and f.endswith(suffix))

    rows = [("ANM series kernel (compiled)", cum("anm_series", "_kernels.py")),
            ("step-end Newton correction (compiled)", cum("newton_bordered", "_kernels.py")),
            ("residual bound inside the step (anm._residual_bounded)",
             cum("_residual_bounded", "anm.py")),
            ("per-step diagnostics (singular._diagnostics)", cum("_diagnostics", "singular.py")),
            ("periodic closure test (singular._periodic_closure)",
             cum("_periodic_closure", "singular.py")),
            ("new extended problems (SingularCurveProblem.__init__)",
             cum("__init__", ("singular.py", "singular_system.py"))),
            ("whole ANM step (ANMContinuer.step)", cum("step", "anm.py")),
            ("whole continue_singular", cum("continue_singular", "singular.py"))]
    print("| part | profiled [s] | share of continue_singular |\n|---|---|---|")
    for lab, t in rows:
        print(f"| {lab} | {t:.3f} | {100 * t / rows[-1][1]:.0f} % |")


def main():
    import sys
    m = ThreeUS(R=10.0, alpha=np.pi / 2)
    if "--steps" in sys.argv[1:]:
        print("== 9. per-step split of continue_singular ==")
        step_split(m, m.problem(circle(rho=10.0, z=10.0)))
        return
    p = m.problem(circle(rho=10.0, z=10.0))
    phi0 = 0.3

    print("== 1. kernel analysis along the self-motion ==")
    print(f"{'phi':>8} {'res':>9} {'rank':>4} {'rank_u':>6} {'sv5(J)':>9} {'sv6(J)':>9} "
          f"{'sv5(Ru)':>9} {'sv6(Ru)':>9}")
    for phi in list((np.arange(6) + 0.37) * np.pi / 3) + [0.0, np.pi / 3, np.pi]:
        U = np.append(m.self_motion(phi), phi)
        ka = kernel_analysis(p, U)
        print(f"{phi:8.4f} {ka.residual:9.1e} {ka.rank:4d} {ka.rank_u:6d} {ka.sv[-2]:9.2e} "
              f"{ka.sv[-1]:9.2e} {ka.sv_u[-2]:9.2e} {ka.sv_u[-1]:9.2e}")

    print("\n== 2. conditioning: bordered original vs extended Jacobian (anchors at phi0) ==")
    ext, X0 = singular_curve_problem(p, np.append(m.self_motion(phi0), phi0))
    v = X0[ext.v_columns]
    print(f"{'phi':>8} {'cond [J;t]':>11} {'cond [F_X F_lam; t]':>20} {'sv_min F':>9}")
    for phi in phi0 + np.array([0.0, 0.2, 0.5, 0.7]):
        u = m.self_motion(phi)
        t = np.zeros(7)
        t[1::2] = 1.0
        t[-1] = 1.0
        t /= np.linalg.norm(t)
        J = p.jacobian(u, phi)
        X = np.append(ext.lift(u, v), phi)
        _, F = ext.jacobian_U(X)
        te = np.zeros(14)
        te[:6], te[-1] = t[:6], t[-1]
        sv = np.linalg.svd(F, compute_uv=False)
        print(f"{phi:8.4f} {np.linalg.cond(np.vstack([J, t])):11.2e} "
              f"{np.linalg.cond(np.vstack([F, te])):20.2e} {sv[-1]:9.3f}")

    print("\n== 3. correctors at phi = 0.3 from u* + 0.05 d ==")
    exact = m.self_motion(phi0)
    guess = exact + 0.05 * np.array([1.0, -0.5, 0.3, 0.8, -0.6, 0.2])
    _, gn = least_squares_corrector(p, phi0, guess, maxiter=60)
    sol = solve_singular(p, phi0, guess)
    eg, ee = gn.errors(exact), sol.history.errors(exact)
    print(f"{'it':>3} {'GN |u-u*|':>10} {'GN max|R|':>10}   {'ext |u-u*|':>10} {'ext max|F|':>10}")
    for k in range(max(len(eg), len(ee))):
        a = f"{eg[k]:10.2e} {gn.residual[k]:10.2e}" if k < len(eg) else " " * 21
        b = f"{ee[k]:10.2e} {sol.history.residual_ext[k]:10.2e}" if k < len(ee) else ""
        print(f"{k:3d} {a}   {b}")
    print(f"GN stopped at max|R| = {gn.residual[-1]:.1e} with |u - u*| = {eg[-1]:.1e} "
          f"(~ sqrt of the residual: a double root); ext: mu = {sol.mu:.1e}")

    print("\n== 4. self-motion, full circle from phi = 0.3 (order 20) ==")
    print(f"{'eps':>7} {'time':>7} {'steps':>5} {'pieces':>6} {'jumps':>5} {'max|R| ends':>11} "
          f"{'dev ends':>9} {'dev along':>9} {'|t1-pi/2|':>9} {'max|mu|':>8} {'cond_ext':>8} "
          f"{'sv6/sv5 J':>9}")
    for eps in (1e-6, 1e-8, 1e-10, 1e-12):
        curve, dt = timed(lambda eps=eps: continue_singular(p, m.self_motion(phi0), phi0,
                                                            period=TWO_PI, eps=eps))
        E = curve.step_ends()
        S = curve.states(40)
        df = curve.steps_frame()
        res = max(np.max(np.abs(p.residual_U(U))) for U in E)
        print(f"{eps:7.0e} {dt * 1e3:6.1f}ms {len(curve.segments):5d} {curve.n_anchors:6d} "
              f"{len(curve.jumps):5d} {res:11.1e} "
              f"{np.max(np.abs(E[:, :6] - m.self_motion(E[:, 6]))):9.1e} "
              f"{np.max(np.abs(S[:, :6] - m.self_motion(S[:, 6]))):9.1e} "
              f"{np.max(np.abs(S[:, 0:6:2] - np.pi / 2)):9.1e} {df['mu'].abs().max():8.1e} "
              f"{df['cond_ext'].max():8.1f} {(df['sv_min'] / df['sv_gap']).max():9.1e}  "
              f"{curve.termination.name}")
    print("(dev = max |u - u_closed_form|; 'along' samples 40 points per segment; cond_base "
          "(original bordered Jacobian) at step ends:",
          f"{curve.steps_frame()['cond_base'].min():.1e} .. "
          f"{curve.steps_frame()['cond_base'].max():.1e})")
    curve = continue_singular(p, m.self_motion(phi0), phi0, period=TWO_PI, eps=1e-10)
    print("re-anchorings (eps 1e-10):", [b.message for b in curve.branches[:-1]])
    print("cos_psi at the step ends of the pieces:",
          np.round(curve.steps_frame()["cos_psi"].to_numpy(), 2).tolist())

    print("\n== 5. fixed anchors (reanchor=False) along the circle, eps 1e-10 ==")
    fixed = continue_singular(p, m.self_motion(phi0), phi0, period=TWO_PI, eps=1e-10,
                              reanchor=False, max_steps=300)
    df = fixed.steps_frame()
    print(f"termination {fixed.termination.name}: {fixed.message}; steps {len(fixed.segments)}, "
          f"jumps {len(fixed.jumps)}")
    for q in (0.0, 0.25, 0.5, 0.75, 1.0):
        j = int(q * (len(df) - 1))
        row = df.iloc[j]
        print(f"  phi {row['lam']:7.4f}  cos_psi {row['cos_psi']:6.3f}  cos_c {row['cos_c']:5.3f}  "
              f"cond_ext {row['cond_ext']:9.2e}  sv_ext_min {row['sv_ext_min']:8.2e}")
    print(f"  min cos_psi {df['cos_psi'].min():.2e}, max cond_ext {df['cond_ext'].max():.2e}")

    print("\n== 6. the plain ANM on the original problem ==")
    c = ANMContinuer(p, m.self_motion(phi0), phi0, 1, ANMOptions(), correct_start=False)
    b = c.run()
    print(f"from the exact point: {b.termination.name}: {b.message}")
    u1 = solve(p, phi0, m.self_motion(phi0) + 1e-3)
    print(f"plain Newton from u* + 1e-3: |u - u*| = {np.max(np.abs(u1 - exact)):.1e}")
    for lr in ((phi0, phi0 + TWO_PI), None):
        c = ANMContinuer(p, u1, phi0, 1, ANMOptions(lam_range=lr), correct_start=False)
        (b, dt) = timed(lambda c=c: ANMContinuer(p, u1, phi0, 1, ANMOptions(lam_range=lr),
                                                  correct_start=False).run(), repeat=1)
        E = np.array([s.end for s in b.segments])
        print(f"lam_range {lr}: {b.termination.name}, {len(b.segments)} steps, {dt * 1e3:.0f} ms, "
              f"phi in [{b.lam_span[0]:.3f}, {b.lam_span[1]:.3f}], dev ends "
              f"{np.max(np.abs(E[:, :6] - m.self_motion(E[:, 6]))):.1e}, max|R| ends "
              f"{max(np.max(np.abs(p.residual_U(U))) for U in E):.1e}, "
              f"min rcond {min(s.rcond for s in b.segments):.1e}")

    print("\n== 7. the other branch from random guesses at phi = 0.3 ==")
    rng = np.random.default_rng(0)
    for presolve in (0, 20):
        counts = {"true": 0, "fake (mu != 0)": 0, "failed": 0}
        t = time.perf_counter()
        for _ in range(200):
            g = rng.uniform(-np.pi, np.pi, 6)
            try:
                s = solve_singular(p, phi0, g, presolve=presolve)
            except (ConvergenceError, ArithmeticError):
                counts["failed"] += 1
                continue
            counts["true" if abs(s.mu) < 1e-10 else "fake (mu != 0)"] += 1
        print(f"presolve={presolve:2d}: {counts}  ({(time.perf_counter() - t) / 200 * 1e3:.1f} ms/guess)")
    # every solution of R = 0 found by plain Newton is one of 8 leg-mode combinations
    rng = np.random.default_rng(1)
    modes = {}
    n_conv = 0
    for _ in range(200):
        g = rng.uniform(-np.pi, np.pi, 6)
        try:
            u = solve(p, phi0, g, tol=1e-10, maxiter=60)
        except ConvergenceError:
            continue
        n_conv += 1
        s = solve_singular(p, phi0, wrap(u))  # angles of many turns: reduce first
        ka = kernel_analysis(p, s.U)
        sm = np.abs(wrap(s.u - m.self_motion(phi0))).reshape(3, 2).max(1) < 1e-8
        om = np.abs(wrap(s.u - other_mode(m, phi0))).reshape(3, 2).max(1) < 1e-8
        key = "".join("S" if a else ("O" if b else "?") for a, b in zip(sm, om)) + f" rank {ka.rank}"
        modes[key] = modes.get(key, 0) + 1
    print(f"plain Newton on R converged from {n_conv}/200 random guesses; polished by "
          f"solve_singular, per leg S = self-motion mode, O = other mode: {modes}")
    rng = np.random.default_rng(0)
    while True:
        g = rng.uniform(-np.pi, np.pi, 6)
        try:
            s = solve_singular(p, phi0, g, presolve=20)
        except (ConvergenceError, ArithmeticError):
            continue
        if abs(s.mu) < 1e-10 and np.all(np.abs(wrap(s.u[0::2] - np.pi / 2)) > 1e-3):
            break
    u_start = wrap(s.u)
    print(f"start found: u = {np.round(u_start, 6).tolist()}, closed form of the other mode "
          f"{np.round(wrap(other_mode(m, phi0)), 6).tolist()}")
    other, dt = timed(lambda: continue_singular(p, u_start, phi0, period=TWO_PI, eps=1e-10))
    S = other.states(40)
    E = other.step_ends()
    df = other.steps_frame()
    print(f"other branch: {other.termination.name} ({other.message}); {len(other.segments)} steps, "
          f"{other.n_anchors} pieces, {dt * 1e3:.1f} ms")
    print(f"  max|R| ends {max(np.max(np.abs(p.residual_U(U))) for U in E):.1e}, dev from closed "
          f"form along {np.max(np.abs(wrap(S[:, :6] - other_mode(m, S[:, 6])))):.1e}, max|mu| "
          f"{df['mu'].abs().max():.1e}, cond_ext <= {df['cond_ext'].max():.1f}")
    for i in range(3):
        t1, t2 = S[:, 2 * i], S[:, 2 * i + 1]
        print(f"  leg {i + 1}: t1 in [{t1.min():.4f}, {t1.max():.4f}] (span {np.ptp(t1):.4f}), "
              f"t2 in [{t2.min():.4f}, {t2.max():.4f}] (span {np.ptp(t2):.4f})")

    print("\n== 8. crossings (R_u of corank 2) located on both curves ==")
    for name, cv in (("self-motion", curve), ("other", other)):
        cr = cv.crossings()
        print(f"{name}: phi / (pi/3) = {[round(c['lam'] / (np.pi / 3), 10) for c in cr]}, "
              f"max sv5(R_u) there {max(c['sv_u'][0] for c in cr):.1e}")

    print("\n== 9. per-step split of continue_singular ==")
    step_split(m, p)


if __name__ == "__main__":
    main()
