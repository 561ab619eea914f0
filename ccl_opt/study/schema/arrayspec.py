"""The ``array`` block of a study file: the array with units, turned into an
:class:`ccl_opt.array.Array` (SI).

Three ways to write it (the keys present decide which):

* **paper** — ``paper: {n: 4}``: :func:`ccl_opt.array.paper_array` (the paper's Tables
  1-2: yoke, n-1 equal panels, springs, pulleys of 100/50 mm diameter), optionally with
  ``overrides`` of single bodies, a ``cable`` block and a ``pulley_scale``.
* **repeat** — ``n``, a ``yoke``, one ``panel`` type repeated n-1 times, ``overrides``
  for the exceptions (a longer outer panel), a root and a panel ``hinge`` type, a root
  and a panel ``pulley``, one ``cable`` for every CCL.
* **list** — ``bodies``, ``hinges`` and ``ccls`` lists, one entry per body, hinge and
  CCL, numbered as in the paper (body 1 the yoke; hinge i joins body i-1 to body i; CCL
  i runs along body i between hinge i and hinge i+1); a ``cable`` block gives the CCLs'
  defaults.

Cable stiffness may be a value (``"3.4e4 N/m"``) or ``{eq50: 2.5 deg}``: one stiffness for
every CCL from Eq. 50 sized on CCL-1, k = |tau_11,max| / (2 R_a R_b dtheta), with the
ideal maximum (exact, or the paper's cubic). Pretension may be a value (``"40 N"``) or
``ideal``: each CCL's T0_i = its ideal max |dF_i| = |tau_ii,max| / (2 R_a,i) (the paper's
lower bound). Both are resolved on the array as written (after ``pulley_scale``), by the
ideal analysis (Eqs. 30-49), when the study runs: :meth:`ArraySpec.build`.

Every field with a physical dimension takes a string with its unit (see
:mod:`ccl_opt.study.schema.units`); ``pulley_scale`` and ``n`` are plain numbers.
"""

from __future__ import annotations

import math
from dataclasses import fields, replace
from typing import Annotated, Any, Literal, Optional, Union

from pydantic import BeforeValidator, Discriminator, Field, StrictInt, Tag, model_validator

from ccl_opt import array as _arr
from ccl_opt.study.schema.base import Strict, not_bool
from ccl_opt.study.schema.units import fmt, quantity, quantity_per_hinge

#: Largest number of bodies a study may ask for. The model's CasADi expressions grow as
#: n^2 and its compile time faster; 50 bodies is far beyond any real wing.
MAX_BODIES = 50

Mass = quantity("mass", "positive")
Length = quantity("length", "positive")
LengthNN = quantity("length", "nonnegative")
Inertia = quantity("inertia", "positive")
Angle = quantity("angle", "nonzero")
AnglePos = quantity("angle", "positive")
SpringRate = quantity("torsion_stiffness", "positive")
Torque = quantity("torque")
TorqueNN = quantity("torque", "nonnegative")
Force = quantity("force", "nonnegative")
Stiffness = quantity("stiffness", "positive")
CableDamping = quantity("cable_damping", "nonnegative")
HingeDamping = quantity("hinge_damping", "nonnegative")


#: A positive plain number (dimensionless), finite.
PositiveFactor = Annotated[float, BeforeValidator(not_bool), Field(gt=0.0, le=100.0, allow_inf_nan=False)]
BodyCount = Annotated[StrictInt, Field(ge=2, le=MAX_BODIES)]


class BodySpec(Strict):
    """A rigid body (Table 1 of the paper for the paper's array)."""

    mass: Mass = Field(description="m_i, mass (e.g. '11.95 kg'); > 0.")
    inertia: Inertia = Field(description="J_c^i, moment of inertia about the mass centre (e.g. '1.45 kg*m^2'); > 0.")
    length: Length = Field(description="l_i, hinge i to hinge i+1 along the body (e.g. '1260 mm'); > 0.")
    com: LengthNN = Field(description="e_i, mass centre from hinge i along the body (e.g. '630 mm'); 0 <= com <= length.")

    @model_validator(mode="after")
    def _com_inside(self):
        if not self.com <= self.length:
            raise ValueError(f"com = {fmt(self.com, 'length')}: expected 0 <= com <= length = "
                             f"{fmt(self.length, 'length')} (the mass centre lies on the body)")
        return self

    def body(self) -> _arr.Body:
        return _arr.Body(self.mass, self.inertia, self.length, self.com)


