"""Identification experiments on the microactuator, and their simulation.

What a lab would run to measure the layer's a1, b1, a2, b2 (docs/model.md §3,
§11): drive the actuator with a broadband voltage and log its response with
a displacement sensor (interferometer, vibrometer) at a sample rate.

Conditions (docs/model.md §6, where the layer sees Gamma = -J phi'' - tau):

* ``"free"`` -- the actuator away from the spindle: no contact, no
  friction, the hemisphere turns about C, J = J_C and tau = 0. This is the
  plant's stick phase of the linear mode with a contact that carries no
  mass: (40) gives J = J_C + m rs^2 and (39) T = m rs phi'', both -> the
  free case as m -> 0. It is simulated so, by the hybrid plant itself, with
  m set 1e12 times below J_C / rs^2 (see :func:`plant_parameters`).
* ``"stick"`` -- the microsystem on its spindle, rolling without sliding at
  a low amplitude (J = J_equ or J_C + m rs^2, tau = 0). The run is the
  hybrid plant; a run that skids is refused (the amplitude was too high).

In both, with phi small, the axial effect (8') reads
``(ri a2 + k0 J) phi'' + ri b2 phi' + ri phi = q33 d33 U`` with
k0 = q33 e s11 / (2 ri S): the hemisphere's inertia adds k0 J / ri to the
apparent a2, and the transversal effect (5) sees phi'' through the stress.

Excitations (:class:`Excitation`), sampled at the sample rate and joined
linearly by the DAC (a :class:`~stickskid_ctrl.PiecewiseLinear` drive):

* ``"step"``: U = offset, then offset + amplitude from the second sample on;
* ``"chirp"``: offset + amplitude sin(2 pi (f_min t + (f_max - f_min) t^2 / (2 T))),
  a linear sweep from f_min to f_max over the record of length T;
* ``"prbs"``: a maximum-length binary sequence (scipy's ``max_len_seq``),
  levels offset +- amplitude, clocked at f_max;
* ``"multisine"``: cosines at every multiple of f_min up to f_max with random
  phases (seeded), scaled to a peak of `amplitude` about `offset`.

Sensor noise: Gaussian, seeded, with standard deviation ``noise`` times
the amplitude (half the peak-to-peak) of each noise-free signal; white, or
AR(1) with a pole :attr:`Sensor.noise_pole`. A :class:`Sensor` also gives
what a lab's sensor adds (:mod:`stickskid_ctrl.ident.nuisance`): a low-pass
of a bandwidth and order, a delay, an offset and a drift; and
``Experiment.log_start`` starts the log after the drive, away from rest.

Examples
--------
>>> from stickskid_ctrl import Parameters
>>> from stickskid_ctrl.ident.experiment import Excitation, Experiment, simulate_experiment
>>> exp = Experiment(excitation=Excitation("step", amplitude=10.0), sample_rate=10e6, duration=20e-6)
>>> rec = simulate_experiment(Parameters.dynamic(), exp, seed=1)
>>> rec.signal_names, rec.t.size
(('dx_C', 'dz'), 201)
>>> bool(abs(rec.signals["dz"][-50:].mean() / 5e-9 - 1) < 0.3)  # q33 d33 U = 5 nm, ringing about it
True
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import scipy.signal

from .._validate import check_real
from ..analysis.linear import equilibrium_state
from ..model.params import MODES, check_params, layer_coefficients
from ..model.plant import STICK
from ..sim.drive import PiecewiseLinear
from ..sim.simulate import simulate
from .dataio import CONDITIONS, SIGNALS, ResponseRecord, allowed_signals, check_condition
from .nuisance import Sensor, sensed

__all__ = [
    "EXCITATIONS",
    "Excitation",
    "Experiment",
    "Sensor",
    "plant_parameters",
    "simulate_experiment",
    "with_layer_frequencies",
]

#: Excitation kinds.
EXCITATIONS = ("step", "chirp", "prbs", "multisine")

# The free actuator as the stick phase with a massless contact: m rs^2 is this
# fraction of J_C, far below the solver's tolerances (rtol >= 1e-12).
_FREE_MASS_FRACTION = 1e-12


# fine steps per sample when a sensor has dynamics or a delay (see nuisance.sensed)
_OVERSAMPLE = 16

@dataclass(frozen=True)
class Excitation:
    """The drive of an identification experiment (see the module docstring).

    Parameters
    ----------
    kind : {"step", "chirp", "prbs", "multisine"}
    amplitude : float
        Peak deviation from `offset` (V), > 0. Default 10 V.
    offset : float
        Mean level (V). Default 0.
    f_min, f_max : float
        Band (Hz), 0 < f_min < f_max: the sweep of a chirp, the line spacing
        and top line of a multisine; f_max is the clock of a PRBS. Unused by
        a step. Default 5 kHz .. 2 MHz (both layer resonances inside).
    seed : int
        Seed of the multisine phases and the PRBS register (not of the noise).
    """

    kind: str = "multisine"
    amplitude: float = 10.0
    offset: float = 0.0
    f_min: float = 5.0e3
    f_max: float = 2.0e6
    seed: int = 0

    def __post_init__(self):
        if self.kind not in EXCITATIONS:
            raise ValueError(f"`kind` = {self.kind!r} breaks the rule: must be one of {EXCITATIONS}")
        check_real("amplitude", self.amplitude, "positive", unit="V")
        check_real("offset", self.offset, unit="V")
        check_real("f_min", self.f_min, "positive", unit="Hz")
        check_real("f_max", self.f_max, f"above f_min = {self.f_min!r} Hz", unit="Hz", ok=lambda v: v > self.f_min)
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise ValueError(f"`seed` = {self.seed!r} breaks the rule: must be a non-negative integer")

    def samples(self, t):
        """The voltage (V) at the sample times `t` (s, uniform, starting at the record's start).

        Raises ValueError when `t` is not uniform and increasing, or when a
        PRBS clock f_max is above the sample rate.
        """
        t = np.asarray(t, dtype=float)
        if t.ndim != 1 or t.size < 2 or not np.all(np.diff(t) > 0):
            raise ValueError("`t` must be a 1-D increasing array of at least 2 sample times")
        tau = t - t[0]
        ts = tau[1]
        if self.kind == "step":
            u = np.full(t.size, self.amplitude)
            u[0] = 0.0
        elif self.kind == "chirp":
            T = tau[-1]
            u = self.amplitude * np.sin(2 * np.pi * (self.f_min * tau + (self.f_max - self.f_min) * tau**2 / (2 * T)))
        elif self.kind == "prbs":
            hold = round(1.0 / (self.f_max * ts))
            if hold < 1:
                raise ValueError(
                    f"`f_max` = {self.f_max!r} Hz breaks the rule: a PRBS clock must not exceed the sample rate "
                    f"{1 / ts!r} Hz"
                )
            nbits = (t.size - 1) // hold + 1
            order = min(max(math.ceil(math.log2(nbits + 1)), 4), 30)
            rng = np.random.default_rng(self.seed)
            state = rng.integers(0, 2, order)
            state[rng.integers(order)] = 1  # a register of zeros never leaves zero
            seq = scipy.signal.max_len_seq(order, state=state, length=nbits)[0]
            u = np.zeros(t.size)
            u[1:] = self.amplitude * (2.0 * np.repeat(seq, hold)[: t.size - 1] - 1.0)
        else:
            k = np.arange(1, int(self.f_max // self.f_min) + 1)
            phase = np.random.default_rng(self.seed).uniform(0.0, 2 * np.pi, k.size)
            u = np.zeros(t.size)
            for start in range(0, k.size, 64):  # blocks keep the work array small
                kk = k[start:start + 64]
                u += np.cos(2 * np.pi * self.f_min * np.outer(tau, kk) + phase[start:start + 64]).sum(axis=1)
            u *= self.amplitude / np.max(np.abs(u))
        return self.offset + u

    def to_dict(self) -> dict:
        """The fields as a plain dict (written to a record's sidecar)."""
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class Experiment:
    """An identification experiment: condition, drive, sampling, sensors.

    Parameters
    ----------
    condition : {"free", "stick"}
        The actuator away from the spindle, or rolling on it in stick.
    mode : {"linear", "angular"}
        The motion mode of a stick experiment (ignored when free).
    excitation : Excitation
        The drive. Default: a 10 V multisine over 5 kHz .. 2 MHz.
    sample_rate : float
        Samples per second (Hz) of both the DAC and the sensors. Default
        5 MHz, 2.5 times the Nyquist limit of the fastest layer resonance of
        the dynamic set (1 MHz).
    duration : float
        Length of the record (s). Default 1 ms: about 16 decay times
        1/(zeta w) of the axial resonance of the dynamic set (64 us), enough
        to see its light damping.
    signals : tuple of str
        Measured signals (:data:`stickskid_ctrl.ident.dataio.SIGNALS`): ``dx_C``,
        ``phi``, ``dz`` = ri sin(phi) (6); in stick also ``x`` (linear mode)
        or ``theta`` (angular mode). Default ``("dx_C", "dz")``.
    noise : float
        Sensor noise standard deviation as a fraction of each noise-free
        signal's amplitude (half its peak-to-peak), >= 0. Default 0.01.
    sensor : Sensor or dict of str -> Sensor
        The sensors' own effects (low-pass, delay, offset, drift, coloured
        noise), one for every signal or one per signal; default none.
    log_start : float
        Time (s, >= 0) from the start of the drive, at rest, to the first
        logged sample; the record then starts where the drive has left it.
    """

    condition: str = "free"
    mode: str = "linear"
    excitation: Excitation = Excitation()
    sample_rate: float = 5.0e6
    duration: float = 1.0e-3
    signals: tuple = ("dx_C", "dz")
    noise: float = 0.01
    sensor: object = Sensor()
    log_start: float = 0.0

    def __post_init__(self):
        if self.condition not in CONDITIONS:
            raise ValueError(f"`condition` = {self.condition!r} breaks the rule: must be one of {CONDITIONS}")
        if self.mode not in MODES:
            raise ValueError(f"`mode` = {self.mode!r} breaks the rule: must be one of {MODES}")
        if not isinstance(self.excitation, Excitation):
            raise TypeError(f"`excitation` must be an Excitation, got {type(self.excitation).__name__}")
        check_real("sample_rate", self.sample_rate, "positive", unit="Hz")
        check_real("duration", self.duration, f"at least two samples, >= 1/sample_rate = {1 / self.sample_rate!r} s",
                   unit="s", ok=lambda v: v * self.sample_rate >= 1)
        check_real("noise", self.noise, "non-negative (fraction of the signal amplitude)", ok=lambda v: v >= 0)
        sig = tuple(self.signals) if not isinstance(self.signals, str) else (self.signals,)
        ok = allowed_signals(self.condition_dict)
        if not sig or any(s not in ok for s in sig) or len(set(sig)) != len(sig):
            raise ValueError(
                f"`signals` = {self.signals!r} breaks the rule: distinct names among {ok} for a {self.condition} "
                "experiment"
            )
        object.__setattr__(self, "signals", sig)
        sensors = self.sensor if isinstance(self.sensor, dict) else {n: self.sensor for n in sig}
        if set(sensors) - set(sig) or not all(isinstance(v, Sensor) for v in sensors.values()):
            raise ValueError(f"`sensor` = {self.sensor!r} breaks the rule: a Sensor, or a dict signal -> Sensor "
                             f"for signals among {sig}")
        check_real("log_start", self.log_start, "non-negative", unit="s")

    def sensor_of(self, name) -> Sensor:
        """The Sensor of signal `name`."""
        return self.sensor.get(name, Sensor()) if isinstance(self.sensor, dict) else self.sensor

    @property
    def condition_dict(self) -> dict:
        """The condition as a record stores it."""
        return {"kind": "free"} if self.condition == "free" else {"kind": "stick", "mode": self.mode}

    def times(self):
        """Sample times (s) of the drive from rest: ``k / sample_rate`` for k = 0 .. the last logged sample."""
        n = round((self.duration + self.log_start) * self.sample_rate) + 1
        return np.arange(n) * (1.0 / self.sample_rate)

    @property
    def first_logged(self) -> int:
        """Index in :meth:`times` of the first logged sample."""
        return round(self.log_start * self.sample_rate)


def plant_parameters(params, condition):
    """The Parameters and mode the hybrid plant is run with to be `condition`.

    Parameters
    ----------
    params : Parameters
    condition : dict
        ``{"kind": "free"}`` or ``{"kind": "stick", "mode": ...}``.

    Returns
    -------
    (Parameters, str)
        For "stick", `params` and the mode. For "free", `params` with a
        massless contact (m = 1e-12 J_C / rs^2) and "linear": the stick phase
        then has J = J_C + m rs^2 = J_C (1 + 1e-12) and T = m rs phi'' ~ 0,
        docs/model.md §6 with J = J_C and tau = 0.
    """
    check_params(params)
    condition = check_condition(condition)
    if condition["kind"] == "stick":
        return params, condition["mode"]
    # the inertias given as they are, so that they do not follow the tiny mass
    return dataclasses.replace(params, m=_FREE_MASS_FRACTION * params.J_C / params.rs**2, J_C=float(params.J_C),
                               J_O=float(params.J_O)), "linear"


def with_layer_frequencies(params, f1, zeta1, f2, zeta2):
    """`params` with a1, b1, a2, b2 from the layer's own resonances.

    ``a = 1/w^2`` and ``b = 2 zeta / w`` (w = 2 pi f), the second-order form
    of (5) and (7), as :meth:`Parameters.dynamic` builds them.

    Parameters
    ----------
    params : Parameters
    f1, f2 : float
        Natural frequencies (Hz) of the transversal (a1, b1) and axial
        (a2, b2) effects, > 0.
    zeta1, zeta2 : float
        Their damping ratios, >= 0.

    Examples
    --------
    >>> from stickskid_ctrl import Parameters
    >>> p = with_layer_frequencies(Parameters.dynamic(), 1e6, 0.005, 5e5, 0.005)
    >>> p == Parameters.dynamic()
    True
    """
    f1 = check_real("f1", f1, "positive", unit="Hz")
    f2 = check_real("f2", f2, "positive", unit="Hz")
    zeta1 = check_real("zeta1", zeta1, "non-negative")
    zeta2 = check_real("zeta2", zeta2, "non-negative")
    (a1, b1), (a2, b2) = layer_coefficients(f1, zeta1), layer_coefficients(f2, zeta2)
    return dataclasses.replace(params, a1=a1, b1=b1, a2=a2, b2=b2)


def _measure(result, params, names):
    """Noise-free measured signals from a plant run (docs/model.md (6), (25), (46))."""
    out = {}
    for name in names:
        if name == "dz":
            out[name] = params.ri * np.sin(result.phi)  # (6)
        else:
            out[name] = np.asarray(getattr(result, name), dtype=float).copy()
    return out


def simulate_experiment(params, experiment=None, *, seed=0, rtol=1e-9):
    """Simulate an identification experiment and return its noisy record.

    The hybrid plant (:func:`~stickskid_ctrl.simulate`, its nonlinear
    equations of docs/model.md §6 integrated by Runge-Kutta) is driven by the
    excitation's samples joined linearly, from rest at the first sample's
    voltage (its equilibrium), and sampled at the sample rate; white
    Gaussian sensor noise is added, seeded.

    Parameters
    ----------
    params : Parameters
        The truth (geometry, material, layer coefficients, contact).
    experiment : Experiment, optional
        Default :class:`Experiment` () (free actuator, 10 V multisine, 5 MHz,
        1 ms, dx_C and dz, 1 % noise).
    seed : int
        Seed of the sensor noise.
    rtol : float
        Relative tolerance of the plant's solver (default 1e-9, so that the
        integration error stays far below any sensor noise).

    Returns
    -------
    ResponseRecord
        With ``truth`` = `params`, the sensor's noise level and standard
        deviations in ``sensor``, the excitation in ``excitation``.

    Raises
    ------
    ValueError
        When a stick experiment skids (the friction demand reached mu_s N:
        lower the amplitude), or the plant's solver fails.
    TypeError
        For a `params` that is not Parameters or an `experiment` that is not
        an Experiment.
    """
    if experiment is None:
        experiment = Experiment()
    if not isinstance(experiment, Experiment):
        raise TypeError(f"`experiment` must be an Experiment, got {type(experiment).__name__}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"`seed` = {seed!r} breaks the rule: must be a non-negative integer")
    cond = experiment.condition_dict
    t = experiment.times()
    U = experiment.excitation.samples(t)
    ts = 1.0 / experiment.sample_rate
    # a sensor with dynamics or a delay sees the signal between samples: run the plant on a finer grid
    fine = 1 if all(experiment.sensor_of(n).bandwidth == math.inf and experiment.sensor_of(n).delay == 0
                    for n in experiment.signals) else _OVERSAMPLE
    r = _run_plant(params, cond, t, U, ts / fine, rtol, experiment.excitation.amplitude)
    clean = _measure(r, params, experiment.signals)
    k0 = experiment.first_logged
    logged = t[k0:]
    for name in experiment.signals:
        clean[name] = sensed(r.t, clean[name], logged, experiment.sensor_of(name))
    noisy, std = _add_noise(clean, experiment, logged, seed)
    units = {"t": "us", "U": "V"}
    units.update({n: ("nm" if SIGNALS[n][1] == "m" else "urad") for n in experiment.signals})
    sensor = {
        "noise_level": experiment.noise,
        "noise_reference": "half the peak-to-peak of the noise-free signal",
        "noise_std": std,
        "noise_seed": int(seed),
        "description": "synthetic: white Gaussian noise on every signal",
    }
    lab = {n: experiment.sensor_of(n) for n in experiment.signals if not experiment.sensor_of(n).ideal}
    if lab:
        sensor["description"] = "synthetic: sensors with their own effects (see 'lab')"
        sensor["lab"] = {n: {k: (None if v == math.inf else v) for k, v in dataclasses.asdict(sen).items()}
                         for n, sen in lab.items()}
    if k0:
        sensor["log_start"] = experiment.log_start
    t, U = logged, U[k0:]
    return ResponseRecord(
        t=t, U=U, signals=noisy, sample_rate=float(experiment.sample_rate), condition=cond,
        excitation=experiment.excitation.to_dict(), sensor=sensor, input_hold="linear", truth=params,
        units=units,
    )


def _add_noise(clean, experiment, logged, seed):
    """The logged signals: noise-free ones plus seeded noise (white or AR(1)), offset and drift."""
    rng = np.random.default_rng(seed)
    noisy, std = {}, {}
    for name in experiment.signals:
        y, sen = clean[name], experiment.sensor_of(name)
        ptp = float(y.max() - y.min())
        std[name] = float(experiment.noise * 0.5 * ptp)
        w = rng.standard_normal(y.size)
        if sen.noise_pole:  # AR(1) with the same stationary standard deviation
            rho = sen.noise_pole
            w[1:] *= math.sqrt(1 - rho * rho)
            w = scipy.signal.lfilter([1.0], [1.0, -rho], w)
        noisy[name] = y + std[name] * w + ptp * (sen.offset + sen.drift * (logged - logged.mean()) / np.ptp(logged))
    return noisy, std


def _run_plant(params, cond, t, U, sample_time, rtol, amplitude):
    """The hybrid plant driven by U (joined linearly) from rest at U[0], sampled every `sample_time`."""
    plant_p, mode = plant_parameters(params, cond)
    r = simulate(plant_p, PiecewiseLinear(t, U), mode, float(t[-1]), initial=equilibrium_state(plant_p, mode, U[0]),
                 sample_time=sample_time, stick_solver="rk", rtol=rtol)
    if not r.success:
        raise ValueError(f"the plant simulation of the experiment failed: {r.message}")
    if np.any(r.phase != STICK) or r.n_switches:
        t_skid = r.switch_t[0] if r.switch_t.size else r.t[np.argmax(r.phase != STICK)]
        raise ValueError(
            f"the hemisphere skidded at t = {t_skid:.4g} s: a stick experiment needs the friction demand below "
            f"mu_s N = {params.mu_s * params.N:.3g} N; lower the excitation `amplitude` ({amplitude!r} V)"
        )
    n = round((t[-1] - t[0]) / sample_time) + 1
    if r.t.size != n or not np.allclose(r.t, t[0] + np.arange(n) * sample_time, rtol=0, atol=1e-3 * sample_time):
        raise ValueError("the plant's output grid does not match the sample times")  # guard, not expected
    return r
