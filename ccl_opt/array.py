"""The array description: bodies, hinges, closed cable loops (CCLs) and the RHDA.

Everything here is numbers in SI units (m, kg, s, N, rad). Units enter only at the
edges (YAML studies, CSV reports); the constructors in this module take SI values and
validate them. Every validation error is a ``ValueError`` whose message names the item
(``body 2``, ``hinge 3``, ``CCL-1``), the field, the value and what was expected.

Numbering follows the seed paper (``docs/domain.md``): body 1 is the yoke, bodies
2..n the panels; hinge i joins body i-1 (or the spacecraft wall for i = 1) to body i;
CCL i runs along body i between hinge i and hinge i+1 (i = 1..n-1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Sequence

import numpy as np

DEG = math.pi / 180.0
#: Relative tolerance for the kinematic synchronization condition of a CCL,
#: r_a*theta_i(0) + r_b*theta_{i+1}(0) = 0 (the pulley ratio must match the fold ratio).
PULLEY_RATIO_RTOL = 1e-9


def _finite(where: str, name: str, value: float) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{where}: field '{name}' = {value!r} is not a number") from None
    if not math.isfinite(v):
        raise ValueError(f"{where}: field '{name}' = {v!r} must be a finite number")
    return v


def _positive(where: str, name: str, value: float) -> float:
    v = _finite(where, name, value)
    if v <= 0.0:
        raise ValueError(f"{where}: field '{name}' = {v!r} must be > 0")
    return v


def _nonnegative(where: str, name: str, value: float) -> float:
    v = _finite(where, name, value)
    if v < 0.0:
        raise ValueError(f"{where}: field '{name}' = {v!r} must be >= 0")
    return v


@dataclass(frozen=True)
class Body:
    """A rigid body of the chain (Eqs. 1-12, 16).

    Attributes:
        mass_kg: m_i.
        inertia_kgm2: J_c^i, moment of inertia about the mass centre.
        length_m: l_i, distance from hinge i to hinge i+1 along the body (Eq. 5).
        com_m: e_i, position of the mass centre along the body from hinge i (Eq. 4),
            0 <= e_i <= l_i.
    """

    mass_kg: float
    inertia_kgm2: float
    length_m: float
    com_m: float

    def validated(self, where: str) -> "Body":
        m = _positive(where, "mass_kg", self.mass_kg)
        j = _positive(where, "inertia_kgm2", self.inertia_kgm2)
        length = _positive(where, "length_m", self.length_m)
        e = _finite(where, "com_m", self.com_m)
        if not 0.0 <= e <= length:
            raise ValueError(
                f"{where}: field 'com_m' = {e!r} puts the mass centre outside the body; "
                f"expected 0 <= com_m <= length_m = {length!r}"
            )
        return Body(m, j, length, e)


@dataclass(frozen=True)
class Hinge:
    """A hinge with its torsion spring (Eqs. 18, 28).

    The spring law is Eq. 28, tau_s = k_s*(theta_0 - theta), written here in the
    physical terms a spring data sheet gives: the stiffness and the torque that remains
    at full deployment (theta = 0). The spring's neutral angle is then
    theta_0 = residual_torque_Nm / k_s.

    Attributes:
        stiffness_Nm_per_rad: k_s^i > 0.
        residual_torque_Nm: spring torque at theta = 0 (signed, in the sense of
            increasing theta_i). A spring that drives a hinge stowed at +90 deg toward 0
            and keeps pushing has a negative residual torque.
        stowed_angle_rad: theta_i(0), the hinge angle at release; non-zero.
        damping_Nms_per_rad: optional viscous damping at the hinge (off by default).
        friction_torque_Nm: constant Coulomb friction torque of the hinge (>= 0, smoothed
            by the array's ``friction_width_rad_s``; off by default).
        latch_stiffness_Nm_per_rad: stiffness of the latch stop at theta_i = 0 (>= 0;
            0: no stop modelled, the latch is only located).
        latch_damping_Nms_per_rad: damping of the latch stop (>= 0; needs a stiffness).
        latch_lock: the latch as a perfect lock: at theta_i = 0 the hinge
            locks with a plastic impact (the generalized velocities jump to the
            kinetic-energy-minimizing ones with dtheta_i = 0, :mod:`ccl_opt.simulation`)
            and is held there. Excludes a latch stop (stiffness 0).
    """

    stiffness_Nm_per_rad: float
    residual_torque_Nm: float
    stowed_angle_rad: float
    damping_Nms_per_rad: float = 0.0
    friction_torque_Nm: float = 0.0
    latch_stiffness_Nm_per_rad: float = 0.0
    latch_damping_Nms_per_rad: float = 0.0
    latch_lock: bool = False

    @property
    def neutral_angle_rad(self) -> float:
        """theta_0 of Eq. 28: the angle where the spring torque vanishes."""
        return self.residual_torque_Nm / self.stiffness_Nm_per_rad

    def validated(self, where: str) -> "Hinge":
        k = _positive(where, "stiffness_Nm_per_rad", self.stiffness_Nm_per_rad)
        t = _finite(where, "residual_torque_Nm", self.residual_torque_Nm)
        a = _finite(where, "stowed_angle_rad", self.stowed_angle_rad)
        if a == 0.0:
            raise ValueError(f"{where}: field 'stowed_angle_rad' = 0.0 must be non-zero")
        c = _nonnegative(where, "damping_Nms_per_rad", self.damping_Nms_per_rad)
        tf = _nonnegative(where, "friction_torque_Nm", self.friction_torque_Nm)
        kl = _nonnegative(where, "latch_stiffness_Nm_per_rad", self.latch_stiffness_Nm_per_rad)
        cl = _nonnegative(where, "latch_damping_Nms_per_rad", self.latch_damping_Nms_per_rad)
        if cl > 0 and kl == 0:
            raise ValueError(f"{where}: field 'latch_damping_Nms_per_rad' = {cl!r} needs a latch stop; "
                             f"expected latch_stiffness_Nm_per_rad > 0 (got 0.0)")
        if not isinstance(self.latch_lock, (bool, np.bool_)):
            raise ValueError(f"{where}: field 'latch_lock' = {self.latch_lock!r}; expected True or False")
        lock = bool(self.latch_lock)
        if lock and kl > 0:
            raise ValueError(f"{where}: field 'latch_lock' = True excludes a latch stop; expected "
                             f"latch_stiffness_Nm_per_rad = 0 (got {kl!r})")
        return Hinge(k, t, a, c, tf, kl, cl, lock)

    @property
    def has_stop(self) -> bool:
        """A stiff, damped latch stop at theta_i = 0."""
        return self.latch_stiffness_Nm_per_rad > 0.0

    @property
    def has_latch(self) -> bool:
        """A modelled latch-up: a latch stop or a perfect lock."""
        return self.has_stop or self.latch_lock


@dataclass(frozen=True)
class CCL:
    """Closed cable loop i between hinge i and hinge i+1 (Eq. 29, one pulley pair per CCL).

    Attributes:
        radius_a_m: pulley radius at hinge i.
        radius_b_m: pulley radius at hinge i+1.
        stiffness_N_per_m: k_i^c, the stiffness of each strand (the tension change per
            metre of asynchronous stretch).
        pretension_N: T0_i, the installed tension of each strand.
        damping_Ns_per_m: optional viscous cable damping (off by default).
        bearing_friction: mu, friction coefficient of both pulley bearings, 0 <= mu <= 1
            (off by default). Bearing friction torque at a pulley: mu * r_bearing * (T+ + T-).
        bearing_radius_a_m, bearing_radius_b_m: bearing (shaft) radius of the pulley at
            hinge i / i+1, 0 <= r_bearing <= the pulley radius.

    The kinematic synchronization condition requires
    radius_a*theta_i(0) + radius_b*theta_{i+1}(0) = 0; it is checked by :class:`Array`.
    """

    radius_a_m: float
    radius_b_m: float
    stiffness_N_per_m: float
    pretension_N: float
    damping_Ns_per_m: float = 0.0
    bearing_friction: float = 0.0
    bearing_radius_a_m: float = 0.0
    bearing_radius_b_m: float = 0.0

    def validated(self, where: str) -> "CCL":
        ra = _positive(where, "radius_a_m", self.radius_a_m)
        rb = _positive(where, "radius_b_m", self.radius_b_m)
        mu = _nonnegative(where, "bearing_friction", self.bearing_friction)
        if mu > 1.0:
            raise ValueError(f"{where}: field 'bearing_friction' = {mu!r}; expected 0 <= mu <= 1")
        rba = _nonnegative(where, "bearing_radius_a_m", self.bearing_radius_a_m)
        rbb = _nonnegative(where, "bearing_radius_b_m", self.bearing_radius_b_m)
        for name, v, r in (("bearing_radius_a_m", rba, ra), ("bearing_radius_b_m", rbb, rb)):
            if v > r:
                raise ValueError(f"{where}: field '{name}' = {v!r} is larger than its pulley; "
                                 f"expected 0 <= {name} <= the pulley radius {r!r}")
        return CCL(
            ra, rb,
            _positive(where, "stiffness_N_per_m", self.stiffness_N_per_m),
            _nonnegative(where, "pretension_N", self.pretension_N),
            _nonnegative(where, "damping_Ns_per_m", self.damping_Ns_per_m),
            mu, rba, rbb,
        )


@dataclass(frozen=True)
class RHDA:
    """Root hinge drive assembly: extra torque tau_A at hinge 1 (Eq. 27).

    tau_A = torque_Nm - damping_Nms_per_rad * dtheta_1. The default is no RHDA.
    """

    torque_Nm: float = 0.0
    damping_Nms_per_rad: float = 0.0

    def validated(self, where: str = "rhda") -> "RHDA":
        return RHDA(
            _finite(where, "torque_Nm", self.torque_Nm),
            _nonnegative(where, "damping_Nms_per_rad", self.damping_Nms_per_rad),
        )

    @property
    def active(self) -> bool:
        return self.torque_Nm != 0.0 or self.damping_Nms_per_rad != 0.0


@dataclass(frozen=True)
class Array:
    """A yoke plus n-1 panels, n hinges and n-1 CCLs. Validated on construction.

    ``friction_width_rad_s``: width w_s of the smoothed Coulomb friction laws (hinge and
    bearing friction), tau = -F w / sqrt(w^2 + w_s^2); 1e-6 <= w_s <= 1 rad/s, default
    1e-3 rad/s (the paper's hinges move at 0.05-0.3 rad/s)."""

    bodies: tuple[Body, ...]
    hinges: tuple[Hinge, ...]
    ccls: tuple[CCL, ...]
    rhda: RHDA = field(default_factory=RHDA)
    friction_width_rad_s: float = 1e-3

    def __post_init__(self) -> None:
        bodies = tuple(self.bodies)
        hinges = tuple(self.hinges)
        ccls = tuple(self.ccls)
        n = len(bodies)
        if n < 2:
            raise ValueError(f"array: field 'bodies' has n = {n} bodies; expected n >= 2 (a yoke and at least one panel)")
        if len(hinges) != n:
            raise ValueError(f"array: field 'hinges' has {len(hinges)} hinges; expected one per body, n = {n}")
        if len(ccls) != n - 1:
            raise ValueError(f"array: field 'ccls' has {len(ccls)} CCLs; expected n - 1 = {n - 1}")
        bodies = tuple(b.validated(f"body {i + 1}") for i, b in enumerate(bodies))
        hinges = tuple(h.validated(f"hinge {i + 1}") for i, h in enumerate(hinges))
        ccls = tuple(c.validated(f"CCL-{i + 1}") for i, c in enumerate(ccls))
        for i, c in enumerate(ccls):
            ta, tb = hinges[i].stowed_angle_rad, hinges[i + 1].stowed_angle_rad
            resid = c.radius_a_m * ta + c.radius_b_m * tb
            scale = abs(c.radius_a_m * ta) + abs(c.radius_b_m * tb)
            if abs(resid) > PULLEY_RATIO_RTOL * scale:
                want = -tb / ta
                raise ValueError(
                    f"CCL-{i + 1}: pulley ratio radius_a_m/radius_b_m = "
                    f"{c.radius_a_m / c.radius_b_m!r} contradicts the stowed angles "
                    f"(hinge {i + 1}: {ta / DEG:g} deg, hinge {i + 2}: {tb / DEG:g} deg); "
                    f"expected radius_a_m/radius_b_m = -theta_{i + 2}(0)/theta_{i + 1}(0) = {want!r}"
                )
        object.__setattr__(self, "bodies", bodies)
        object.__setattr__(self, "hinges", hinges)
        object.__setattr__(self, "ccls", ccls)
        object.__setattr__(self, "rhda", (self.rhda or RHDA()).validated())
        w = _finite("array", "friction_width_rad_s", self.friction_width_rad_s)
        if not 1e-6 <= w <= 1.0:
            raise ValueError(f"array: field 'friction_width_rad_s' = {w!r}; expected 1e-6 <= w <= 1 rad/s")
        object.__setattr__(self, "friction_width_rad_s", w)

    # -- derived quantities ---------------------------------------------------------
    @property
    def n(self) -> int:
        """Number of bodies (= degrees of freedom = hinges)."""
        return len(self.bodies)

    @property
    def stowed_angles_rad(self) -> np.ndarray:
        return np.array([h.stowed_angle_rad for h in self.hinges])

    @property
    def sync_ratios(self) -> np.ndarray:
        """c_i = theta_i(0)/theta_1(0) (Eq. 32)."""
        th = self.stowed_angles_rad
        return th / th[0]

    @property
    def conservative(self) -> bool:
        """True when no damping, no friction and no RHDA act (Eq. 39 then holds)."""
        return (
            not self.rhda.active
            and all(h.damping_Nms_per_rad == 0.0 for h in self.hinges)
            and all(c.damping_Ns_per_m == 0.0 for c in self.ccls)
            and not self.has_friction
        )

    @property
    def has_friction(self) -> bool:
        return any(h.friction_torque_Nm > 0 for h in self.hinges) or any(
            c.bearing_friction > 0 and (c.bearing_radius_a_m > 0 or c.bearing_radius_b_m > 0) for c in self.ccls)

    @property
    def has_stops(self) -> bool:
        return any(h.has_stop for h in self.hinges)

    def with_hinges(self, **changes: float | Sequence[float]) -> "Array":
        """Copy with hinge fields changed, each a scalar (all hinges) or a sequence."""
        new = list(self.hinges)
        for name, val in changes.items():
            kind = bool if name == "latch_lock" else float
            vals = list(np.broadcast_to(np.asarray(val, dtype=kind), (self.n,)))
            new = [replace(h, **{name: kind(v)}) for h, v in zip(new, vals)]
        return replace(self, hinges=tuple(new))

    # -- convenient copies ----------------------------------------------------------
    def with_ccls(self, **changes: float | Sequence[float]) -> "Array":
        """Copy with CCL fields changed, each given as a scalar (all CCLs) or a sequence.

        Example: ``arr.with_ccls(stiffness_N_per_m=2e4, pretension_N=[40, 30])``.
        """
        m = self.n - 1
        new = list(self.ccls)
        for name, val in changes.items():
            vals = list(np.broadcast_to(np.asarray(val, dtype=float), (m,)))
            new = [replace(c, **{name: float(v)}) for c, v in zip(new, vals)]
        return replace(self, ccls=tuple(new))

    def scaled_pulleys(self, scale: float | Sequence[float]) -> "Array":
        """Copy with each CCL's two pulleys scaled by a factor (the ratio is kept)."""
        s = np.broadcast_to(np.asarray(scale, dtype=float), (self.n - 1,))
        return replace(
            self,
            ccls=tuple(
                replace(c, radius_a_m=c.radius_a_m * f, radius_b_m=c.radius_b_m * f)
                for c, f in zip(self.ccls, s)
            ),
        )


# -- the paper's array (Tables 1-2) -------------------------------------------------
#: Table 1 of the seed paper.
PAPER_YOKE = Body(mass_kg=1.46, inertia_kgm2=0.05, length_m=0.66, com_m=0.42)
PAPER_PANEL = Body(mass_kg=11.95, inertia_kgm2=1.45, length_m=1.26, com_m=0.63)
#: Table 2, physical reading (``docs/domain.md``): 2.7 N*mm/deg at the root, 1.35 N*mm/deg at the
#: panel hinges, 0.081 N*m left at full deployment, every spring driving toward 0.
PAPER_ROOT_SPRING_NM_PER_RAD = 2.7e-3 / DEG
PAPER_PANEL_SPRING_NM_PER_RAD = 1.35e-3 / DEG
PAPER_RESIDUAL_TORQUE_NM = 0.081
#: Section "Numerical results": pulleys of 100 mm diameter at the root, 50 mm at panel hinges.
PAPER_ROOT_PULLEY_RADIUS_M = 0.050
PAPER_PANEL_PULLEY_RADIUS_M = 0.025


def paper_stowed_angles_rad(n: int) -> np.ndarray:
    """theta_1(0) = 90 deg, then -180, +180, -180 ... deg (accordion fold)."""
    return np.array([90.0 * DEG] + [(-180.0 if i % 2 == 0 else 180.0) * DEG for i in range(n - 1)])


def paper_array(
    n: int,
    cable_stiffness_N_per_m: float = 1.0e5,
    pretension_N: float = 100.0,
) -> Array:
    """The paper's array (Tables 1-2) with ``n`` bodies (a yoke and n-1 equal panels).

    The paper does not give a cable stiffness or pretension for Table 3 (the ideal
    analysis does not depend on them); the defaults here are placeholders for the
    flexible model and are meant to be replaced, e.g. by :func:`ccl_opt.ideal.eq50_stiffness`.
    """
    n = int(n)
    if n < 2:
        raise ValueError(f"paper_array: field 'n' = {n} must be >= 2")
    th0 = paper_stowed_angles_rad(n)
    bodies = [PAPER_YOKE] + [PAPER_PANEL] * (n - 1)
    hinges = []
    for i in range(n):
        k = PAPER_ROOT_SPRING_NM_PER_RAD if i == 0 else PAPER_PANEL_SPRING_NM_PER_RAD
        # drives toward 0: residual torque has the sign opposite to the stowed angle
        hinges.append(Hinge(k, -math.copysign(PAPER_RESIDUAL_TORQUE_NM, th0[i]), th0[i]))
    ccls = []
    for i in range(n - 1):
        ra = PAPER_ROOT_PULLEY_RADIUS_M if i == 0 else PAPER_PANEL_PULLEY_RADIUS_M
        rb = PAPER_PANEL_PULLEY_RADIUS_M
        ccls.append(CCL(ra, rb, cable_stiffness_N_per_m, pretension_N))
    return Array(tuple(bodies), tuple(hinges), tuple(ccls))
