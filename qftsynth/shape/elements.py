"""Controller elements of hand loop shaping and their product as a rational function.

The element list is the classical QFT toolbox's: a gain, integrators and differentiators, real
poles and zeros, complex pairs by (ζ, ω_n), lead/lag networks by (maximum phase, ω) and notches.
Each element is a small JSON object (``{"type": "real_zero", "w": 42}``); every value is checked
here, so a malformed element from the page becomes an :class:`~qftsynth.errors.InputError`
naming the element and the field, never an exception deep in numpy.

Poles and zeros are written in the normalised (Bode) form ``s/ω + 1``, so the gain element is
the low-frequency gain of the rest of the list, as in the toolbox's loop-shaping window.
Frequencies (``w``, ``wn``) are positive and damping ratios ``ζ ≥ 0``: a right-half-plane
pole or zero is the explicit ``"rhp": true`` of a real or complex element (``−s/ω + 1``,
``s²/ω_n² − 2ζs/ω_n + 1``), never a negative ω.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from .._validate import finite_number
from ..design import RationalFunction
from ..errors import InputError

__all__ = ["ELEMENT_FIELDS", "elements_rational", "elements_from_rational", "check_elements"]

#: fields of each element type, with the range every value must lie in (inclusive)
ELEMENT_FIELDS: dict[str, dict[str, tuple[float, float]]] = {
    "gain": {"k": (-1e12, 1e12)},
    "integrator": {},
    "differentiator": {},
    "real_zero": {"w": (0.0, 1e9)},  # > 0: refused at 0 and below, see check_elements
    "real_pole": {"w": (0.0, 1e9)},
    "complex_zero": {"zeta": (0.0, 1.0), "wn": (1e-9, 1e9)},
    "complex_pole": {"zeta": (0.0, 1.0), "wn": (1e-9, 1e9)},
    "lead_lag": {"phase": (-89.0, 89.0), "w": (1e-9, 1e9)},
    "notch": {"w": (1e-9, 1e9), "zeta_z": (0.0, 10.0), "zeta_p": (1e-6, 10.0)},
}
#: the element types that may sit in the right half-plane: only by an explicit
#: ``"rhp": true`` (the page's "right-half-plane" tick box), never by the sign of a frequency
RHP_TYPES = ("real_zero", "real_pole", "complex_zero", "complex_pole")
#: the fields that are frequencies: a value ≤ 0 is refused with this reason
FREQUENCY_FIELDS = ("w", "wn")
MAX_ELEMENTS = 40


def check_elements(elements: object) -> list[dict[str, float | str]]:
    """Validate an element list from the page.

    Raises
    ------
    InputError
        Key ``elements[i].field``: unknown type, missing or extra field, non-finite or
        out-of-range value, a pole or zero at ω = 0 (that is an integrator).
    """
    if not isinstance(elements, list):
        raise InputError("must be a list of elements", key="elements")
    if len(elements) > MAX_ELEMENTS:
        raise InputError(f"at most {MAX_ELEMENTS} elements", key="elements")
    out: list[dict[str, float | str]] = []
    for i, e in enumerate(elements):
        key = f"elements[{i}]"
        if not isinstance(e, Mapping):
            raise InputError("must be an object with a type", key=key)
        kind = e.get("type")
        if kind not in ELEMENT_FIELDS:
            raise InputError(
                f"unknown element type {kind!r} (expected one of {', '.join(ELEMENT_FIELDS)})",
                key=f"{key}.type",
            )
        fields = ELEMENT_FIELDS[kind]
        for name in e:
            if name == "rhp" and kind in RHP_TYPES:
                continue
            if name != "type" and name not in fields:
                raise InputError(
                    f"unknown field for {kind} (expected {', '.join(fields) or 'none'})",
                    key=f"{key}.{name}",
                )
        clean: dict[str, float | str] = {"type": kind}
        for name, (lo, hi) in fields.items():
            v = finite_number(e.get(name))
            if v is None:
                raise InputError("must be a finite number", key=f"{key}.{name}")
            if name in FREQUENCY_FIELDS and v == 0 and kind in ("real_zero", "real_pole"):
                raise InputError(
                    "a pole or zero at 0 is an integrator or differentiator", key=f"{key}.{name}"
                )
            if name in FREQUENCY_FIELDS and v <= 0:
                raise InputError(
                    f"{v:g}: a frequency must be > 0 (a right-half-plane root "
                    'is "rhp": true, not a negative ω)',
                    key=f"{key}.{name}",
                )
            if name.startswith("zeta") and v < 0:
                raise InputError(
                    f'{v:g}: a damping ratio must be ≥ 0 (a right-half-plane pair is "rhp": true)',
                    key=f"{key}.{name}",
                )
            if not lo <= v <= hi:
                raise InputError(f"{v:g} outside [{lo:g}, {hi:g}]", key=f"{key}.{name}")
            clean[name] = float(v)
        if kind in RHP_TYPES:
            rhp = e.get("rhp", False)
            if not isinstance(rhp, bool):
                raise InputError("must be true or false", key=f"{key}.rhp")
            if rhp:
                clean["rhp"] = True
        if kind == "gain" and clean["k"] == 0:
            raise InputError("a zero gain opens the loop", key=f"{key}.k")
        out.append(clean)
    return out


def _factor(e: Mapping[str, float | str]) -> tuple[np.ndarray, np.ndarray]:
    """(num, den) of one validated element, descending powers of s."""
    kind = e["type"]
    one = np.array([1.0])
    sign = -1.0 if e.get("rhp") else 1.0
    if kind == "gain":
        return np.array([float(e["k"])]), one
    if kind == "integrator":
        return one, np.array([1.0, 0.0])
    if kind == "differentiator":
        return np.array([1.0, 0.0]), one
    if kind in ("real_zero", "real_pole"):
        f = np.array([sign / float(e["w"]), 1.0])
        return (f, one) if kind == "real_zero" else (one, f)
    if kind in ("complex_zero", "complex_pole"):
        wn, z = float(e["wn"]), float(e["zeta"])
        f = np.array([1.0 / wn**2, sign * 2.0 * z / wn, 1.0])
        return (f, one) if kind == "complex_zero" else (one, f)
    if kind == "lead_lag":
        # maximum phase φ at ω: zero at ω/√α and pole at ω·√α, α = (1 + sin φ)/(1 − sin φ)
        s = math.sin(math.radians(float(e["phase"])))
        alpha = (1.0 + s) / (1.0 - s)
        z, p = float(e["w"]) / math.sqrt(alpha), float(e["w"]) * math.sqrt(alpha)
        return np.array([1.0 / z, 1.0]), np.array([1.0 / p, 1.0])
    if kind == "notch":
        w = float(e["w"])
        return (
            np.array([1.0 / w**2, 2.0 * float(e["zeta_z"]) / w, 1.0]),
            np.array([1.0 / w**2, 2.0 * float(e["zeta_p"]) / w, 1.0]),
        )
    raise InputError(f"unknown element type {kind!r}", key="type")  # pragma: no cover


def elements_rational(elements: Sequence[Mapping[str, float | str]]) -> RationalFunction:
    """The product of the (validated) elements as a continuous rational function."""
    num, den = np.array([1.0]), np.array([1.0])
    for e in elements:
        n, d = _factor(e)
        num, den = np.polymul(num, n), np.polymul(den, d)
    return RationalFunction.from_arrays(num, den)


def elements_from_rational(rf: RationalFunction) -> list[dict[str, float | str]]:
    """An element list with the same transfer function: the gain, then the factors of the
    numerator and denominator roots (integrators, real poles/zeros, complex pairs).

    Used to open a hand or synthesised design in the element editor.  Root pairs of a
    polynomial are rounded to machine accuracy, so the product agrees with ``rf`` to about
    1e-9 relative.
    """
    out: list[dict[str, float | str]] = []
    gain = 1.0
    for poly, zero in ((np.asarray(rf.num), True), (np.asarray(rf.den), False)):
        roots = np.roots(poly) if poly.size > 1 else np.zeros(0)
        lead = float(poly[0])
        # the polynomial is lead·Π(s − r); in Bode form Π(s/|r|·… + 1) times a constant
        const = lead
        scale = max(1.0, float(np.max(np.abs(roots)))) if roots.size else 1.0
        used = np.zeros(roots.size, bool)
        for i, r in enumerate(roots):
            if used[i]:
                continue
            used[i] = True
            if abs(r) <= 1e-12 * scale:
                out.append({"type": "differentiator" if zero else "integrator"})
                continue
            if abs(r.imag) <= 1e-9 * abs(r):
                w = -float(r.real)
                item: dict[str, float | str] = {
                    "type": "real_zero" if zero else "real_pole",
                    "w": abs(w),
                }
                if w < 0:
                    item["rhp"] = True  # a root at +|w|: the factor −s/|w| + 1
                out.append(item)
                const *= w
                continue
            j = next(
                k
                for k in range(i + 1, roots.size)
                if not used[k] and abs(roots[k] - np.conj(r)) <= 1e-6 * abs(r)
            )
            used[j] = True
            wn = float(abs(r))
            zeta = float(-r.real / wn)
            pair: dict[str, float | str] = {
                "type": "complex_zero" if zero else "complex_pole",
                "zeta": abs(zeta),
                "wn": wn,
            }
            if zeta < 0:
                pair["rhp"] = True
            out.append(pair)
            const *= wn * wn
        gain = gain * const if zero else gain / const
    return [{"type": "gain", "k": float(gain)}, *out]