class BodyOverride(Strict):
    """Fields of one body that differ from the repeated panel (or the paper's body)."""

    body: Annotated[StrictInt, Field(ge=1, le=MAX_BODIES)] = Field(
        description="Body number, as in the paper: 1 the yoke, 2..n the panels (n the outer panel).")
    mass: Optional[Mass] = Field(None, description="Mass of this body.")
    inertia: Optional[Inertia] = Field(None, description="Moment of inertia about its mass centre.")
    length: Optional[Length] = Field(None, description="Hinge-to-hinge length.")
    com: Optional[LengthNN] = Field(None, description="Mass centre from its inner hinge.")

    def apply(self, b: _arr.Body) -> _arr.Body:
        ch = {k: v for k, v in (("mass_kg", self.mass), ("inertia_kgm2", self.inertia),
                                ("length_m", self.length), ("com_m", self.com)) if v is not None}
        return replace(b, **ch)


class HingeSpec(Strict):
    """A hinge with its torsion spring, written as a spring data sheet gives it."""

    spring: SpringRate = Field(description="k_s, spring rate (e.g. '2.7 N*mm/deg'); > 0.")
    residual_torque: Torque = Field(description="Spring torque left at full deployment (theta = 0), signed in the sense "
                                    "of increasing theta_i (e.g. '-0.081 N*m' for a hinge stowed at +90 deg).")
    stowed: Angle = Field(description="theta_i(0), the hinge angle at release (e.g. '90 deg', '-180 deg'); non-zero.")
    damping: HingeDamping = Field(0.0, validate_default=False,
                                  description="Viscous hinge damping (e.g. '0.01 N*m*s/rad'); default 0.")


class HingeType(Strict):
    """A hinge type of the repeat form; the spring always drives toward deployment."""

    spring: SpringRate = Field(description="k_s, spring rate (e.g. '2.7 N*mm/deg'); > 0.")
    residual_torque: TorqueNN = Field(description="Magnitude of the spring torque left at full deployment, toward "
                                      "deployment (e.g. '0.081 N*m'); >= 0. Its sign is set opposite to the stowed angle.")
    stowed: Optional[AnglePos] = Field(None, description="Magnitude of the stowed angle. Default: 90 deg for the root "
                                       "hinge, 180 deg for the panel hinges. Signs: the root hinge +, then -, +, - ... "
                                       "(accordion fold).")
    damping: HingeDamping = Field(0.0, validate_default=False, description="Viscous hinge damping; default 0.")


class PulleySpec(Strict):
    """A pulley, given by its diameter or by its radius (exactly one)."""

    diameter: Optional[Length] = Field(None, description="Pulley diameter (e.g. '100 mm').")
    radius: Optional[Length] = Field(None, description="Pulley radius (e.g. '50 mm').")

    @model_validator(mode="after")
    def _one(self):
        if (self.diameter is None) == (self.radius is None):
            raise ValueError("exactly one of 'diameter' or 'radius' (a pulley is given by one of them)")
        return self

    @property
    def radius_m(self) -> float:
        return self.radius if self.radius is not None else 0.5 * self.diameter


class Eq50Spec(Strict):
    """One cable stiffness for every CCL from Eq. 50 sized on CCL-1 (the paper's method)."""

    eq50: AnglePos = Field(description="The design asynchronous angle dtheta of Eq. 50 (e.g. '2.5 deg'); > 0.")
    method: Literal["exact", "cubic"] = Field("exact", description="Ideal maximum of tau_11: 'exact' (Newton) "
                                              "or 'cubic' (the paper's Eqs. 46-49).")


def _stiffness_tag(v: Any) -> str:
    return "<eq50>" if isinstance(v, (dict, Eq50Spec)) else "<value>"


def _with_hint(kind: str, sign: str, hint: str):
    """A quantity type whose error message also names the alternative spelling."""
    from pydantic import BeforeValidator, PlainSerializer, WithJsonSchema

    from ccl_opt.study.schema.units import KINDS, QuantityInfo, parse

    def check(v):
        try:
            return parse(v, kind, sign)
        except ValueError as exc:
            raise ValueError(f"{exc}; or {hint}") from None

    k = KINDS[kind]
    return Annotated[float, QuantityInfo(kind, sign), BeforeValidator(check), PlainSerializer(lambda v: fmt(v, kind), return_type=str, when_used="json"),
                     WithJsonSchema({"type": "string", "description": f"{k.name} with its unit (SI: {k.si}), e.g. "
                                     f"'{k.example}', or {hint}"})]


