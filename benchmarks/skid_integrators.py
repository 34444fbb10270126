"""Benchmark: which integrator suits the skid phase? scipy's implicit (stiff) methods against RK45.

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

    python benchmarks/skid_integrators.py

The figures are counts, not times (scipy's implicit solvers run in Python;
the comparison is of work per accuracy).
"""

import numpy as np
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


def main():
    d = Sawtooth()
    for name, p in (("paper", Parameters.paper()), ("dynamic", Parameters.dynamic())):
        t0, y0, t1 = skid_window(p, d)
        rtol = 1e-6
        u = 150.0
        phi_ref = p.q33 * p.d33 * u / p.ri
        dx_ref = max(abs(p.q31 * p.d31) * u, 1e-3 * p.rs * phi_ref)
        w = 2 * np.pi * 1e6
        atol = rtol * np.array([phi_ref, phi_ref * w, dx_ref, dx_ref * w, p.mu_s / p.sigma0])  # simulate's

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
