"""Exponential Rosenbrock steps for the skid in the Coulomb regime, where the bristle is a function of phi.

Private. Used by the compiled integrator (``_engine``) for plants whose
transversal effect is static (a1 = b1 = 0: dx_C is an output), as the
quasi-static paper set's: there the skid is the hemisphere ringing at
22.8 MHz against the layer's compliance, lightly damped, which Dormand-Prince
must resolve at about ten steps a cycle although the motion is nearly linear.

**The Coulomb regime.** Once abs(V) = abs(rs phi_dot) exceeds
V_c = v_s sqrt(39 + abs(mu_s - mu_c) / mu_c) the model's Stribeck curve is
mu_c to the last bit (``friction.stribeck``), and with s = sign(V) constant
the bristle law (12) of docs/model.md §5, a' = V - sigma0 abs(V) a / mu_c,
is solved exactly along the motion: w = 1 - alpha s a (alpha = sigma0 / mu_c)
obeys w' = -alpha abs(V) w and abs(V) dt = s rs dphi, so::

    a(phi) = s (1 - w_n exp(-alpha s rs (phi - phi_n))) / alpha

from the state (phi_n, a_n) at a step's start. The skid is then the
second-order system phi'' = f(t, phi, phi_dot) of the plant's own
right-hand side (``plant.derivs``, with a = a(phi)), nearly linear.

**The method.** exprb32 (Hochbruck, Ostermann and Schweitzer, SIAM J. Numer.
Anal. 47, 2009: order 3, embedded order 2), on the problem made autonomous
(the drive is affine on a step, which never crosses a kink): with J the 2 x 2
Jacobian at the step's start and F_t = df/dt::

    U2    = u + h phi1(hJ) F(u) + h^2 phi2(hJ) F_t
    D2    = F(t + h, U2) - F(u) - J (U2 - u) - h F_t
    u_new = U2 + 2 h phi3(hJ) D2        (the error estimate: 2 h phi3(hJ) D2)

The linear part, the ringing included, is propagated exactly; only the
remainder D2 is approximated. J is from central differences of the plant's
right-hand side in phi and phi_dot and a forward difference in U (in which
it is affine); its eigenvalues are a quadratic's roots, and each matrix
function f(hJ) v is sum_i f(h lambda_i) P_i v with the spectral projectors
P_i, so a step costs seven right-hand sides and a few complex exponentials.

**The guard.** A step is taken only where the whole of it stays in the
regime: on the exponential-Euler solution u + tau phi1(tau J) F +
tau^2 phi2(tau J) F_t = p0 + tau p1 + exp(tau J) c (closed form), phi_dot is
its steady part (the drive's rate, constant on a segment) plus an
oscillation 2 abs(z) e^(sigma tau) cos(omega tau + arg z), and the step is
cut where that falls to V_c (1 + :data:`MARGIN`) (:func:`_regime_time`); its
end, less its error estimate, must be above too. So in a slide whose ringing
dips under V_c each cycle, each cycle's stretch above it takes a step or
two, and once the ringing no longer dips a step spans many cycles. Around
no steady slide (the ringing after the slope, where V reverses every
half-cycle) only a step over whole cycles would be taken, and none is. Where
a step cannot be guaranteed the engine hands it back to Dormand-Prince,
which locates the events: none can fall inside an exponential step, V keeps
its sign on it.
"""

import cmath
import math

from numba import njit

from ..model.friction import coulomb_speed as friction_coulomb_speed
from ..model.plant import PACK_INDEX, SKID, derivs
from ._output import store

_RS, _SIG0, _MUC, _MUS, _VS, _DXORD = (PACK_INDEX[k] for k in ("rs", "sigma0", "mu_c", "mu_s", "v_s", "dx_order"))
_SKID = int(SKID)

