"""The options of an identification: what to fit, what the lab knows, which nuisances to detect.

:func:`resolve_options` reads the arguments of
:func:`~stickskid_ctrl.ident.identify.identify_piezo` and the record's
sidecar fields into, for each nuisance, what is known, what is to be
estimated and what is left to detection; :func:`first_spec` and
:func:`full_spec` turn them into the :class:`~stickskid_ctrl.ident.fit.ModelSpec`
of the first fit and of the fit with every detectable nuisance.
"""

from __future__ import annotations

import dataclasses
import math

from .._validate import check_int
from .diagnosis import check_prior, check_record
from .fit import ModelSpec
from .nuisance import SENSOR_ORDERS

__all__ = ["AXIAL", "FITTABLE", "MIXED", "TRANSVERSAL", "check_arguments", "first_spec", "fit_names", "full_spec",
           "resolve_options"]

#: Names identify_piezo can fit.
FITTABLE = ("a1", "b1", "a2", "b2", "q31", "q33")
#: Signals that see the axial mode only, mostly the transversal one, both.
AXIAL = ("phi", "dz")
TRANSVERSAL = ("dx_C",)
MIXED = ("x", "theta")

def check_arguments(data, params, validation, holdout, lags, max_nfev=200):
    check_record(data, "data")
    params = check_prior(params)
    if validation is not None:
        check_record(validation, "validation")
        if validation.condition != data.condition or validation.signal_names != data.signal_names:
            raise ValueError("`validation` must have the condition and signals of `data`: "
                             f"{validation.condition} {validation.signal_names} vs {data.condition} "
                             f"{data.signal_names}")
        holdout = 0.0
    if isinstance(holdout, bool) or not isinstance(holdout, (int, float)) or not 0 <= holdout <= 0.9:
        raise ValueError(f"`holdout` = {holdout!r} breaks the rule: must be a fraction in [0, 0.9]")
    check_int("lags", lags)
    check_int("max_nfev", max_nfev)
    return params, holdout


def fit_names(fit, names, gains):
    has_axial = any(n in AXIAL + MIXED for n in names)
    has_trans = any(n in TRANSVERSAL + MIXED for n in names)
    if fit is None:
        fit = (["a2", "b2"] if has_axial else []) + (["a1", "b1"] if has_trans else [])
        if gains:
            fit += (["q33"] if has_axial else []) + (["q31"] if has_trans else [])
    else:
        fit = list(fit) if not isinstance(fit, str) else [fit]
        bad = [f for f in fit if f not in FITTABLE] + ([fit[0]] if len(set(fit)) != len(fit) else [])
        if bad or not fit:
            raise ValueError(f"`fit` = {fit!r} breaks the rule: distinct names among {FITTABLE}")
        if gains:
            fit += [g for g, ok in (("q33", has_axial), ("q31", has_trans)) if ok and g not in fit]
    return [f for f in FITTABLE if f in fit]


def _per_signal(value, names, what, rule):
    # a number for every signal, or a dict signal -> number
    if isinstance(value, dict):
        bad = [k for k in value if k not in names]
        if bad:
            raise ValueError(f"`{what}` names {bad}, not measured; signals: {names}")
        return dict(value)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not rule(value):
        raise ValueError(f"`{what}` = {value!r} breaks the rule: {what} options or a number per signal")
    return {n: float(value) for n in names}


