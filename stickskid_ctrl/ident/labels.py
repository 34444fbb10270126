"""Swapped column labels, told before any fit from what the record states and from the layer's physics.

Two checks, each cheap (no fit, no simulation):

* **The drive is the stated excitation.** A record that states its
  excitation in full (the fields of :class:`~stickskid_ctrl.ident.experiment.Excitation`,
  as :func:`~stickskid_ctrl.ident.experiment.simulate_experiment` and the
  lab's sidecars write them) says what `U` is, sample by sample. A `U` that
  does not follow it (correlation below :data:`MIN_CORRELATION`), while
  another column does, is that column's label swapped with `U`'s (the
  drive is taken from the first sample, and from t = 0 for a record logged
  late); a `U` that follows it but peaks above its amplitude has the wrong
  unit.
* **Each layer equation has its own sign** (docs/model.md §3). Free of the
  spindle, well below a mode, dz and phi follow ``q33 d33 U`` and dx_C follows
  ``q31 d31 U``. When the prior gives these opposite signs (PIC 151:
  d31 < 0 < d33) and both measured low-frequency gains have the sign of the
  other equation, the two columns are swapped.

A response's lag behind the drive (the group delay of an all-pole layer is
positive) would be a prior-free test, but its estimate over a short record
is not reliable: a mode with damping below 1 % is narrower than any
spectral bin of a 1 ms record, and the estimated phase then leads as often
as it lags.

Private: :func:`~stickskid_ctrl.ident.identify.identify_piezo` calls
:func:`check_labels`.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import scipy.signal

from .experiment import Excitation

__all__ = ["MIN_CORRELATION", "check_labels"]

#: Least correlation of `U` with the stated excitation: a record's own drive follows it to
#: better than 1e-6 (the file's 8 digits), a response of the layer to it stays below about 0.9
#: (its modes' phase shift), so 0.99 leaves room for a lab amplifier's distortion.
MIN_CORRELATION = 0.99
#: Largest relative excess of U's peak over the stated amplitude before its unit is suspect.
SCALE_TOLERANCE = 0.1

_AXIAL = ("phi", "dz")
_TRANSVERSAL = ("dx_C",)
_FIELDS = {f.name for f in dataclasses.fields(Excitation)}


def _stated_drives(rec):
    # the drive the record says it applied, from its first sample or from t = 0 (a record logged
    # late, or a segment of one); none if it does not say it in full
    exc = rec.excitation
    if not isinstance(exc, dict) or set(exc) != _FIELDS:
        return []
    try:
        exc = Excitation(**exc)
        drives = [exc.samples(rec.t)]
        n0 = round(rec.t[0] * rec.sample_rate)
        if 0 < n0 <= 10 * rec.t.size:
            drives.append(exc.samples(np.arange(n0 + rec.t.size) / rec.sample_rate)[n0:])
    except (TypeError, ValueError):
        return []
    return [d for d in drives if np.ptp(d) > 0]


def _correlation(a, b):
    a, b = a - a.mean(), b - b.mean()
    den = math.sqrt(float(np.dot(a, a)) * float(np.dot(b, b)))
    return float(np.dot(a, b)) / den if den > 0 else 0.0


def _check_drive(rec):
    drives = _stated_drives(rec)
    if not drives:
        return
    what = f"{rec.excitation['kind']} of {rec.excitation['amplitude']!r} V"
    r_u = max(_correlation(rec.U, d) for d in drives)
    if r_u < MIN_CORRELATION:
        # another column that follows the stated drive is the swap; none: the record's drive may
        # start elsewhere than it says, which is no reason to refuse it
        r = {n: max(_correlation(y, d) for d in drives) for n, y in rec.signals.items()}
        best = max(r, key=r.get) if r else None
        if best is not None and r[best] >= MIN_CORRELATION:
            raise ValueError(f"columns `U` and `{best}` look swapped: {best} follows the record's stated excitation "
                             f"({what}; correlation {r[best]:.4f}), U does not ({r_u:.3f}); check the record's "
                             "labels (the CSV header)")
        return
    # a multisine is scaled to its amplitude over the whole drive, so a segment peaks lower, never higher
    peak = float(np.max(np.abs(rec.U - rec.excitation["offset"])))
    if peak > (1 + SCALE_TOLERANCE) * rec.excitation["amplitude"]:
        raise ValueError(f"column `U` peaks at {peak:.4g} V from the offset, {peak / rec.excitation['amplitude']:.4g} "
                         f"times the record's stated excitation ({what}): check the unit of U (volts)")


def _low_gain_sign(u, y, fs, f_mode):
    # sign of the gain well below the mode (phase within about 45 degrees of 0 or 180), 0 if not excited there
    nper = max(16, min(256, u.size // 4))
    f, Puu = scipy.signal.welch(u, fs, nperseg=nper)
    _, Pyu = scipy.signal.csd(u, y, fs, nperseg=nper)  # E[conj(U) Y]: the gain's sign is Re(Pyu)'s
    low = np.flatnonzero((Puu > 1e-3 * Puu.max()) & (f > 0) & (f < 0.3 * f_mode))[:3]  # the lowest lines
    return float(np.sign(np.sum(Pyu[low].real))) if low.size else 0.0


def _mode_frequency(a, b):
    # natural frequency (Hz) of a s^2 + b s + 1 (first order when a = 0, static: infinite)
    tau = math.sqrt(a) if a > 0 else b
    return 1.0 / (2 * math.pi * tau) if tau > 0 else math.inf


def _check_signs(rec, params):
    g31, g33 = params.q31 * params.d31, params.q33 * params.d33
    if rec.condition.get("kind") != "free" or not g31 * g33 < 0:
        return  # in stick the contact's stress enters both equations: their signs are not the layer's alone
    sign = {**{n: math.copysign(1.0, g33) for n in _AXIAL}, **{n: math.copysign(1.0, g31) for n in _TRANSVERSAL}}
    f_mode = {**{n: _mode_frequency(params.a2, params.b2) for n in _AXIAL},
              **{n: _mode_frequency(params.a1, params.b1) for n in _TRANSVERSAL}}
    wrong = [n for n in rec.signals
             if n in sign and _low_gain_sign(rec.U, rec.signals[n], rec.sample_rate, f_mode[n]) == -sign[n]]
    for a in (n for n in wrong if n in _AXIAL):
        for b in (n for n in wrong if n in _TRANSVERSAL):
            raise ValueError(f"columns `{a}` and `{b}` look swapped: well below its mode {a} has the sign of "
                             f"q31 d31 U and {b} that of q33 d33 U (the prior's signs are opposite); check the "
                             "record's labels (the CSV header)")


def check_labels(rec, params):
    """Refuse a record whose column labels are swapped (see the module's docstring).

    Parameters
    ----------
    rec : ResponseRecord
        The record, signals in SI units.
    params : Parameters
        The prior: signs of q31 d31 and q33 d33, frequencies of the modes.

    Raises
    ------
    ValueError
        Naming the columns that look swapped and the evidence.
    """
    _check_drive(rec)
    _check_signs(rec, params)
