"""Quantities with units at the edge of ccl_opt: study files in, SI floats out (pint).

A study file writes a physical quantity as an engineer would, with its unit:
``"11.95 kg"``, ``"100 mm"``, ``"90 deg"``, ``"2.7 N*mm/deg"``. :func:`parse` converts it
with pint to the SI float the rest of ccl_opt works in (m, kg, s, N, rad), checking that
the unit has the right dimension. Angles are dimensionless in SI, so pint alone would
take ``90`` or ``"1 m/m"`` for an angle: here an angle (and a per-angle quantity such as
a torsion-spring rate) must be written with an angle unit.

The rule for plain numbers: a dimensional field never guesses its unit. Either the
value carries the unit (``mass: 11.95 kg``) or the key does (``max_async_deg: 2.5``,
``pretension_N: 40``, the convention of the paper_* studies); dimensionless fields
(fractions, ratios, scale factors, counts) take plain numbers. A fraction may also be
written in percent (``"3 %"``).

:data:`KINDS` lists every quantity kind with its SI unit, the unit it is written back
in (study.resolved.yaml) and an example. :func:`quantity` makes the pydantic field type
of a kind, with its sign constraint checked in the units the user wrote.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Annotated, Any, Union

from pydantic import BeforeValidator, PlainSerializer, WithJsonSchema

DEG = math.pi / 180.0


@dataclass(frozen=True)
class Kind:
    """A kind of physical quantity.

    Attributes:
        name: what it is, for messages ("mass").
        si: the SI unit ccl_opt works in (pint spelling).
        display: the unit study.resolved.yaml writes it in.
        example: an example value with its unit, for messages and the docs.
        angle_power: the power of the angle unit in ``si`` (1 for an angle, -1 for a
            per-angle quantity, 0 otherwise); pint treats angles as dimensionless, so
            this is checked separately.
        suffix: the CSV column suffix of a value of this kind (``theta1_deg``, ``tau_ccl1_Nm``).
        suffix_scale: SI value times this is the value in the column's unit.
    """

    name: str
    si: str
    display: str
    example: str
    angle_power: int = 0
    suffix: str = ""
    suffix_scale: float = 1.0


#: Every quantity kind a study file uses. The key is the kind's id.
KINDS: dict[str, Kind] = {
    "mass": Kind("mass", "kg", "kg", "11.95 kg", suffix="kg"),
    "length": Kind("length", "m", "m", "1260 mm", suffix="m"),
    "inertia": Kind("moment of inertia", "kg*m**2", "kg*m^2", "1.45 kg*m^2", suffix="kgm2"),
    "angle": Kind("angle", "rad", "deg", "90 deg", angle_power=1, suffix="deg", suffix_scale=1 / DEG),
    "torsion_stiffness": Kind("torsion-spring rate", "N*m/rad", "N*m/rad", "2.7 N*mm/deg", angle_power=-1,
                              suffix="Nm_per_rad"),
    "torque": Kind("torque", "N*m", "N*m", "0.081 N*m", suffix="Nm"),
    "force": Kind("force", "N", "N", "40 N", suffix="N"),
    "stiffness": Kind("cable stiffness", "N/m", "N/m", "3.4e4 N/m", suffix="N_per_m"),
    "cable_damping": Kind("cable damping", "N*s/m", "N*s/m", "5 N*s/m", suffix="Ns_per_m"),
    "hinge_damping": Kind("hinge damping", "N*m*s/rad", "N*m*s/rad", "0.01 N*m*s/rad", angle_power=-1,
                          suffix="Nms_per_rad"),
    "time": Kind("time", "s", "s", "2 ms", suffix="s"),
    "angular_velocity": Kind("angular velocity", "rad/s", "rad/s", "1e-3 rad/s", angle_power=1, suffix="rad_s"),
}


@lru_cache(maxsize=1)
def registry():
    """The pint UnitRegistry (built once; about 0.3 s)."""
    import pint

    return pint.UnitRegistry()


def _angle_power(q) -> int | None:
    """Power of radian in the base units of ``q``, or None when an angle-free
    dimensionless factor (such as m/m) is all there is."""
    units = q.to_base_units().units
    items = dict(units._units) if hasattr(units, "_units") else {}
    return int(items.get("radian", 0))


def _to_quantity(value: str):
    """pint Quantity of a string, or raise ValueError."""
    ureg = registry()
    try:
        q = ureg.Quantity(value.strip())
    except Exception:  # pint raises many kinds (undefined unit, syntax, ...)
        raise ValueError("not a number with a unit") from None
    if not isinstance(q, ureg.Quantity):
        raise ValueError("not a number with a unit")
    return q


def parse(value: Any, kind: str, sign: str = "any") -> float:
    """``value`` (a string with a unit) as an SI float of the given kind.

    Args:
        value: e.g. ``"2.7 N*mm/deg"``. A plain number is refused: the unit is not guessed.
        kind: a key of :data:`KINDS`.
        sign: ``"positive"`` (> 0), ``"nonnegative"`` (>= 0), ``"nonzero"`` or ``"any"``.

    Raises:
        ValueError: with a message that says what was expected, e.g. "a mass with its
            unit, e.g. '11.95 kg'".
    """
    k = KINDS[kind]
    want = f"{_a(k.name)} with its unit, e.g. '{k.example}'"
    if isinstance(value, bool) or value is None:
        raise ValueError(f"{want}, not {value!r}")
    if isinstance(value, (int, float)):
        raise ValueError(f"{want}: a plain number does not say its unit")
    if not isinstance(value, str):
        raise ValueError(f"{want}, not a {type(value).__name__}")
    try:
        q = _to_quantity(value)
    except ValueError:
        raise ValueError(f"{want}; '{value}' is not a number with a unit") from None
    ureg = registry()
    target = ureg.Quantity(1.0, k.si)
    if q.dimensionality != target.dimensionality:
        raise ValueError(f"{want}; '{value}' has the dimension {q.dimensionality}, {_a(k.name)} has {target.dimensionality}")
    if k.angle_power and _angle_power(q) != k.angle_power:
        raise ValueError(f"{want}; '{value}' has no angle unit (deg or rad) where {_a(k.name)} needs one")
    if not k.angle_power and _angle_power(q) != 0:
        raise ValueError(f"{want}; '{value}' has an angle unit {_a(k.name)} does not have")
    try:
        v = float(q.to(k.si).magnitude)
    except Exception:
        raise ValueError(f"{want}; '{value}' cannot be converted to {k.si}") from None
    if not math.isfinite(v):
        raise ValueError(f"a finite {k.name}, e.g. '{k.example}'")
    _check_sign(v, sign, k.name)
    return v


def _a(noun: str) -> str:
    return ("an " if noun[:1] in "aeiou" else "a ") + noun


def _check_sign(v: float, sign: str, what: str) -> None:
    if sign == "positive" and not v > 0:
        raise ValueError(f"a positive {what} (> 0)")
    if sign == "nonnegative" and not v >= 0:
        raise ValueError(f"a {what} >= 0")
    if sign == "nonzero" and v == 0:
        raise ValueError(f"a non-zero {what}")


def fmt(v: float, kind: str) -> str:
    """An SI value written back with its display unit, e.g. ``"90 deg"``: shortest text
    that converts back to the same float where the display unit is the SI one."""
    k = KINDS[kind]
    if k.display == k.si.replace("**", "^"):
        return f"{v!r} {k.display}"
    d = float(registry().Quantity(v, k.si).to(k.display.replace("^", "**")).magnitude)
    return f"{float(f'{d:.15g}')!r} {k.display}"


@dataclass(frozen=True)
class QuantityInfo:
    """Marker in a quantity field's type (for the schema documentation)."""

    kind: str
    sign: str = "any"


