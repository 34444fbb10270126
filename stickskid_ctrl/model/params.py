"""Physical parameters of the stick-skid microsystem (one microactuator).

Every quantity lives once, here, in SI units, under the paper's symbol
(docs/model.md §2). Two documented sets are provided:

* :meth:`Parameters.paper` -- the quasi-static layer (a1 = b1 = a2 = b2 = 0)
  that the paper simulated for its Fig. 14;
* :meth:`Parameters.dynamic` -- the same geometry with the layer's own
  second-order dynamics, for control work.

Examples
--------
>>> from stickskid_ctrl import Parameters
>>> p = Parameters.paper()
>>> round(p.q33 * p.d33 * 150.0 / p.ri, 7)    # quasi-static phi at 150 V (rad)
7.5e-05
>>> import dataclasses
>>> dataclasses.replace(p, N=2.0).N
2.0
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field, fields
from pathlib import Path

__all__ = ["Parameters", "MODES", "DERIVED", "Derived", "check_mode", "check_params", "layer_coefficients", "layer_resonance"]

#: The two motion modes of the microsystem (docs/model.md §1).
MODES = ("linear", "angular")

_RHO_SAPPHIRE = 3980.0  # kg/m^3, docs/model.md §2 (sapphire)
_RS = 0.5e-3  # m, hemisphere radius (geometry, see the field doc)
_R = 10.0e-3  # m, spindle radius: 20 mm diameter (paper, section II)


class Derived(float):
    """A float that a :class:`Parameters` field holds when it was derived from the others, not given.

    The hemisphere's mass and inertias (``m``, ``J_C``, ``J_O``) are derived
    from its radius ``rs`` (and the spindle's ``R``) unless given: a copy
    made by :func:`dataclasses.replace` carries the marked value, so the copy
    derives it again from its own ``rs`` and ``R``. A plain number given for
    the field stays as given.
    """

    __slots__ = ()

    def __repr__(self):
        return float.__repr__(self)


def _hemisphere_mass(rs):
    return (2.0 / 3.0) * math.pi * rs**3 * _RHO_SAPPHIRE  # kg, sapphire hemisphere


def _inertia_C(m, rs):
    return 0.4 * m * rs**2  # kg m^2, (2/5) m rs^2, docs/model.md §2 (g ~ rs)


def _inertia_O(J_C, m, R, rs):
    return J_C + m * (R + rs) ** 2  # kg m^2, parallel axes, C at R + rs from O


#: The fields derived from the geometry unless given, in the order they are derived.
DERIVED = ("m", "J_C", "J_O")
_M = Derived(_hemisphere_mass(_RS))
_J_C = Derived(_inertia_C(_M, _RS))
_J_O = Derived(_inertia_O(_J_C, _M, _R, _RS))

# Layer resonances of the dynamic set (see Parameters.dynamic): the data sheet's
# frequency constant N1 = 1500 Hz m over layer lengths of 1.5 mm and 3 mm, and
# Qm = 100, i.e. a damping ratio 1/(2 Qm).
_F1 = 1.0e6  # Hz, transversal effect (a1, b1)
_F2 = 0.5e6  # Hz, axial effect (a2, b2)
_ZETA = 1.0 / (2.0 * 100.0)


# Rules of a single field: name -> (text, test). The text is what an error says and
# what ``describe()`` shows; cross-field rules are in Parameters.__post_init__.
_RULES = {
    "finite": ("finite", lambda v: True),
    "positive": ("positive", lambda v: v > 0),
    "non-negative": ("non-negative", lambda v: v >= 0),
}

#: Fastest response allowed to a layer effect (Hz): a root of a s^2 + b s + 1 beyond
#: 2 pi times this is refused. The layer's lowest modes are N1 / length (1500 Hz m over
#: millimetres: MHz); 1 GHz would be a layer a micrometre long, and an explicit
#: integrator would need about 1e5 steps per drive period per MHz of it.
MAX_LAYER_RATE = 1.0e9

#: Smallest presliding deflection mu_s / sigma0 allowed (m). LuGre's bristles stand for
#: asperities deflecting nanometres to micrometres before sliding; below a picometre (a
#: hundredth of an atomic spacing) the picture has no meaning, and the skid's bristle
#: mode (sqrt(sigma0 N / m)) becomes too stiff to integrate (about 6e4 steps a period
#: at sigma0 = 1e12 1/m already).
MIN_PRESLIDING = 1.0e-12


_LAYER_RULE = "a{0} s^2 + b{0} s + 1 responds no faster than 1 GHz (MAX_LAYER_RATE)"


def _f(default, unit, doc, rule="finite", also=None):
    # metadata "check": the single-field rule's key; "rule": its text, with `also`, a rule on several fields
    text = _RULES[rule][0] + (f"; {also}" if also else "")
    return field(default=default, metadata={"unit": unit, "doc": doc, "rule": text, "check": rule})


def check_mode(mode):
    """Return `mode` if it is ``"linear"`` or ``"angular"``, else raise ValueError."""
    if mode not in MODES:
        raise ValueError(f"`mode` must be one of {MODES}, got {mode!r}")
    return mode


def check_params(params, name="params"):
    """Return `params` if it is a :class:`Parameters`, else raise TypeError naming the argument `name`."""
    if not isinstance(params, Parameters):
        raise TypeError(f"`{name}` must be a stickskid_ctrl.Parameters, got {type(params).__name__}")
    return params


def layer_coefficients(f, zeta):
    """(a, b) of a layer effect a y'' + b y' + y = F with natural frequency `f` (Hz) and damping ratio `zeta`.

    ``a = 1/w^2`` (s^2) and ``b = 2 zeta / w`` (s), w = 2 pi f: the second-order
    form of (5) and (8'). :func:`layer_resonance` is the inverse.

    Examples
    --------
    >>> a, b = layer_coefficients(1e6, 0.005)
    >>> layer_resonance(a, b) == (1e6, 0.005)
    True
    """
    w = 2 * math.pi * f
    return 1.0 / w**2, 2 * zeta / w


def layer_resonance(a, b):
    """Natural frequency (Hz) and damping ratio of a y'' + b y' + y = F; the inverse of :func:`layer_coefficients`.

    An effect with no inertia (a = 0) has frequency ``inf`` and damping ratio
    ``inf`` (first order, b > 0) or 0 (static).
    """
    if a > 0:
        w = 1.0 / math.sqrt(a)
        return w / (2 * math.pi), b * w / 2
    return math.inf, (math.inf if b > 0 else 0.0)


@dataclass(frozen=True)
class Parameters:
    """Parameters of one microactuator and its contact, SI units.

    Fields carry the paper's symbols (docs/model.md §2). The defaults are the
    paper set (:meth:`paper`); each field's metadata holds its ``unit``,
    a ``doc`` string naming the source of its default, and its validity
    ``rule``. Construction validates every field and raises ValueError
    naming the field, its value and the rule broken.

    Use :func:`dataclasses.replace` to change a field; the copy is validated.
    """

    # --- PIC 151 layer (PI Ceramic standard data sheet, docs/model.md §2) ----------
    d31: float = _f(
        -2.10e-10,
        "m/V",
        "transversal charge constant, PIC 151 data sheet (any sign; 0 is a layer without transversal "
        "effect, which the model handles)",
    )
    d33: float = _f(5.00e-10, "m/V", "axial charge constant, PIC 151 data sheet", "positive")
    s11: float = _f(15.0e-12, "m^2/N", "elastic compliance s11E, PIC 151 data sheet", "positive")
    s13: float = _f(
        -7.0e-12,
        "m^2/N",
        "elastic compliance s13E: not on the standard sheet; the value docs/model.md §2 "
        "quotes from published full matrices for PIC 151",
    )
    e: float = _f(0.5e-3, "m", "layer thickness, paper section II", "positive")
    ri: float = _f(
        1.0e-3,
        "m",
        "internal radius of an electrode: geometry, chosen so that the quasi-static "
        "phi = q33 d33 U / ri is 7.5e-5 rad at 150 V, the paper's Fig. 14",
        "positive",
    )
    S: float = _f(
        8.0e-6, "m^2", "surface of the two electrodes: geometry, two pads of 2 mm x 2 mm", "positive"
    )
    q31: float = _f(1.0, "-", "FEM corrector of the transversal effect: 1 (no correction)", "positive")
    q33: float = _f(1.0, "-", "FEM corrector of the axial effect: 1 (no correction)", "positive")
    a1: float = _f(0.0, "s^2", "inertial coefficient, transversal effect: 0, quasi-static", "non-negative", _LAYER_RULE.format("1"))
    b1: float = _f(0.0, "s", "viscous coefficient, transversal effect: 0, quasi-static", "non-negative", _LAYER_RULE.format("1"))
    a2: float = _f(0.0, "s^2", "inertial coefficient, axial effect: 0, quasi-static", "non-negative", _LAYER_RULE.format("2"))
    b2: float = _f(0.0, "s", "viscous coefficient, axial effect: 0, quasi-static", "non-negative", _LAYER_RULE.format("2"))
    # --- sapphire hemisphere and spindle ----------------------------------------
    rs: float = _f(
        _RS,
        "m",
        "hemisphere radius: geometry, 0.5 mm, so that the step rs * phi_max is "
        "about 37 nm as in Fig. 14",
        "positive",
    )
    m: float = _f(_M, "kg", "hemisphere mass (2/3) pi rs^3 rho, sapphire 3980 kg/m^3; derived from rs unless given",
                  "positive")
    J_C: float = _f(_J_C, "kg m^2", "inertia about C, (2/5) m rs^2 (docs/model.md §2); derived unless given",
                    "positive")
    J_O: float = _f(_J_O, "kg m^2", "inertia about the spindle axis, J_C + m (R + rs)^2; derived unless given",
                    "positive")
    R: float = _f(_R, "m", "spindle radius, 20 mm diameter (paper section II)", "positive")
    # --- contact and LuGre friction (docs/model.md §5) -----------------------------
    N: float = _f(
        1.0,
        "N",
        "radial load: chosen for the quasi-static layer so that the stick ringing "
        "(about 0.03 N of demand at 150 V) stays 8x below mu_s N and the abrupt "
        "slope (about 1.5 N) exceeds it 6x (docs/model.md §10)",
        "positive",
    )
    sigma0: float = _f(
        1.0e8,
        "1/m",
        "normalised bristle stiffness: chosen so that the presliding deflection "
        "mu_s / sigma0 = 2.5 nm is small against a step",
        "positive",
        "mu_s / sigma0 >= 1e-12 m (MIN_PRESLIDING)",
    )
    sigma1: float = _f(
        1.0,
        "s/m",
        "normalised bristle damping: order 1 s/m for a milligram hemisphere "
        "(docs/model.md §10), not Canudas de Wit's 316",
        "non-negative",
    )
    sigma2: float = _f(0.4, "s/m", "normalised viscous damping, Canudas de Wit et al. 1995 Table I", "non-negative")
    mu_c: float = _f(
        0.20,
        "-",
        "Coulomb friction coefficient, sapphire on steel, typical. Positive: (12) divides by "
        "g(V) = mu_c + (mu_s - mu_c) exp(-(V/v_s)^2), which mu_c = 0 lets vanish at sliding "
        "speeds (LuGre needs F_c > 0, Canudas de Wit et al. 1995)",
        "positive",
    )
    mu_s: float = _f(0.25, "-", "static friction coefficient, sapphire on steel, typical", "positive",
                    ">= mu_c")
    v_s: float = _f(1.0e-3, "m/s", "Stribeck velocity, Canudas de Wit et al. 1995 Table I", "positive")

    def __post_init__(self):
        self._derive()
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise TypeError(f"Parameters field `{f.name}` must be a real number, got {value!r}")
            rule, ok = _RULES[f.metadata["check"]]
            if not (math.isfinite(value) and ok(value)):
                raise ValueError(
                    f"Parameters field `{f.name}` = {value!r} breaks the rule: must be finite"
                    + ("" if rule == "finite" else f" and {rule}")
                )
        if self.mu_s < self.mu_c:
            raise ValueError(
                f"Parameters field `mu_s` = {self.mu_s!r} breaks the rule: must be >= mu_c = {self.mu_c!r}"
            )
        if self.mu_s / self.sigma0 < MIN_PRESLIDING:
            raise ValueError(
                f"Parameters field `sigma0` = {self.sigma0!r} 1/m breaks the rule: the presliding deflection "
                f"mu_s / sigma0 = {self.mu_s / self.sigma0:.3g} m must be >= {MIN_PRESLIDING:g} m "
                f"(sigma0 <= {self.mu_s / MIN_PRESLIDING:.3g} 1/m with mu_s = {self.mu_s!r})"
            )
        for k, (a, b) in enumerate(((self.a1, self.b1), (self.a2, self.b2)), start=1):
            rate = _fastest_rate(a, b)
            if rate > 2 * math.pi * MAX_LAYER_RATE:
                raise ValueError(
                    f"Parameters fields `a{k}` = {a!r} s^2, `b{k}` = {b!r} s break the rule: the layer effect "
                    f"a{k} s^2 + b{k} s + 1 must respond no faster than {MAX_LAYER_RATE:g} Hz (its fastest "
                    f"root is {rate / (2 * math.pi):.3g} Hz); 0 and 0 is the quasi-static layer"
                )

    def _derive(self):
        # m, J_C and J_O not given (still Derived) follow rs and R; see Derived
        rs, R = self.rs, self.R
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in (rs, R)):
            return  # the field checks name the bad value
        if isinstance(self.m, Derived):
            object.__setattr__(self, "m", Derived(_hemisphere_mass(rs)))
        if isinstance(self.J_C, Derived) and isinstance(self.m, (int, float)):
            object.__setattr__(self, "J_C", Derived(_inertia_C(self.m, rs)))
        if isinstance(self.J_O, Derived) and isinstance(self.m, (int, float)) and isinstance(self.J_C, (int, float)):
            object.__setattr__(self, "J_O", Derived(_inertia_O(self.J_C, self.m, R, rs)))

    @property
    def derived(self) -> tuple:
        """Names of the fields derived from the others (not given): a subset of ``DERIVED``."""
        return tuple(k for k in DERIVED if isinstance(getattr(self, k), Derived))

    # ------------------------------------------------------------------ sets
    @classmethod
    def paper(cls) -> "Parameters":
        """The paper's set: quasi-static layer (a1 = b1 = a2 = b2 = 0), N = 1 N.

        This is what reproduces Fig. 14 with the default :class:`~stickskid_ctrl.Sawtooth`.
        With no layer dynamics the only inertia in stick is the hemisphere's:
        it rings undamped at about 12 MHz (docs/model.md §6). The load N is chosen
        so that this ringing stays well below static friction.
        """
        return cls()

    @classmethod
    def dynamic(cls) -> "Parameters":
        """The same geometry with the layer's own second-order dynamics.

        a1, b1 from a transversal resonance at 1 MHz and a2, b2 from an axial
        one at 500 kHz -- the data sheet's frequency constant N1 = 1500 Hz m
        over 1.5 mm and 3 mm of layer -- with damping ratio 1/(2 Qm) = 0.005
        (Qm = 100, data sheet): ``a = 1/w^2``, ``b = 2 zeta / w``. Both
        resonance periods divide the default fall time (2 us), so the abrupt
        slope leaves almost no residual ringing (a ramp lasting a whole
        number of natural periods excites none).

        The load N = 0.02 N is chosen for these dynamics: the abrupt slope then
        asks about 12x the static friction mu_s N of the stick phase and the
        ramp's ringing about a quarter of it, so the hemisphere skids once per
        abrupt slope down to about 13 V of amplitude.
        """
        (a1, b1), (a2, b2) = layer_coefficients(_F1, _ZETA), layer_coefficients(_F2, _ZETA)
        return cls(a1=a1, b1=b1, a2=a2, b2=b2, N=0.02)

    # ------------------------------------------------------------- derived
    @property
    def quasi_static(self) -> bool:
        """True when the layer has no dynamics of its own (a1 = b1 = a2 = b2 = 0)."""
        return self.a1 == 0 and self.b1 == 0 and self.a2 == 0 and self.b2 == 0

    def stick_inertia(self, mode) -> float:
        """J of the stick phase (kg m^2): J_equ (19) or J_C + m rs^2 (40)."""
        if check_mode(mode) == "angular":
            return (self.J_O * self.rs**2 + self.J_C * self.R * (self.R + self.rs)) / self.R**2
        return self.J_C + self.m * self.rs**2

    def stick_force_gain(self, mode) -> float:
        """T / phi_ddot in stick (N s^2/rad): J_O rs / R^2 (Correction 2) or m rs (39)."""
        if check_mode(mode) == "angular":
            return self.J_O * self.rs / self.R**2
        return self.m * self.rs

    def position_gain(self, mode) -> float:
        """d(x_C)/d(phi) in stick: rs (m/rad, linear) or rs/R (rad/rad, angular)."""
        return self.rs if check_mode(mode) == "linear" else self.rs / self.R

    def layer_frequencies(self):
        """Natural frequencies (Hz) and damping ratios of the two layer effects.

        Returns ``((f1, zeta1), (f2, zeta2))``; a frequency is ``inf`` for an
        effect with no inertia (a = 0).
        """
        return layer_resonance(self.a1, self.b1), layer_resonance(self.a2, self.b2)

    # ---------------------------------------------------------------- JSON
    def to_dict(self) -> dict:
        """The fields as a plain dict of floats (derived ones included: see :attr:`derived`)."""
        return {k: float(v) for k, v in dataclasses.asdict(self).items()}

    def to_json(self, path=None) -> str:
        """Serialise to JSON (floats written with repr: lossless); write `path` if given.

        The fields derived from the others are listed under ``"derived"``:
        :meth:`from_json` derives them again, so the loaded parameters still
        follow ``rs``.
        """
        text = json.dumps({"stickskid_ctrl.Parameters": self.to_dict(), "derived": list(self.derived)}, indent=2)
        if path is not None:
            Path(path).write_text(text + "\n")
        return text

    @classmethod
    def from_dict(cls, data) -> "Parameters":
        """Build from a dict of field values (numbers; missing fields keep the paper's default).

        Raises
        ------
        ValueError
            For unknown field names or a value that breaks a field's rule.
        TypeError
            For `data` that is not a dict, or a value that is not a real number
            (strings, None and booleans are refused, not converted).
        """
        if not isinstance(data, dict):
            raise TypeError(f"Parameters data must be a dict of field values, got {type(data).__name__}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(map(str, set(data) - known))
        if unknown:
            raise ValueError(f"unknown Parameters field(s) {unknown}; known: {sorted(known)}")
        values = {}
        for k, v in data.items():
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise TypeError(f"Parameters field `{k}` must be a real number, got {v!r}")
            values[k] = float(v)
        return cls(**values)

    @classmethod
    def from_json(cls, source) -> "Parameters":
        """Load from a JSON string (starting with ``{``) or a file path, as written by :meth:`to_json`.

        Raises
        ------
        ValueError
            For text that is not JSON, not a JSON object, or holds bad fields;
            the message names the file when there is one.
        OSError
            When the file cannot be read (the message names it).
        """
        text = str(source)
        where = "JSON text"
        if not text.strip():
            raise ValueError(f"Parameters JSON: got the empty string {source!r}, neither JSON text nor a file name")
        if not text.lstrip().startswith(("{", "[")):
            where = f"file {str(source)!r}"
            text = Path(source).read_text(encoding="utf-8-sig")
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ValueError(f"Parameters {where}: not valid JSON ({exc})") from None
        if isinstance(data, dict) and "stickskid_ctrl.Parameters" in data:
            derived = data.get("derived", [])
            data = data["stickskid_ctrl.Parameters"]
            if isinstance(data, dict) and isinstance(derived, list):
                data = {k: v for k, v in data.items() if k not in DERIVED or k not in derived}
        if not isinstance(data, dict):
            raise ValueError(f"Parameters {where}: must hold a JSON object of field values, got "
                             f"{type(data).__name__}")
        try:
            return cls.from_dict(data)
        except (TypeError, ValueError) as exc:
            raise type(exc)(f"Parameters {where}: {exc}") from None

    def describe(self) -> str:
        """A table of every field with its value, unit, rule and source."""
        lines = []
        for f in fields(self):
            lines.append(f"{f.name:>7} = {getattr(self, f.name):<12.6g} {f.metadata['unit']:<7} "
                         f"[{f.metadata['rule']}] {f.metadata['doc']}")
        return "\n".join(lines)


def _fastest_rate(a, b):
    """Largest |s| (rad/s) of the roots of a s^2 + b s + 1 (0 when a = b = 0: no dynamics)."""
    if a == 0:
        return 1.0 / b if b > 0 else 0.0
    disc = b * b - 4 * a
    if disc <= 0:
        return 1.0 / math.sqrt(a)  # complex pair: |s| = 1/sqrt(a)
    return (b + math.sqrt(disc)) / (2 * a)