StiffnessOrEq50 = Annotated[
    Union[Annotated[_with_hint("stiffness", "positive", "{eq50: <angle>}"), Tag("<value>")],
          Annotated[Eq50Spec, Tag("<eq50>")]],
    Discriminator(_stiffness_tag),
]


def _pretension_tag(v: Any) -> str:
    return "<ideal>" if isinstance(v, str) and v.strip().lower() == "ideal" else "<value>"


PretensionOrIdeal = Annotated[
    Union[Annotated[_with_hint("force", "nonnegative", "'ideal'"), Tag("<value>")],
          Annotated[Literal["ideal"], Tag("<ideal>")]],
    Discriminator(_pretension_tag),
]


class CableSpec(Strict):
    """The cable of every CCL (one cable type, as in the paper)."""

    stiffness: StiffnessOrEq50 = Field(description="k of each strand: a value (e.g. '3.4e4 N/m') or {eq50: 2.5 deg} "
                                       "(Eq. 50 sized on CCL-1, one k for all CCLs).")
    pretension: PretensionOrIdeal = Field(description="T0 of each strand: a value (e.g. '40 N') or 'ideal' (each CCL's "
                                          "ideal max |dF_i|, the paper's lower bound).")
    damping: CableDamping = Field(0.0, validate_default=False, description="Viscous cable damping (e.g. '5 N*s/m'); default 0.")


class CCLSpec(Strict):
    """One closed cable loop of the list form: its pulley pair, and cable values that
    differ from the array's ``cable`` block."""

    pulley_a: PulleySpec = Field(description="Pulley at hinge i.")
    pulley_b: PulleySpec = Field(description="Pulley at hinge i+1.")
    stiffness: Optional[Stiffness] = Field(None, description="k of this CCL (default: the array's cable.stiffness).")
    pretension: Optional[Force] = Field(None, description="T0 of this CCL (default: the array's cable.pretension).")
    damping: Optional[CableDamping] = Field(None, description="Cable damping of this CCL (default: cable.damping).")


class RHDASpec(Strict):
    """Root hinge drive assembly at hinge 1 (Eq. 27): tau_A = torque - damping * dtheta_1."""

    torque: Torque = Field(0.0, validate_default=False, description="Constant torque (e.g. '0.2 N*m'); default 0.")
    damping: HingeDamping = Field(0.0, validate_default=False, description="Viscous damping; default 0.")


TorsionNN = quantity("torsion_stiffness", "nonnegative")
TorsionNNPerHinge = quantity_per_hinge("torsion_stiffness", "nonnegative")
TorqueNNPerHinge = quantity_per_hinge("torque", "nonnegative")
HingeDampingPerHinge = quantity_per_hinge("hinge_damping", "nonnegative")
LengthNN2 = quantity("length", "nonnegative")
AngVel = quantity("angular_velocity", "positive")
Fraction01 = Annotated[float, BeforeValidator(not_bool), Field(ge=0.0, le=1.0, allow_inf_nan=False)]


class FrictionSpec(Strict):
    """Friction of every hinge and every CCL pulley, smoothed Coulomb laws
    tau = -F w / sqrt(w^2 + width^2). Pulley bearing friction mu * r_bearing * (T+ + T-)
    at each pulley, so it grows with the pretension."""

    bearing_friction: Fraction01 = Field(0.0, description="mu of every pulley bearing, plain number 0..1; default 0.")
    bearing_radius: LengthNN2 = Field(0.0, validate_default=False, description=(
        "Bearing (shaft) radius of every pulley (e.g. '5 mm'), 0..the pulley radius; default 0."))
    hinge_torque: TorqueNNPerHinge = Field(0.0, validate_default=False, description=(
        "Constant Coulomb friction torque of every hinge (e.g. '0.005 N*m'), or a list with one value per hinge "
        "(hinge 1 first); default 0."))
    width: AngVel = Field(1e-3, validate_default=False, description=(
        "Width of the smoothed Coulomb laws (e.g. '1e-3 rad/s'), 1e-6..1 rad/s; default 1e-3 rad/s."))


