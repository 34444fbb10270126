"""Benchmark: which integrator suits the skid phase? Implicit and exponential methods against RK45.

The simulator integrates the skid with Dormand-Prince 5(4) (scipy's RK45
tableau, compiled). This script measures, on the skid of each parameter set
between two consecutive V_I reversals (where the right-hand side is smooth),
what the methods made for stiff problems (Radau IIA, BDF, LSODA) would cost
at the same tolerances: right-hand-side evaluations, Jacobians, LU
decompositions, steps, and the error against a DOP853 reference at
rtol = 1e-12. It also prints the Jacobian's eigenvalues along the way and
h * max|Re(lambda)| at RK45's steps, the measure of stiffness: an explicit
method is stability-limited only when it approaches ~3.3 (DOPRI5's real
stability boundary).

With ``--exponential`` it measures instead the exponential Rosenbrock
methods exprb32 and exprb43 (Hochbruck, Ostermann and Schweitzer, SIAM J.
Numer. Anal. 47, 2009: the Jacobian's linear part, the layer's and the
hemisphere's ringing included, propagated exactly by phi-functions, only
the remainder f(y) - J y by quadrature; embedded error estimates of order
2 and 3) against RK45 on two windows of each set: the slide (from the
first V_I reversal, or the onset, up to the next event or the drive's
next kink), where the bristle sits at its sliding deflection and the
skid is nearly linear, and a half-cycle of the ringing between two
reversals, where the bristle swings through +-mu_s N. Counted: steps,
Jacobians, matrix functions (each one exponential of a small augmented
matrix), right-hand sides, and the error at the window's end against
DOP853 at rtol 1e-12 (in units of the tolerance's scale, as above)::

    python benchmarks/skid_integrators.py [--exponential | --where]

With ``--where`` it prints where a settled period's trial steps go, per
stretch between events, with Dormand-Prince alone and with the default
skid solver (exponential steps in the Coulomb regime, ``sim._stiff``),
the mean step and h |lambda| against DOPRI5's stability limits.

The figures are counts, not times (scipy's implicit solvers and these
prototypes run in Python; the comparison is of work per accuracy).
"""

import argparse

import numpy as np
import scipy.linalg
from scipy.integrate import solve_ivp

from stickskid_ctrl import Parameters, Sawtooth, simulate
from stickskid_ctrl.model.plant import SKID, SwitchKind, rhs

METHODS = ("RK45", "DOP853", "Radau", "BDF", "LSODA")


def skid_window(p, d, k=5):
    """(t0, y0, t1): the kernel's state just after the k-th V_I reversal of the first period's skid,
    and the time of the next event (or of the re-stick)."""
    r = simulate(p, d, "linear", d.period, sample_time=d.period)
    ts, kinds = r.switch_t, r.switch_kind
    rev = np.flatnonzero(kinds == SwitchKind.REVERSAL)
    i = rev[min(k, rev.size - 1)] if rev.size else np.flatnonzero(kinds == SwitchKind.STICK_TO_SKID)[0]
    start = simulate(p, d, "linear", float(ts[i]) * (1 + 1e-12), sample_time=d.period).final_state
    assert start.phase == SKID
    return start.t, np.array(start.y), float(ts[i + 1]) * (1 - 1e-9)


def jacobian(f, t, y, scale):
    f0 = f(t, y)
    J = np.empty((y.size, y.size))
    for j in range(y.size):
        dy = np.zeros(y.size)
        dy[j] = max(abs(y[j]) * 1e-7, scale[j] * 1e-3)
        J[:, j] = (f(t, y + dy) - f0) / dy[j]
    return J


def _phis(M, v, kmax=4):
    """[phi_1(M) v, ..., phi_kmax(M) v] from one exponential of an augmented matrix (Sidje, Expokit)."""
    n = M.shape[0]
    A = np.zeros((n + kmax, n + kmax))
    A[:n, :n] = M
    A[:n, n] = v
    A[n:-1, n + 1:] = np.eye(kmax - 1)
    E = scipy.linalg.expm(A)
    return [E[:n, n + j] for j in range(kmax)]