#: Relative margin above V_c that a step's lower bound of abs(V) keeps (the differences for the
#: Jacobian move V by at most a tenth of it).
MARGIN = 1e-3
#: Entry threshold: the engine tries an exponential step once abs(V) >= V_c (1 + ENTRY).
ENTRY = 0.05
#: A stretch of the regime shorter than this fraction of a ringing period is left to Dormand-Prince.
MIN_CYCLES = 0.05
#: Trials in one call before it gives the step back (each rejection cuts the step).
MAX_TRIALS = 6


# outcomes of coulomb_step
ACCEPTED, EXITED, HANDED_BACK = 0, 1, 2

# what describes an exponential step from its start (coulomb_step fills it, a recording keeps it, and
# state_in_step reads it): phi, phi_dot, a, dx_C, dx_C_dot there, phi'' and d phi''/dt, the Jacobian's
# j21 and j22, U, the drive's slope, the sign of V
(X_PHI, X_W, X_A, X_DX, X_DXD, X_F0, X_FT, X_J21, X_J22, X_U, X_R, X_S) = range(12)
NX = 12


@njit(cache=True, error_model="numpy")
def coulomb_speed(p):
    """V_c (m/s) of the packed plant `p`: above it the model's Stribeck curve is mu_c exactly
    (:func:`~stickskid_ctrl.model.friction.coulomb_speed`); inf when it never is (mu_c <= 0)."""
    return friction_coulomb_speed(p[_MUC], p[_MUS], p[_VS])


@njit(cache=True, error_model="numpy")
def applies(p):
    """Whether the exponential skid steps apply to the packed plant `p`: dx_C is static (a1 = b1 = 0)."""
    return p[_DXORD] == 0.0 and math.isfinite(coulomb_speed(p))


@njit(cache=True, inline="always", error_model="numpy")
def _w(a, s, p):
    # w = 1 - alpha s a, alpha = sigma0 / mu_c (see the module's docstring)
    return 1.0 - p[_SIG0] / p[_MUC] * s * a


@njit(cache=True, inline="always", error_model="numpy")
def _bristle(phi, phin, wn, s, p):
    # a(phi) on a step from (phi_n, a_n), w_n = 1 - alpha s a_n (see the module's docstring)
    alpha = p[_SIG0] / p[_MUC]
    return s * (1.0 - wn * math.exp(-alpha * s * p[_RS] * (phi - phin))) / alpha


@njit(cache=True, inline="always", error_model="numpy")
def _f(phi, w, U, phin, wn, s, p, ys, out):
    # phi'' of the plant at (phi, phi_dot = w) with the bristle a(phi); ys[2], ys[3] are left as they are
    ys[0] = phi
    ys[1] = w
    ys[4] = _bristle(phi, phin, wn, s, p)
    T, _, _ = derivs(ys, U, _SKID, p, out, 0)
    return out[0, 1], T


@njit(cache=True, inline="always", error_model="numpy")
def _phis(z):
    """phi_0(z) .. phi_3(z) of a complex z: exp(z), (exp(z) - 1) / z, ... (series where abs(z) < 1)."""
    if abs(z) < 1.0:
        # phi_k(z) = sum_m z^m / (m + k)!; 18 terms leave < 1e-16 for abs(z) < 1
        f0 = f1 = f2 = f3 = 0.0 + 0.0j
        term = 1.0 + 0.0j  # z^m
        fact = 1.0  # m!
        for m in range(18):
            f0 += term / fact
            f1 += term / (fact * (m + 1))
            f2 += term / (fact * (m + 1) * (m + 2))
            f3 += term / (fact * (m + 1) * (m + 2) * (m + 3))
            term *= z
            fact *= m + 1
        return f0, f1, f2, f3
    f0 = cmath.exp(z)
    f1 = (f0 - 1.0) / z
    f2 = (f1 - 1.0) / z
    f3 = (f2 - 0.5) / z
    return f0, f1, f2, f3


@njit(cache=True, inline="always", error_model="numpy")
def _proj(lam_i, lam_j, j21, j22, v0, v1):
    # P_i v = (J - lam_j I) v / (lam_i - lam_j), J = [[0, 1], [j21, j22]]
    d = lam_i - lam_j
    return (v1 - lam_j * v0) / d, (j21 * v0 + (j22 - lam_j) * v1) / d