class LatchSpec(Strict):
    """The latch of every hinge at theta_i = 0: a stiff, damped rotational stop, or
    a perfect lock (plastic impact, then held)."""

    stiffness: TorsionNNPerHinge = Field(0.0, validate_default=False, description=(
        "Stop stiffness (e.g. '500 N*m/rad'), or a list with one value per hinge (hinge 1 first); 0 (default): "
        "no stop modelled, the latch is only located."))
    damping: HingeDampingPerHinge = Field(0.0, validate_default=False, description=(
        "Stop damping (e.g. '20 N*m*s/rad'), needs a stiffness; a value or one per hinge; default 0."))
    lock: bool = Field(False, description=(
        "true: every hinge latches as a perfect lock (a plastic impact at theta_i = 0, then held; reports the "
        "latch impulse in N*m*s); excludes stiffness and damping. Default false."))

    @model_validator(mode="after")
    def _lock_excludes_stop(self):
        if self.lock:
            for name in ("stiffness", "damping"):
                v = getattr(self, name)
                if any(x != 0 for x in (v if isinstance(v, list) else [v])):
                    raise ValueError(f"latch.{name} = {v!r} with latch.lock = true; expected no {name} "
                                     f"(a perfect lock has no stop stiffness or damping) or lock: false")
        return self


def _per_hinge(arr: _arr.Array, where: str, v):
    if isinstance(v, list) and len(v) != arr.n:
        raise ValueError(f"{where}: {len(v)} values for {arr.n} hinges; expected one value for every hinge "
                         f"or a list of {arr.n}")
    return v


def with_friction(arr: _arr.Array, spec: FrictionSpec, given_only: bool = False) -> _arr.Array:
    """``arr`` with the friction of ``spec`` at every hinge and pulley bearing; with
    ``given_only`` only the fields the spec was given (the others keep ``arr``'s)."""
    given = spec.model_fields_set if given_only else set(type(spec).model_fields)
    if "hinge_torque" in given:
        arr = arr.with_hinges(friction_torque_Nm=_per_hinge(arr, "friction.hinge_torque", spec.hinge_torque))
    ccl = {}
    if "bearing_friction" in given:
        ccl["bearing_friction"] = spec.bearing_friction
    if "bearing_radius" in given:
        ccl.update(bearing_radius_a_m=spec.bearing_radius, bearing_radius_b_m=spec.bearing_radius)
    if ccl:
        arr = arr.with_ccls(**ccl)
    if "width" in given:
        arr = replace(arr, friction_width_rad_s=spec.width)
    return arr


def with_latch(arr: _arr.Array, spec: LatchSpec) -> _arr.Array:
    """``arr`` with the latch model of ``spec`` at every hinge (a stop, or a perfect lock),
    in place of the one it had."""
    return arr.with_hinges(latch_stiffness_Nm_per_rad=_per_hinge(arr, "latch.stiffness", spec.stiffness),
                           latch_damping_Nms_per_rad=_per_hinge(arr, "latch.damping", spec.damping),
                           latch_lock=spec.lock)


class PaperRef(Strict):
    """Which of the paper's arrays: n bodies (the yoke and n-1 equal panels)."""

    n: BodyCount = Field(description=f"Bodies n, yoke included (2..{MAX_BODIES}).")