@dataclass(frozen=True)
class FractionInfo:
    """Marker in a fraction field's type (for the schema documentation)."""

    upper: float = 1.0


def quantity(kind: str, sign: str = "any"):
    """Pydantic type of a quantity field: accepts a string with a unit, holds the SI
    float, writes back ``"<value> <unit>"`` in JSON mode (study.resolved.yaml)."""
    k = KINDS[kind]
    return Annotated[
        float,
        QuantityInfo(kind, sign),
        BeforeValidator(lambda v: parse(v, kind, sign)),
        PlainSerializer(lambda v: fmt(v, kind), return_type=str, when_used="json"),
        WithJsonSchema({"type": "string", "description": f"{k.name} with its unit (SI: {k.si}), e.g. '{k.example}'"
                        + (f"; {sign}" if sign != "any" else "")}),
    ]


def quantity_per_hinge(kind: str, sign: str = "any"):
    """Like :func:`quantity`, or a list of such values, one per hinge (hinge 1 first;
    the list's length is checked where the array is built)."""
    k = KINDS[kind]

    def before(v):
        if isinstance(v, (list, tuple)):
            if not v:
                raise ValueError(f"an empty list; expected one {k.name} or one per hinge")
            out = []
            for i, x in enumerate(v):
                try:
                    out.append(parse(x, kind, sign))
                except ValueError as exc:
                    raise ValueError(f"item {i + 1} ({x!r}): {exc}") from None
            return out
        return parse(v, kind, sign)

    def ser(v):
        return [fmt(x, kind) for x in v] if isinstance(v, list) else fmt(v, kind)

    one = {"type": "string", "description": f"{k.name} with its unit (SI: {k.si}), e.g. '{k.example}'"
           + (f"; {sign}" if sign != "any" else "")}
    return Annotated[
        Union[float, list[float]],
        QuantityInfo(kind, sign),
        BeforeValidator(before),
        PlainSerializer(ser, when_used="json"),
        WithJsonSchema({"anyOf": [one, {"type": "array", "items": one, "description": "one value per hinge"}]}),
    ]