@njit(cache=True, inline="always", error_model="numpy")
def _apply(fa, fb, l1, l2, j21, j22, v0, v1):
    """f(hJ) v for J = [[0, 1], [j21, j22]] with eigenvalues l1 != l2, given fa = f(h l1), fb = f(h l2)."""
    a0, a1 = _proj(l1, l2, j21, j22, v0, v1)
    b0, b1 = _proj(l2, l1, j21, j22, v0, v1)
    return (fa * a0 + fb * b0).real, (fa * a1 + fb * b1).real


@njit(cache=True, inline="always", error_model="numpy")
def _phis2(h, l1, l2):
    # phi_0..3 at h l1 and h l2: a conjugate pair's second set is the first's conjugate
    A = _phis(h * l1)
    if l2 == l1.conjugate():
        return A, (A[0].conjugate(), A[1].conjugate(), A[2].conjugate(), A[3].conjugate())
    return A, _phis(h * l2)


@njit(cache=True, error_model="numpy")
def _regime_time(h, D, z1, z2, l1, l2):
    """The longest tau <= h over which D + Re(z1 e^(l1 tau) + z2 e^(l2 tau)) stays >= 0 (0: none).

    For a complex pair (l2 = conj(l1), z2 = conj(z1)) the oscillation is 2 abs(z1) e^(sigma tau)
    cos(omega tau + arg z1), bounded with the amplitude's largest value over [0, h] (D >= 0:
    the larger the amplitude, the deeper the dip); the phase advances from arg z1 to where the
    cosine falls under the level that D allows. D < 0 (no steady slide) or real eigenvalues
    with the bound below zero: nothing.
    """
    if l1.imag == 0.0 or abs(l2 - l1.conjugate()) > 1e-12 * abs(l1):
        amp = (abs(z1) * math.exp(max(l1.real, 0.0) * h) + abs(z2) * math.exp(max(l2.real, 0.0) * h))
        return h if D - amp >= 0.0 else 0.0
    lam = l1 if l1.imag > 0 else l2
    z = z1 if l1.imag > 0 else z2
    A = 2.0 * abs(z)
    sig, om = lam.real, lam.imag
    a_hi = A * math.exp(max(sig, 0.0) * h)
    if D >= a_hi:
        return h  # above the floor through the whole oscillation
    if D < 0.0:
        return 0.0  # a part of a cycle around no steady slide (the ringing): not worth it
    c_min = -D / a_hi  # cos(phase) must stay >= c_min (D >= 0 here: the largest amplitude hurts)
    if c_min >= 1.0:
        return 0.0
    th_c = math.acos(c_min)
    th0 = math.atan2(z.imag, z.real)  # phase at tau = 0, in (-pi, pi]
    if abs(th0) > th_c:
        return 0.0
    return min(h, (th_c - th0) / om)


@njit(cache=True, error_model="numpy")
def _exprb32(h, phi, w, F0, ft, j21, j22, l1, l2, U, r, wn, s, p, ys, dtmp):
    """(phi, phi_dot) after an exprb32 step of length h from (phi, w), and its error estimate 2 h phi3(hJ) D2."""
    A, B = _phis2(h, l1, l2)
    e0, e1 = _apply(A[1], B[1], l1, l2, j21, j22, w, F0)
    f0, f1 = _apply(A[2], B[2], l1, l2, j21, j22, 0.0, ft)
    u20 = phi + h * e0 + h * h * f0
    u21 = w + h * e1 + h * h * f1
    fe, _ = _f(u20, u21, U + r * h, phi, wn, s, p, ys, dtmp)
    d1 = fe - F0 - (j21 * (u20 - phi) + j22 * (u21 - w)) - h * ft
    est0, est1 = _apply(A[3], B[3], l1, l2, j21, j22, 0.0, d1)  # D2's first row (phi' = phi_dot) is 0
    return u20 + 2.0 * h * est0, u21 + 2.0 * h * est1, 2.0 * h * est0, 2.0 * h * est1