class _ArrayCommon(Strict):
    pulley_scale: PositiveFactor = Field(1.0, description="Multiplies every pulley radius (the ratios stay as the stowed "
                                         "angles need); plain number > 0, default 1.")
    rhda: Optional[RHDASpec] = Field(None, description="Root hinge drive assembly; default none.")
    friction: Optional[FrictionSpec] = Field(None, description="Hinge and pulley-bearing friction; default none.")
    latch: Optional[LatchSpec] = Field(None, description="Latch stop of every hinge; default none.")

    # -- building the Array ----------------------------------------------------------------
    def _geometry(self) -> tuple[list[_arr.Body], list[_arr.Hinge], list[tuple[float, float]], list[dict]]:
        raise NotImplementedError

    def _cable(self) -> Optional[CableSpec]:
        return getattr(self, "cable", None)

    def _array(self, k: list[float], T0: list[float]) -> _arr.Array:
        bodies, hinges, pulleys, per = self._geometry()
        ccls = []
        cab = self._cable()
        for i, (ra, rb) in enumerate(pulleys):
            c = per[i] if i < len(per) else {}
            damp = c.get("damping")
            if damp is None:
                damp = cab.damping if cab is not None else 0.0
            ccls.append(_arr.CCL(ra * self.pulley_scale, rb * self.pulley_scale, k[i], T0[i], damp))
        rh = _arr.RHDA(self.rhda.torque, self.rhda.damping) if self.rhda else _arr.RHDA()
        arr = _arr.Array(tuple(bodies), tuple(hinges), tuple(ccls), rh)
        if self.friction is not None:
            arr = with_friction(arr, self.friction)
        if self.latch is not None:
            arr = with_latch(arr, self.latch)
        return arr

    @property
    def n_bodies(self) -> int:
        return len(self._geometry()[0])

    def _needs_ideal(self) -> bool:
        cab = self._cable()
        return cab is not None and (isinstance(cab.stiffness, Eq50Spec) or cab.pretension == "ideal")

    @model_validator(mode="after")
    def _checked(self):
        if isinstance(self, ListArraySpec):
            self._counts_ok()
        self.check()
        return self

    def check(self) -> None:
        """Build the array with placeholder cables: the geometric checks of
        :class:`ccl_opt.array.Array` (pulley ratios against the stowed angles, ...)."""
        n = self.n_bodies
        arr = self._array([1.0] * (n - 1), [0.0] * (n - 1))
        if self._needs_ideal() and not arr.conservative and (
                any(h.damping_Nms_per_rad for h in arr.hinges) or arr.rhda.damping_Nms_per_rad):
            raise ValueError("cable: expected values for stiffness and pretension on a damped array ('eq50' and "
                             "'ideal' need the ideal analysis, which is conservative: no hinge or RHDA damping)")

    def build(self) -> tuple[_arr.Array, dict]:
        """The Array in SI, and notes on how its cable values were obtained."""
        n = self.n_bodies
        m = n - 1
        per = self._geometry()[3]
        cab = self._cable()
        k = [None] * m
        T0 = [None] * m
        notes: dict = {}
        for i in range(m):
            c = per[i] if i < len(per) else {}
            k[i] = c.get("stiffness")
            T0[i] = c.get("pretension")
        if cab is not None:
            for i in range(m):
                if k[i] is None and not isinstance(cab.stiffness, Eq50Spec):
                    k[i] = cab.stiffness
                if T0[i] is None and cab.pretension != "ideal":
                    T0[i] = cab.pretension
        need_k = [i for i in range(m) if k[i] is None]
        need_T = [i for i in range(m) if T0[i] is None]
        if need_k or need_T:
            from ccl_opt.ideal import eq50_stiffness, max_sync_torque

            geo = self._array([1.0] * m, [0.0] * m)
            method = cab.stiffness.method if isinstance(cab.stiffness, Eq50Spec) else "exact"
            mx = max_sync_torque(geo, method)
            tau = [float(t) for t in mx.tau_max_Nm]
            if need_k:
                c1 = geo.ccls[0]
                kk = eq50_stiffness(tau[0], c1.radius_a_m, c1.radius_b_m, cab.stiffness.eq50 / _arr.DEG)
                for i in need_k:
                    k[i] = kk
                notes["stiffness"] = (f"Eq. 50 on CCL-1 ({method} ideal max tau_11 = {tau[0]:.6g} N*m, R_a = "
                                      f"{c1.radius_a_m:g} m, R_b = {c1.radius_b_m:g} m, dtheta = "
                                      f"{cab.stiffness.eq50 / _arr.DEG:g} deg): k = {kk:.6g} N/m for CCL "
                                      + ", ".join(str(i + 1) for i in need_k))
            if need_T:
                mx_e = mx if method == "exact" else max_sync_torque(geo, "exact")
                for i in need_T:
                    T0[i] = abs(float(mx_e.tau_max_Nm.iloc[i])) / (2 * geo.ccls[i].radius_a_m)
                notes["pretension"] = ("ideal: T0_i = |tau_ii,max| / (2 R_a,i) (exact ideal maximum): "
                                       + ", ".join(f"CCL-{i + 1} {T0[i]:.6g} N" for i in need_T))
        return self._array(k, T0), notes


def _apply_overrides(bodies: list[_arr.Body], overrides: list[BodyOverride]) -> list[_arr.Body]:
    n = len(bodies)
    seen: dict[int, int] = {}
    for j, o in enumerate(overrides):
        if o.body > n:
            raise ValueError(f"overrides[{j}].body = {o.body}: expected a body number 1..n = {n}")
        if o.body in seen:
            raise ValueError(f"overrides[{j}].body = {o.body}: expected each body once (already in "
                             f"overrides[{seen[o.body]}])")
        seen[o.body] = j
        b = o.apply(bodies[o.body - 1])
        if not 0 <= b.com_m <= b.length_m:
            raise ValueError(f"overrides[{j}]: expected 0 <= com <= length for body {o.body}, got com = "
                             f"{b.com_m!r} m, length = {b.length_m!r} m")
        bodies[o.body - 1] = b
    return bodies