def resolve_options(data, initial, trend, delay, sensor, noise):
    """Each nuisance: what is known, what is to be estimated, what is left to detection ("auto")."""
    names = data.signal_names
    ts = 1.0 / data.sample_rate
    if initial not in ("auto", "rest", "estimate"):
        raise ValueError(f"`initial` = {initial!r} breaks the rule: one of 'auto', 'rest', 'estimate'")
    if trend not in ("auto", "none", "drift"):
        raise ValueError(f"`trend` = {trend!r} breaks the rule: one of 'auto', 'none', 'drift'")
    if initial == "auto" and data.starts_at_rest is not None:
        initial = "rest" if data.starts_at_rest else "estimate"
    opts = {"initial": initial, "trend": trend, "delay_fixed": {}, "delay_fit": (), "delay_auto": (),
            "sensor_fixed": {}, "sensor_fit": {}, "sensor_auto": (), "noise": noise}
    known_delay = {n: v / ts for n, v in data.delay.items()}
    if isinstance(delay, str):
        if delay not in ("auto", "none", "estimate"):
            raise ValueError(f"`delay` = {delay!r} breaks the rule: 'auto', 'none', 'estimate' or seconds")
        opts["delay_fixed"] = known_delay if delay == "auto" else {}
        free = tuple(n for n in names if n not in opts["delay_fixed"])
        opts["delay_fit" if delay == "estimate" else "delay_auto"] = free if delay != "none" else ()
    else:
        opts["delay_fixed"] = {n: v / ts for n, v in _per_signal(delay, names, "delay", lambda v: v >= 0).items()}
    known_sensor = {n: (1.0 / (2 * math.pi * f * ts), int(data.sensor_order.get(n, 1)))
                    for n, f in data.sensor_bandwidth.items()}
    if isinstance(sensor, str):
        if sensor not in ("auto", "none"):
            raise ValueError(f"`sensor` = {sensor!r} breaks the rule: 'auto', 'none', an order (1, 2) or a dict "
                             "signal -> (bandwidth Hz, order)")
        if sensor == "auto":
            opts["sensor_fixed"] = known_sensor
            opts["sensor_auto"] = tuple(n for n in names if n not in known_sensor)
    elif isinstance(sensor, dict):
        opts["sensor_fixed"] = {n: (1.0 / (2 * math.pi * f * ts), int(o)) for n, (f, o) in sensor.items()}
    elif sensor in SENSOR_ORDERS and not isinstance(sensor, bool):
        opts["sensor_fixed"] = known_sensor
        opts["sensor_fit"] = {n: sensor for n in names if n not in known_sensor}
    else:
        raise ValueError(f"`sensor` = {sensor!r} breaks the rule: 'auto', 'none', an order (1, 2) or a dict "
                         "signal -> (bandwidth Hz, order)")
    if not (noise in ("auto", "white") or (isinstance(noise, int) and not isinstance(noise, bool)
                                           and 0 <= noise <= 8)):
        raise ValueError(f"`noise` = {noise!r} breaks the rule: 'auto', 'white' or an AR order 0..8")
    return opts


def first_spec(opts, diagnosis, names):
    """The model the first fit uses: the known and requested nuisances, and those the diagnosis found."""
    ar = {}
    if isinstance(opts["noise"], int) and opts["noise"] > 0:
        ar = {n: opts["noise"] for n in names}
    elif opts["noise"] == "auto":
        ar = {n: diagnosis.noise_order[n] for n in diagnosis.coloured}
    return ModelSpec(
        initial=opts["initial"] == "estimate" or (opts["initial"] == "auto" and not diagnosis.at_rest),
        trend=tuple(names) if opts["trend"] == "drift" else (),
        delay_fit=tuple(opts["delay_fit"]) + tuple(n for n in opts["delay_auto"] if n in diagnosis.delayed),
        delay_fixed=opts["delay_fixed"], sensor_fit=dict(opts["sensor_fit"]), sensor_fixed=opts["sensor_fixed"],
        ar=ar,
    )


def full_spec(spec, opts, names, lags_too):
    """`spec` with every nuisance left to detection (the delays and sensors only if `lags_too`)."""
    spec = dataclasses.replace(spec, initial=spec.initial or opts["initial"] == "auto",
                               trend=tuple(names) if opts["trend"] != "none" else spec.trend)
    if not lags_too:
        return spec
    return dataclasses.replace(spec, delay_fit=tuple(dict.fromkeys(spec.delay_fit + tuple(opts["delay_auto"]))),
                               sensor_fit={**spec.sensor_fit, **{n: 1 for n in opts["sensor_auto"]}})