@njit(cache=True, inline="always", error_model="numpy")
def _eigenvalues(j21, j22):
    # of J = [[0, 1], [j21, j22]]: (discriminant, lambda_1, lambda_2)
    disc = cmath.sqrt(complex(j22 * j22 + 4.0 * j21))
    return disc, 0.5 * (j22 + disc), 0.5 * (j22 - disc)


@njit(cache=True, error_model="numpy")
def state_in_step(tau, xs, p, ys, dtmp):
    """ys = the state `tau` (s) into the exponential step that `xs` describes (X_*): an exprb32 step of
    that length with the step's Jacobian, the bristle along it; how samples inside a step are made."""
    _, l1, l2 = _eigenvalues(xs[X_J21], xs[X_J22])
    s = xs[X_S]
    wn = _w(xs[X_A], s, p)
    ys[2] = xs[X_DX]
    ys[3] = xs[X_DXD]
    ys[0], ys[1], _, _ = _exprb32(tau, xs[X_PHI], xs[X_W], xs[X_F0], xs[X_FT], xs[X_J21], xs[X_J22], l1, l2,
                                  xs[X_U], xs[X_R], wn, s, p, ys, dtmp)
    ys[4] = _bristle(ys[0], xs[X_PHI], wn, s, p)


@njit(cache=True, error_model="numpy")
def _jacobian(phi, w, U, F0, r, wn, s, p, rtol, atol, vc, ys, dtmp):
    """(d phi''/d phi, d phi''/d phi_dot, d phi''/dt) of the reduced skid: central differences in phi
    and phi_dot (moving V by at most a tenth of the margin), forward in U (phi'' is affine in U)."""
    dphi = 1e-6 * max(abs(phi), atol[0] / rtol)
    dw = min(1e-6 * max(abs(w), atol[1] / rtol), 0.1 * MARGIN * vc / p[_RS])
    fp, _ = _f(phi + dphi, w, U, phi, wn, s, p, ys, dtmp)
    fm, _ = _f(phi - dphi, w, U, phi, wn, s, p, ys, dtmp)
    j21 = (fp - fm) / (2.0 * dphi)
    fp, _ = _f(phi, w + dw, U, phi, wn, s, p, ys, dtmp)
    fm, _ = _f(phi, w - dw, U, phi, wn, s, p, ys, dtmp)
    j22 = (fp - fm) / (2.0 * dw)
    fu, _ = _f(phi, w, U + 1.0, phi, wn, s, p, ys, dtmp)
    return j21, j22, (fu - F0) * r  # the drive's slope times phi'' per volt