class PaperArraySpec(_ArrayCommon):
    """Form 'paper': ``paper: {n: N}`` is ccl_opt.paper_array(N) (Tables 1-2: yoke, equal
    panels, springs 2.7/1.35 N*mm/deg with 0.081 N*m left at deployment, pulleys of 100/50 mm
    diameter), with optional body overrides, cable block and pulley scale."""

    paper: PaperRef = Field(description="The paper's array: {n: N}, N bodies including the yoke.")
    overrides: list[BodyOverride] = Field(default_factory=list, description="Bodies that differ from the paper's.")
    cable: CableSpec = Field(
        default_factory=lambda: CableSpec(stiffness="1e5 N/m", pretension="100 N"),
        description="The cable of every CCL. Default: ccl_opt.paper_array's placeholders, 1e5 N/m and 100 N "
        "(the paper gives none); a study should set it, e.g. {stiffness: {eq50: 2.5 deg}, pretension: ideal}.")

    def _geometry(self):
        base = _arr.paper_array(self.paper.n)
        bodies = _apply_overrides(list(base.bodies), self.overrides)
        return bodies, list(base.hinges), [(c.radius_a_m, c.radius_b_m) for c in base.ccls], []


class RepeatArraySpec(_ArrayCommon):
    """Form 'repeat': a yoke and n-1 panels of one type, with overrides for the exceptions
    (a longer outer panel); one root and one panel hinge type, a root and a panel pulley, one
    cable for every CCL."""

    n: BodyCount = Field(description=f"Bodies n, yoke included (2..{MAX_BODIES}).")
    yoke: BodySpec = Field(description="Body 1.")
    panel: BodySpec = Field(description="Bodies 2..n, unless overridden.")
    overrides: list[BodyOverride] = Field(default_factory=list, description="Bodies that differ from the panel type, "
                                          "e.g. [{body: 4, length: 1600 mm, mass: 15 kg, ...}] for a longer outer panel.")
    root_hinge: HingeType = Field(description="Hinge 1 (spacecraft wall to yoke); stowed default 90 deg.")
    panel_hinge: HingeType = Field(description="Hinges 2..n; stowed default 180 deg, signs alternating -, +, ...")
    root_pulley: PulleySpec = Field(description="CCL-1's pulley at hinge 1.")
    panel_pulley: PulleySpec = Field(description="Every other pulley (CCL-1 at hinge 2, CCL-i at hinges i and i+1).")
    cable: CableSpec = Field(description="The cable of every CCL.")

    def _geometry(self):
        n = self.n
        bodies = [self.yoke.body()] + [self.panel.body()] * (n - 1)
        bodies = _apply_overrides(bodies, self.overrides)
        th1 = self.root_hinge.stowed if self.root_hinge.stowed is not None else 90.0 * _arr.DEG
        thp = self.panel_hinge.stowed if self.panel_hinge.stowed is not None else 180.0 * _arr.DEG
        hinges = []
        for i in range(n):
            ht = self.root_hinge if i == 0 else self.panel_hinge
            th = th1 if i == 0 else (-thp if i % 2 == 1 else thp)
            hinges.append(_arr.Hinge(ht.spring, -math.copysign(ht.residual_torque, th), th, ht.damping))
        rr, rp = self.root_pulley.radius_m, self.panel_pulley.radius_m
        pulleys = [(rr if i == 0 else rp, rp) for i in range(n - 1)]
        return bodies, hinges, pulleys, []