def fraction_value(v: Any, upper: float = 1.0) -> float:
    """A dimensionless fraction: a plain number (0.03) or percent ("3 %"), 0 <= x <= upper."""
    if isinstance(v, bool) or v is None:
        raise ValueError(f"a fraction such as 0.03 or '3 %', not {v!r}")
    if isinstance(v, str):
        try:
            q = _to_quantity(v)
        except ValueError:
            raise ValueError(f"a fraction such as 0.03 or '3 %'; '{v}' is not one") from None
        if not q.dimensionless or _angle_power(q) != 0:
            raise ValueError(f"a dimensionless fraction such as 0.03 or '3 %'; '{v}' has the unit {q.units}")
        x = float(q.to("dimensionless").magnitude)
    elif isinstance(v, (int, float)):
        x = float(v)
    else:
        raise ValueError(f"a fraction such as 0.03 or '3 %', not a {type(v).__name__}")
    if not math.isfinite(x):
        raise ValueError("a finite fraction")
    if not 0.0 <= x <= upper:
        raise ValueError(f"a fraction between 0 and {upper:g} (write 3 % or 0.03 for three per cent)")
    return x


def fraction(upper: float = 1.0):
    """Pydantic type of a fraction field (plain number or percent), 0 <= x <= upper."""
    return Annotated[
        float,
        FractionInfo(upper),
        BeforeValidator(lambda v: fraction_value(v, upper)),
        WithJsonSchema({"anyOf": [{"type": "number", "minimum": 0, "maximum": upper},
                                  {"type": "string", "description": "percent, e.g. '3 %'"}],
                        "description": f"dimensionless fraction 0..{upper:g}; a plain number or percent ('3 %')"}),
    ]


def kind_of(value: Any) -> str | None:
    """The KINDS key whose dimension a string quantity has (None for anything else)."""
    if not isinstance(value, str):
        return None
    try:
        q = _to_quantity(value)
    except ValueError:
        return None
    ureg = registry()
    for key, k in KINDS.items():
        if q.dimensionality == ureg.Quantity(1.0, k.si).dimensionality and _angle_power(q) == k.angle_power:
            return key
    return None