@njit(cache=True, error_model="numpy")
def coulomb_step(t, h, t_stop, y, s, ts, u0, r, p, rtol, atol, vc, t_out, io, cols, phases, offset, K, ys, dtmp,
                 xs):
    """One accepted exponential step of the skid from (t, y), or the step handed back.

    `y` (the state, length 5) holds phi, phi_dot and a; K[0] = f(t, y) (the plant's rate);
    `s` = sign(V); the drive is ``u0 + r (t - ts)`` up to `t_stop` (the next kink); `vc`
    = :func:`coulomb_speed`. Samples t_out[io:] in (t, t_new] are stored. `xs` (NX) is
    given the step's description (X_*, for :func:`state_in_step`).

    Returns (outcome, t_new, h_next, io, T_new, f-evals, accepted, rejected). On
    ACCEPTED, y and K[0] are at t_new; on HANDED_BACK nothing is changed.
    """
    rs = p[_RS]
    phi, w, an = y[0], y[1], y[4]
    wn = _w(an, s, p)
    nf = 0
    F0 = K[0, 1]
    U = u0 + r * (t - ts)
    for i in range(5):
        ys[i] = y[i]
    j21, j22, ft = _jacobian(phi, w, U, F0, r, wn, s, p, rtol, atol, vc, ys, dtmp)
    nf += 5
    disc, l1, l2 = _eigenvalues(j21, j22)
    if not (abs(disc) > 1e-6 * (abs(l1) + abs(l2)) and j21 != 0.0 and math.isfinite(j21 + j22 + ft)):
        return HANDED_BACK, t, h, io, 0.0, nf, 0, 0
    # exponential-Euler solution p0 + tau p1 + exp(tau J) c: c = J^-1 F + J^-2 F_t, p1 = -J^-1 F_t,
    # with J^-1 (v0, v1) = ((v1 - j22 v0) / j21, v0), F = (w, F0), F_t = (0, ft). The phi_dot
    # components: p1's is 0, p0's is w - c1 = -ft / j21 (the drive's steady rate), c1 = w + ft / j21.
    c0 = (F0 - j22 * w) / j21 - j22 * ft / (j21 * j21)
    c1 = w + ft / j21
    steady = -ft / j21
    floor = vc * (1.0 + MARGIN) / rs  # phi_dot's floor
    z1 = _proj(l1, l2, j21, j22, c0, c1)[1]  # the oscillation in phi_dot: Re(z1 e^(l1 tau) + z2 e^(l2 tau))
    z2 = _proj(l2, l1, j21, j22, c0, c1)[1]
    h_min = MIN_CYCLES * 2.0 * math.pi / abs(l1.imag) if l1.imag != 0.0 else 0.0
    rej = 0
    for _ in range(MAX_TRIALS):
        if t_stop - (t + h) < 1e-9 * h:
            h = t_stop - t
        tau = _regime_time(h, s * steady - floor, s * z1, s * z2, l1, l2)
        cut = tau < h
        if cut:
            h = tau
        if not (h > 1e-18 + 1e-14 * abs(t) and (h >= h_min or not cut)):
            return HANDED_BACK, t, h, io, 0.0, nf, 0, rej
        new0, new1, est0, est1 = _exprb32(h, phi, w, F0, ft, j21, j22, l1, l2, U, r, wn, s, p, ys, dtmp)
        nf += 1
        a_new = _bristle(new0, phi, wn, s, p)
        w_new = _w(a_new, s, p)
        err = max(abs(est0) / (atol[0] + rtol * max(abs(phi), abs(new0))),
                  abs(est1) / (atol[1] + rtol * max(abs(w), abs(new1))),
                  rs * abs(w_new) * abs(est0) / (atol[4] + rtol * max(abs(an), abs(a_new))))
        guard = s * new1 - abs(est1) >= floor  # the end, with its error, in the regime too
        if err <= 1.0 and guard and math.isfinite(new0 + new1):
            fac = 10.0 if err == 0.0 else min(10.0, max(0.2, 0.9 * err ** (-1.0 / 3.0)))
            t_new = t_stop if h == t_stop - t else t + h
            xs[X_PHI], xs[X_W], xs[X_A], xs[X_DX], xs[X_DXD] = phi, w, an, y[2], y[3]
            xs[X_F0], xs[X_FT], xs[X_J21], xs[X_J22], xs[X_U], xs[X_R], xs[X_S] = F0, ft, j21, j22, U, r, s
            while io < t_out.shape[0] and t_out[io] <= t_new:
                state_in_step(t_out[io] - t, xs, p, ys, dtmp)
                store(io, ys, u0 + r * (t_out[io] - ts), _SKID, offset, p, cols, phases, dtmp)
                nf += 2
                io += 1
            y[0] = new0
            y[1] = new1
            y[4] = a_new
            T_new, _, _ = derivs(y, u0 + r * (t_new - ts), _SKID, p, K, 0)
            nf += 1
            return EXITED if cut else ACCEPTED, t_new, h * fac, io, T_new, nf, 1, rej
        rej += 1
        h *= max(0.2, 0.9 * err ** (-1.0 / 3.0)) if math.isfinite(err) and err > 1.0 else 0.5
    return HANDED_BACK, t, h, io, 0.0, nf, 0, rej