class ListArraySpec(_ArrayCommon):
    """Form 'list': every body, hinge and CCL given one by one (numbered as in the paper:
    body 1 the yoke, hinge i joins body i-1 to body i, CCL i runs along body i)."""

    bodies: list[BodySpec] = Field(min_length=2, max_length=MAX_BODIES,
                                   description=f"Bodies 1..n (1 the yoke), 2 <= n <= {MAX_BODIES}.")
    hinges: list[HingeSpec] = Field(min_length=2, max_length=MAX_BODIES, description="Hinges 1..n (one per body).")
    ccls: list[CCLSpec] = Field(min_length=1, max_length=MAX_BODIES - 1, description="CCLs 1..n-1.")
    cable: Optional[CableSpec] = Field(None, description="Defaults for every CCL's stiffness, pretension and damping; "
                                       "needed unless every CCL gives its own stiffness and pretension.")

    def _counts_ok(self) -> None:
        n = len(self.bodies)
        if len(self.hinges) != n:
            raise ValueError(f"hinges: expected one per body (n = {n}), got {len(self.hinges)}")
        if len(self.ccls) != n - 1:
            raise ValueError(f"ccls: expected n - 1 = {n - 1} CCLs, got {len(self.ccls)}")
        if self.cable is None:
            for i, c in enumerate(self.ccls):
                for f in ("stiffness", "pretension"):
                    if getattr(c, f) is None:
                        raise ValueError(f"ccls[{i}]: expected a {f} (there is no 'cable' block to take it from)")

    def _geometry(self):
        bodies = [b.body() for b in self.bodies]
        hinges = [_arr.Hinge(h.spring, h.residual_torque, h.stowed, h.damping) for h in self.hinges]
        pulleys = [(c.pulley_a.radius_m, c.pulley_b.radius_m) for c in self.ccls]
        per = [{"stiffness": c.stiffness, "pretension": c.pretension, "damping": c.damping} for c in self.ccls]
        return bodies, hinges, pulleys, per


def _array_tag(v: Any) -> str | None:
    for cls, tag in ((PaperArraySpec, "<paper>"), (ListArraySpec, "<list>"), (RepeatArraySpec, "<repeat>")):
        if isinstance(v, cls):
            return tag
    if not isinstance(v, dict):
        return None
    if "paper" in v:
        return "<paper>"
    if any(k in v for k in ("bodies", "hinges", "ccls")):
        return "<list>"
    return "<repeat>"


#: The ``array`` field of a study: one of the three forms.
ArraySpec = Annotated[
    Union[Annotated[PaperArraySpec, Tag("<paper>")], Annotated[ListArraySpec, Tag("<list>")],
          Annotated[RepeatArraySpec, Tag("<repeat>")]],
    Discriminator(
        _array_tag,
        custom_error_type="array_form",
        custom_error_message="a mapping: 'paper: {n: N}', or 'bodies'/'hinges'/'ccls' lists, or 'n' with "
        "'yoke', 'panel', 'root_hinge', 'panel_hinge', 'root_pulley', 'panel_pulley' and 'cable'",
    ),
]


#: The parts of an Array that are records of their own (one dict each, or a list of them).
_PARTS = {"bodies": _arr.Body, "hinges": _arr.Hinge, "ccls": _arr.CCL, "rhda": _arr.RHDA}
#: Keys array_dict writes for a reader's convenience, derived from a field (not read back).
_DERIVED = {"n", "stowed_angle_deg"}


def _record(obj) -> dict:
    """Every field of a Body, Hinge, CCL or RHDA under its own (unit-suffixed) name."""
    out: dict = {}
    for f in fields(obj):
        v = getattr(obj, f.name)
        if not isinstance(v, (bool, int, float)):
            raise TypeError(f"array_dict: field {type(obj).__name__}.{f.name} = {v!r}: expected a number or a bool")
        out[f.name] = v
        if f.name == "stowed_angle_rad":
            out["stowed_angle_deg"] = v / _arr.DEG  # for the reader; stowed_angle_rad is the value read back
    return out


def array_dict(array: _arr.Array) -> dict:
    """The built array in SI for array.resolved.yaml and meta: every field of
    :class:`ccl_opt.array.Array` and of its bodies, hinges, CCLs and RHDA under its own
    unit-suffixed name (the field lists come from the dataclasses, so a new field is
    written too), plus ``n`` and each hinge's ``stowed_angle_deg`` for the reader.
    :func:`array_from_dict` gives back the same Array, every float bit for bit."""
    out: dict = {"n": array.n}
    for f in fields(array):
        v = getattr(array, f.name)
        if f.name in _PARTS:
            out[f.name] = [_record(x) for x in v] if isinstance(v, tuple) else _record(v)
        elif isinstance(v, (bool, int, float)):
            out[f.name] = v
        else:
            raise TypeError(f"array_dict: field Array.{f.name} = {v!r}: expected a number, a bool or one of "
                            f"{', '.join(_PARTS)}")
    return out