def exp_rosenbrock(f, t0, y0, t1, rtol, scale, order):
    """exprb32 (order 3, embedded 2) or exprb43 (order 4, embedded 3) with the usual step control.

    The problem is made autonomous (t a state) and scaled (y / scale, so that the
    augmented matrices are well conditioned); the Jacobian is by central differences
    (its 2 (n + 1) right-hand sides are in the f-evals count). Returns (y at t1, counts).
    """
    n = y0.size
    sc = np.append(scale, 1e-9)  # the time state in units of 1 ns

    def F(u):
        F.n += 1
        return np.append(f(u[n] * sc[n], u[:n] * sc[:n]), 1.0) / sc
    F.n = 0
    counts = dict(steps=0, rejected=0, jacobians=0, matrix_functions=0)
    u, h = np.append(y0, t0) / sc, (t1 - t0) / 20
    while u[n] * sc[n] < t1 * (1 - 1e-15):
        h = min(h, t1 - u[n] * sc[n])
        Fu = F(u)
        J = np.empty((n + 1, n + 1))
        for j in range(n + 1):
            du = np.zeros(n + 1)
            du[j] = 1e-3 if j == n else 1e-5 * max(abs(u[j]), 1.0)  # time: 1 ps, inside the drive's segment
            J[:, j] = (F(u + du) - F(u - du)) / (2 * du[j])
        counts["jacobians"] += 1
        while True:
            p1 = _phis(h * J, Fu, 1)[0]
            if order == 3:
                U2 = u + h * p1
                D2 = F(U2) - Fu - J @ (U2 - u)
                p3 = _phis(h * J, D2, 3)[2]
                est = 2 * h * p3
                new = U2 + est
                counts["matrix_functions"] += 2
            else:
                U2 = u + 0.5 * h * _phis(0.5 * h * J, Fu, 1)[0]
                D2 = F(U2) - Fu - J @ (U2 - u)
                c = _phis(h * J, D2)
                U3 = u + h * p1 + h * c[0]
                D3 = F(U3) - Fu - J @ (U3 - u)
                e = _phis(h * J, D3)
                est = h * (-48 * c[3] + 12 * e[3])
                new = u + h * p1 + h * (16 * c[2] - 48 * c[3] - 2 * e[2] + 12 * e[3])
                counts["matrix_functions"] += 4
            # scaled, atol / scale = rtol: the norm of simulate's error test
            err = np.max(np.abs(est[:n]) / (rtol * (1 + np.maximum(np.abs(u[:n]), np.abs(new[:n])))))
            if err <= 1:
                break
            counts["rejected"] += 1
            h *= max(0.2, 0.9 * err ** (-1 / order))
        u = new
        counts["steps"] += 1
        h *= min(10.0, max(0.2, 0.9 * (err if err > 0 else 1e-10) ** (-1 / order)))
    counts["f_evals"] = F.n
    return u[:n] * sc[:n], counts


