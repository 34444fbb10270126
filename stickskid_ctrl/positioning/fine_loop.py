"""The fine loop: a PI on the linear stick model, designed with python-control.

In fine mode the hemisphere is held in stick and the voltage alone moves the
alumina by the push-pull residual (docs/model.md §7, §11); :func:`design_fine_loop`
chooses the PI on the zero-order-hold stick model with the sensor's latency
and reports what python-control says of the loop.

Examples
--------
>>> from stickskid_ctrl import Parameters
>>> from stickskid_ctrl.positioning.fine_loop import design_fine_loop
>>> d = design_fine_loop(Parameters.dynamic(), "linear", bandwidth=300.0)
>>> bool(d.phase_margin > 45 and d.gain_margin > 2), round(d.crossover)
(True, 300)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import control
import numpy as np

from .._validate import check_real
from ..analysis.limits import stick_limit_slope
from ..analysis.linear import discrete_stick_model
from ..analysis.reach import check_u_range
from ..model.params import check_mode, check_params
from ..sim.clock import first_sample

__all__ = ["FineLoopDesign", "design_fine_loop", "check_latency", "MAX_DELAY"]

#: Largest measurement delay, in control periods, that the design takes: its model carries
#: each period of delay as a state (50 design in 0.2 s; 200 take seconds and 10,000 hang).
MAX_DELAY = 50


def check_latency(latency, bandwidth, dt):
    """Refuse, before any design work, a `latency` (s) no fine loop at `bandwidth` (Hz) can stand.

    The delay of ``ceil(latency / dt)`` control periods plus the zero-order
    hold's half period lags the loop by 360 bandwidth (delay + 1/2) dt degrees
    at its crossover; with the integrator's 90 degrees, from 90 on no PI is
    stable. Returns the delay in control periods.
    """
    latency = check_real("latency", latency, "non-negative", unit="s")
    bandwidth = check_real("bandwidth", bandwidth, "positive", unit="Hz")
    dt = check_real("dt", dt, "positive", unit="s")
    delay = first_sample(latency, dt)
    if delay > MAX_DELAY:
        raise ValueError(f"`latency` = {latency!r} s is {delay} control periods of {dt!r} s, more than the "
                         f"{MAX_DELAY} the fine-loop design takes: use a sensor with a latency of at most "
                         f"{MAX_DELAY * dt:.3g} s, or a longer control period")
    lag = 360.0 * bandwidth * (delay + 0.5) * dt
    if lag >= 90.0:
        bw_max = 0.25 / ((delay + 0.5) * dt)
        lat_max = max(math.ceil(0.25 / (bandwidth * dt) - 0.5) - 1, 0) * dt
        raise ValueError(f"`latency` = {latency!r} s lags the fine loop by {lag:.0f} deg at its crossover "
                         f"(`bandwidth` = {bandwidth!r} Hz), and with the integrator's 90 deg no loop is stable: "
                         f"lower `bandwidth` below {bw_max:.3g} Hz, or use a sensor with a latency of at most "
                         f"{lat_max:.3g} s")
    return delay


# ------------------------------------------------------------ fine design
@dataclass(frozen=True)
class FineLoopDesign:
    """A fine-mode PI and what python-control says about its loop.

    The controller, with e the position error (m or rad) at control instant
    k and dt the control period, is in velocity form

        U[k] = U[k-1] + kp (e[k] - e[k-1]) + ki dt e[k],

    i.e. C(z) = kp + ki dt z / (z - 1). The loop is L = C P with P the
    linear stick model (zero-order hold, U -> position) followed by
    ``delay`` samples of measurement latency.

    Attributes
    ----------
    mode : str
    kp : float
        Proportional gain (V/m or V/rad).
    ki : float
        Integral gain (V/(m s) or V/(rad s)).
    dt : float
        Control period (s).
    bandwidth : float
        The crossover asked (Hz).
    crossover : float
        Gain crossover of L (Hz).
    gain_margin : float
        (absolute; inf when the phase never crosses -180 deg).
    phase_margin : float
        (deg).
    stability_margin : float
        Smallest distance of L to -1 (1 / peak sensitivity).
    delay : int
        Samples of latency in the design model.
    dc_gain : float
        Static position per volt of the plant model (m/V or rad/V).
    slew_limit : float
        Largest abs(dU/dt) (V/s) the fine mode uses: ``slew_margin`` times the
        stick limit, halved so a ramp can reverse (the slope change is then
        twice the slope).
    u_range : tuple of float
        Voltage range of the fine mode (V).
    plant, controller, loop : control.StateSpace / TransferFunction
        P (U in V -> position in units of the plant's DC gain, i.e. scaled to
        a unit static gain), C scaled likewise, and L = C P.
    """

    mode: str
    kp: float
    ki: float
    dt: float
    bandwidth: float
    crossover: float
    gain_margin: float
    phase_margin: float
    stability_margin: float
    delay: int
    dc_gain: float
    slew_limit: float
    u_range: tuple
    plant: object = field(repr=False)
    controller: object = field(repr=False)
    loop: object = field(repr=False)

    def closed_loop(self):
        """Reference (position) to position, T = L / (1 + L), discrete."""
        return control.feedback(self.loop, 1)

    def plot(self, fig=None):
        """Bode plot of L with the margins, and the closed-loop step response; return the figure."""
        import matplotlib.pyplot as plt

        fig = fig or plt.figure(figsize=(8, 7))
        ax1, ax2, ax3 = fig.subplots(3, 1)
        w = np.logspace(np.log10(2 * np.pi * 1.0), np.log10(0.99 * np.pi / self.dt), 400)
        resp = control.frequency_response(self.loop, w)
        mag = np.abs(resp.complex.ravel())
        phase = np.unwrap(np.angle(resp.complex.ravel())) * 180 / np.pi
        f = w / (2 * np.pi)
        ax1.loglog(f, mag)
        ax1.axhline(1.0, color="k", lw=0.6)
        ax1.axvline(self.crossover, color="tab:red", lw=0.6, ls="--")
        ax1.set_ylabel("|L|")
        ax2.semilogx(f, phase)
        ax2.axhline(-180, color="k", lw=0.6)
        ax2.set_ylabel("phase L (deg)")
        ax2.set_xlabel("f (Hz)")
        resp = control.step_response(self.closed_loop(), T=np.arange(0, 40) * self.dt)
        ax3.step(resp.time * 1e3, np.ravel(resp.outputs), where="post")
        ax3.set_xlabel("t (ms)")
        ax3.set_ylabel("step response")
        for ax in (ax1, ax2, ax3):
            ax.grid(True, alpha=0.3)
        fig.suptitle(
            f"fine loop, {self.mode}: crossover {self.crossover:.0f} Hz, PM {self.phase_margin:.0f} deg, "
            f"GM {20 * np.log10(self.gain_margin):.1f} dB"
        )
        fig.tight_layout()
        return fig


def _pi_gains(Pn, dt, bandwidth, phase_margin):
    """(kp, ki) of C(z) = kp + ki dt z/(z-1) giving |L| = 1 and the phase margin at `bandwidth` on Pn."""
    wc = 2 * math.pi * bandwidth
    z = np.exp(1j * wc * dt)
    Pz = complex(np.ravel(Pn(z))[0])
    Ct = np.exp(1j * math.radians(phase_margin - 180.0)) / Pz  # C(z) needed at the crossover
    w = z / (z - 1.0)  # the integrator's z / (z - 1)
    kin = Ct.imag / (dt * w.imag)  # ki dt Im(w) = Im(Ct)
    kpn = Ct.real - kin * dt * w.real
    if kpn < 0 or kin <= 0:
        # a PI cannot give that phase: integral only, |L(z)| = 1 at the crossover
        kpn = 0.0
        kin = 1.0 / (dt * abs(w * Pz))
    return kpn, kin


def design_fine_loop(params, mode, *, bandwidth=300.0, phase_margin=60.0, dt=100e-6, latency=40e-6,
                     u_range=(-150.0, 150.0), slew_margin=0.25):
    """Design the fine-mode PI on the linear stick model; report its margins.

    The plant is :func:`stickskid_ctrl.analysis.linear.discrete_stick_model` at the
    control period (U -> position), with ``ceil(latency / dt)`` samples of
    delay. The PI C(z) = kp + ki dt z/(z-1) is chosen so that abs(L) = 1 at
    `bandwidth` with the phase margin `phase_margin`; when a PI cannot give
    that much phase there (a static plant with delay leaves at most the
    integrator's), kp = 0 and the margin is what the integrator leaves.
    The margins are python-control's :func:`control.stability_margins`.

    Parameters
    ----------
    params : Parameters
        The model.
    mode : {"linear", "angular"}
    bandwidth : float
        Gain crossover (Hz), below a fifth of the Nyquist frequency 1/(2 dt).
    phase_margin : float
        Phase margin asked at the crossover (deg), in (0, 90).
    dt : float
        Control period (s).
    latency : float
        Measurement latency (s), >= 0.
    u_range : (float, float)
        Voltage range of the fine mode (V), U_min <= 0 < U_max.
    slew_margin : float
        Fraction in (0, 1] of the stick limit slope the voltage may use.

    Returns
    -------
    FineLoopDesign

    Raises
    ------
    ValueError
        For a bandwidth or margin out of range, a design whose loop is not
        stable, or a stick model with an undamped mode (a quasi-static layer).

    Examples
    --------
    >>> from stickskid_ctrl import Parameters
    >>> d = design_fine_loop(Parameters.dynamic(), "angular", bandwidth=200.0)
    >>> d.kp >= 0 and d.ki > 0, f"{d.slew_limit:.2e} V/s"
    (True, '6.98e+05 V/s')
    """
    check_params(params)
    mode = check_mode(mode)
    dt = check_real("dt", dt, "positive", unit="s")
    bandwidth = check_real("bandwidth", bandwidth, f"in (0, {0.1 / dt:g}] (a fifth of Nyquist)", unit="Hz",
                           ok=lambda v: 0 < v <= 0.1 / dt)
    phase_margin = check_real("phase_margin", phase_margin, "in (0, 90)", unit="deg")
    latency = check_real("latency", latency, "non-negative", unit="s")
    slew_margin = check_real("slew_margin", slew_margin, "in (0, 1]")
    u_range = check_u_range(u_range)
    check_latency(latency, bandwidth, dt)

    Gd = discrete_stick_model(params, mode, dt)
    P = Gd[0, 0]
    if np.any(np.abs(np.abs(P.poles()) - 1.0) < 1e-9):
        # a quasi-static layer (docs/model.md §6): the hemisphere's stick ringing has no damping;
        # sampled, it aliases to an arbitrary frequency inside the control band
        raise ValueError("the stick model has an undamped mode (a quasi-static layer, a2 = b2 = 0, such as "
                         "Parameters.paper()): sampled, it aliases into the fine loop; design on a layer with "
                         "damping (Parameters.dynamic())")
    g = float(control.dcgain(P))
    if not g != 0:
        raise ValueError("the stick model has no static gain from U to the position: nothing to control")
    # scale to a unit static gain: python-control's margins are computed on O(1) coefficients
    Pn = control.ss(P.A, P.B, P.C / g, P.D / g, dt)
    delay = first_sample(latency, dt)
    if delay:
        Pn = control.ss(control.tf([1.0], [1.0] + [0.0] * delay, dt)) * Pn
    kpn, kin = _pi_gains(Pn, dt, bandwidth, phase_margin)
    C = control.tf([kpn + kin * dt, -kpn], [1.0, -1.0], dt)
    L = control.ss(C) * Pn
    gm, pm, sm, wpc, wgc, wms = control.stability_margins(L, returnall=False)
    cl = control.feedback(L, 1)
    if not np.all(np.abs(cl.poles()) < 1):
        raise ValueError(f"the fine loop at {bandwidth!r} Hz is unstable; lower `bandwidth`")
    slew = slew_margin * stick_limit_slope(params, mode) / 2.0
    return FineLoopDesign(
        mode=mode,
        kp=float(kpn / g),
        ki=float(kin / g),
        dt=dt,
        bandwidth=bandwidth,
        crossover=float(wgc) / (2 * math.pi),
        gain_margin=float(gm),
        phase_margin=float(pm),
        stability_margin=float(sm),
        delay=delay,
        dc_gain=g,
        slew_limit=float(slew),
        u_range=u_range,
        plant=Pn,
        controller=C,
        loop=L,
    )