def _from_record(cls, d: Any, where: str):
    if not isinstance(d, dict):
        raise ValueError(f"array: {where} = {d!r}; expected a mapping of {cls.__name__} fields")
    names = [f.name for f in fields(cls)]
    unknown = [k for k in d if k not in names and k not in _DERIVED]
    if unknown:
        raise ValueError(f"array: {where}: unknown key {unknown[0]!r}; expected the keys {', '.join(names)}")
    missing = [k for k in names if k not in d]
    if missing:
        raise ValueError(f"array: {where}: key {missing[0]!r} missing (expected the form written by array_dict; a "
                         "file without it was written by an older ccl_opt that did not record every field: re-run "
                         "the study that wrote it)")
    if "stowed_angle_rad" in d and "stowed_angle_deg" in d:
        rad, deg = d["stowed_angle_rad"], d["stowed_angle_deg"]
        if isinstance(rad, (int, float)) and isinstance(deg, (int, float)) and \
                not math.isclose(deg * _arr.DEG, rad, rel_tol=1e-9, abs_tol=0.0):
            raise ValueError(f"array: {where}: stowed_angle_deg = {deg!r} and stowed_angle_rad = {rad!r} disagree; "
                             "expected the same angle (stowed_angle_rad is the value read)")
    return cls(**{k: d[k] for k in names})


def array_from_dict(d: dict) -> _arr.Array:
    """The inverse of :func:`array_dict`: an Array from its SI, unit-suffixed dict (as in a
    results folder's ``array.resolved.yaml``). Every field is required; raises ValueError
    naming a missing or unknown key."""
    if not isinstance(d, dict):
        raise ValueError(f"array: {d!r}; expected the mapping written by array_dict")
    kw: dict = {}
    for f in fields(_arr.Array):
        if f.name not in d:
            raise ValueError(f"array: key {f.name!r} missing (expected the form written by array_dict)")
        v = d[f.name]
        if f.name in _PARTS and f.name == "rhda":
            kw[f.name] = _from_record(_PARTS[f.name], v, f.name)
        elif f.name in _PARTS:
            if not isinstance(v, list):
                raise ValueError(f"array: {f.name} = {v!r}; expected a list")
            kw[f.name] = tuple(_from_record(_PARTS[f.name], x, f"{f.name}[{i}]") for i, x in enumerate(v))
        else:
            kw[f.name] = v
    unknown = [k for k in d if k not in kw and k not in _DERIVED]
    if unknown:
        raise ValueError(f"array: unknown key {unknown[0]!r}; expected the keys {', '.join(kw)}")
    if "n" in d and d["n"] != len(kw["bodies"]):
        raise ValueError(f"array: n = {d['n']!r} but {len(kw['bodies'])} bodies; expected n = the number of bodies")
    return _arr.Array(**kw)


def read_design(folder: str) -> tuple[_arr.Array, dict]:
    """The sized array of a ``size`` study's results folder (its ``array.resolved.yaml``)
    and notes on where it came from (the folder, the study, whether it passed its
    criteria and which it failed, its revision).
    Raises ValueError naming the folder and what is wrong with it."""
    import json
    from pathlib import Path

    import yaml

    f = Path(folder)
    meta_f, arr_f = f / "meta.json", f / "array.resolved.yaml"
    if not f.is_dir():
        raise ValueError(f"{folder!r}: no such results folder; expected the folder of a finished 'size' study")
    try:
        meta = json.loads(meta_f.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        raise ValueError(f"{folder!r}: no readable meta.json; expected the folder of a finished 'size' study") from None
    kind = (meta.get("study") or {}).get("kind")
    if kind != "size":
        raise ValueError(f"{folder!r} holds the results of a {kind!r} study; expected a 'size' study's folder")
    try:
        d = yaml.safe_load(arr_f.read_text(encoding="utf-8"))["array"]
    except (OSError, ValueError, KeyError, TypeError):
        raise ValueError(f"{folder!r}: no readable array.resolved.yaml with an 'array' block") from None
    crit = meta.get("criteria", {})
    from ccl_opt.study.output.provenance import display_path

    notes = {"design_from": display_path(folder), "design_study": (meta.get("study") or {}).get("name"),
             "design_passed": crit.get("passed"), "design_failures": list(crit.get("failures") or []),
             "design_git_revision": meta.get("git_revision")}
    try:
        arr = array_from_dict(d)
    except ValueError as exc:
        raise ValueError(f"{folder!r}: expected an array.resolved.yaml with the whole array, as ccl_opt writes it "
                         f"({exc})") from None
    return arr, notes