def exponential(p, d, name):
    """Print the counts of RK45, exprb32 and exprb43 on the slide and on a ringing half-cycle of `p`."""
    r = simulate(p, d, "linear", 2 * d.period, sample_time=d.period)
    ts, kinds = r.switch_t, r.switch_kind
    late = ts > d.period  # the second period: settled
    ts, kinds = ts[late], kinds[late]
    rev = np.flatnonzero(kinds == SwitchKind.REVERSAL)
    # the slide: the longest time from an event to the next (from the onset, paper set, or
    # from the first reversal, dynamic set)
    gaps = np.where(kinds[:-1] != SwitchKind.SKID_TO_STICK, np.diff(ts), 0.0)
    i = int(np.argmax(gaps))
    windows = [("slide", i)]
    if rev.size > 6:
        windows.append(("ringing half-cycle", rev[5]))
    rtol = 1e-6
    atol = _atol(p, rtol)
    kink = (np.floor(ts[i] / d.period) + 1) * d.period - (d.period - d.ramp_time - d.fall_time)

    def f(t, y):
        return rhs(y, d(t), p, "linear", SKID)[0]

    for label, j in windows:
        start = simulate(p, d, "linear", float(ts[j]) * (1 + 1e-13), sample_time=d.period).final_state
        t0, y0 = start.t, np.array(start.y)
        t1 = min(float(ts[j + 1]) * (1 - 1e-9), kink if kink > t0 else np.inf)
        ref = solve_ivp(f, (t0, t1), y0, method="DOP853", rtol=1e-12, atol=atol * 1e-6).y[:, -1]

        def error(y, ref=ref):
            return np.max(np.abs(y - ref) / (atol + rtol * np.abs(ref)))

        print(f"{name} set, {label}: {t0 * 1e6:.4f} .. {t1 * 1e6:.4f} us ({(t1 - t0) * 1e9:.1f} ns)")
        print(f"  {'method':16s} {'steps':>6s} {'rejected':>8s} {'Jacobians':>9s} {'matrix fns':>10s} "
              f"{'f-evals':>8s} {'max error / atol':>17s}")
        for tol in (1e-6, 1e-5):
            sol = solve_ivp(f, (t0, t1), y0, method="RK45", rtol=tol, atol=atol * tol / rtol)
            print(f"  {'RK45 ' + format(tol, '.0e'):16s} {sol.t.size - 1:6d} {'':>8s} {0:9d} {0:10d} {sol.nfev:8d} "
                  f"{error(sol.y[:, -1]):17.3g}")
        # the exponential methods' estimates are pessimistic here: looser tolerances too, to
        # compare the work at RK45's error
        for tol in (1e-6, 1e-5, 1e-4, 1e-3):
            for order in (3, 4):
                y, c = exp_rosenbrock(f, t0, y0, t1, tol, atol / rtol, order)
                print(f"  {f'exprb{order}{order - 1} {tol:.0e}':16s} {c['steps']:6d} {c['rejected']:8d} "
                      f"{c['jacobians']:9d} {c['matrix_functions']:10d} {c['f_evals']:8d} {error(y):17.3g}")


def where(p, d, name):
    """Print where a settled period's trial steps go, with each skid solver that applies: per
    stretch between events (the slide from the abrupt slope's onset to its first reversal, the
    ringing's half-cycles summed), its length, accepted and rejected trials, the mean step and
    h |lambda| (the largest eigenvalue of the Jacobian at the stretch's start)."""
    P = d.period
    for solver in ("rk", "auto"):
        r = simulate(p, d, "linear", 2 * P, sample_time=P, skid_solver=solver)
        if solver == "auto" and r.stats["skid_solver"] == "rk":
            continue
        sel = (r.switch_t > P) & (r.switch_t < 2 * P)
        ts, kinds = r.switch_t[sel], r.switch_kind[sel]
        marks = [P] + [float(v) * (1 + 1e-13) for v in ts] + [2 * P]
        c = []
        for t in marks:
            s = simulate(p, d, "linear", t, sample_time=P, skid_solver=solver).stats
            c.append(np.array([s["naccept"], s["nreject"], s["nroot"], s["n_linear_checks"]]))
        total = c[-1] - c[0]
        print(f"{name} set, skid_solver={r.stats['skid_solver']!r}: a period {total[0]} accepted + {total[1]} "
              f"rejected trials, {total[2]} steps onto events, {total[3]} stick-path evaluations, {ts.size} events")
        print(f"  {'stretch':34s} {'ns':>9s} {'accepted':>8s} {'rejected':>8s} {'mean step ns':>12s} {'h |lambda|':>10s}")
        onset = int(np.flatnonzero(kinds == SwitchKind.STICK_TO_SKID)[-1]) + 1  # the slope's: its stretch index
        ring = []
        for j in range(1, len(marks)):
            dt = marks[j] - marks[j - 1]
            acc, rej = (c[j] - c[j - 1])[:2]
            skid = j > 1 and kinds[j - 2] != SwitchKind.SKID_TO_STICK
            lam = 0.0
            if skid:
                st = simulate(p, d, "linear", marks[j - 1], sample_time=P, skid_solver=solver).final_state
                lam = np.max(np.abs(np.linalg.eigvals(jacobian(lambda t, y: rhs(y, d(t), p, "linear", SKID)[0],
                                                               st.t, np.array(st.y), _atol(p, 1e-6) / 1e-6))))
            h = dt / max(acc, 1)
            if skid and j > onset + 1:
                ring.append((dt, acc, rej, h * lam))
                continue
            what = ("the slide (onset to 1st event)" if j == onset + 1 else
                    ("skid" if skid else "stick") + f" to {SwitchKind(int(kinds[j - 1])).name if j <= ts.size else 'the end'}")
            print(f"  {what[:34]:34s} {dt * 1e9:9.1f} {acc:8d} {rej:8d} {h * 1e9:12.3f} {h * lam:10.3g}")
        if ring:
            a = np.array(ring)
            print(f"  {'then the skid (%d stretches)' % len(a):34s} {a[:, 0].sum() * 1e9:9.1f} {int(a[:, 1].sum()):8d} "
                  f"{int(a[:, 2].sum()):8d} {a[:, 0].sum() / a[:, 1].sum() * 1e9:12.3f} {np.median(a[:, 3]):10.3g}")
    print("  (DOPRI5 is stable for h |lambda| up to 3.3 on the real axis and about 1 on the imaginary one)")


def _atol(p, rtol, u=150.0):
    # simulate's default absolute tolerances at 150 V
    phi_ref = p.q33 * p.d33 * u / p.ri
    dx_ref = max(abs(p.q31 * p.d31) * u, 1e-3 * p.rs * phi_ref)
    w = 2 * np.pi * 1e6
    return rtol * np.array([phi_ref, phi_ref * w, dx_ref, dx_ref * w, p.mu_s / p.sigma0])


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--exponential", action="store_true", help="exponential Rosenbrock methods against RK45")
    ap.add_argument("--where", action="store_true", help="where a settled period's trial steps go, per skid solver")
    a = ap.parse_args()
    if a.where:
        for name, p in (("paper", Parameters.paper()), ("dynamic", Parameters.dynamic())):
            where(p, Sawtooth(), name)
        return
    if a.exponential:
        for name, p in (("paper", Parameters.paper()), ("dynamic", Parameters.dynamic())):
            exponential(p, Sawtooth(), name)
        return
    d = Sawtooth()
    for name, p in (("paper", Parameters.paper()), ("dynamic", Parameters.dynamic())):
        t0, y0, t1 = skid_window(p, d)
        rtol = 1e-6
        atol = _atol(p, rtol)  # simulate's

        def f(t, y, p=p):
            return rhs(y, d(t), p, "linear", SKID)[0]

        ref = solve_ivp(f, (t0, t1), y0, method="DOP853", rtol=1e-12, atol=atol * 1e-6)
        print(f"{name} set: skid window {t0 * 1e6:.4f} .. {t1 * 1e6:.4f} us ({(t1 - t0) * 1e9:.1f} ns)")
        print(f"  {'method':8s} {'f-evals':>8s} {'Jacobians':>9s} {'LUs':>5s} {'steps':>6s} {'max error / atol':>17s}")
        for m in METHODS:
            sol = solve_ivp(f, (t0, t1), y0, method=m, rtol=rtol, atol=atol)
            err = np.max(np.abs(sol.y[:, -1] - ref.y[:, -1]) / (atol + rtol * np.abs(ref.y[:, -1])))
            print(f"  {m:8s} {sol.nfev:8d} {sol.njev:9d} {sol.nlu:5d} {sol.t.size - 1:6d} {err:17.3g}")
        sol = solve_ivp(f, (t0, t1), y0, method="RK45", rtol=rtol, atol=atol)
        stiff = []
        for i in range(0, sol.t.size - 1, max(1, (sol.t.size - 1) // 8)):
            lam = np.linalg.eigvals(jacobian(f, sol.t[i], sol.y[:, i], atol / rtol))
            stiff.append(np.diff(sol.t)[i] * np.max(np.abs(lam.real)))
            big = lam[np.argmax(np.abs(lam))]
        print(f"  largest eigenvalue {big:.3g} 1/s; h max|Re(lambda)| at RK45's steps: "
              f"{min(stiff):.3g} .. {max(stiff):.3g} (DOPRI5 is stability-limited near 3.3)")


if __name__ == "__main__":
    main()
