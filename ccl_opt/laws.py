"""The force laws of the model as objects: the cable laws (Eq. 29 and what each strand
carries) and the latch model (latch stops and perfect locks).

**Eq. 29 is written once**, in :func:`eq29`: the asynchronous angle and the tension change
of every CCL, on matrices whose columns are nodes (CasADi SX or MX, or numpy). The model's
right-hand side (:mod:`ccl_opt.model`), the simulators' switching rows and node outputs
(:mod:`ccl_opt.simulation`) and the sizing NLP's node outputs (:meth:`CableLaw.node_outputs`)
all call it.

**A cable law** (:class:`CableLaw`, registered by name in :data:`CABLE_LAWS`) says what the
two strands of a CCL carry for a tension change dF: T+ = T0 + dF + clip(T0 + dF) and
T- = T0 - dF + clip(T0 - dF), where ``clip`` is the part that keeps a strand from pushing
(none for the linear law); the CCL force T+ - T-, the cable energy, and, for a law whose
strands go slack (``clips``), the switching rows T0 +- dF = 0 that the simulator locates.
Laws: ``linear`` (Eq. 29 as the paper writes it), ``tension_only`` (a strand never pushes)
and ``smooth`` (the tension-only law with a softplus, for the sizing NLP). A new law is one
subclass, registered with :func:`register_cable_law`.

**The latch model** (:data:`LATCH`, a :class:`LatchModel`) is the Kelvin-Voigt latch stop
at theta_i = 0 and the perfect lock (see :mod:`ccl_opt.model`'s docstring for the
equations): its torque, its energy, the locks' mask in Eq. 21, and the switching rows of
the latch events (``end``, ``pen``, ``force``, ``lock``; the simulator's event kinds,
:mod:`ccl_opt.simulation.events`).
"""

from __future__ import annotations

import hashlib
import inspect
import math
import re
from functools import lru_cache
from typing import NamedTuple

import casadi as ca
import numpy as np

#: width of the smooth law's softplus: SMOOTH_WIDTH_REL T0 + SMOOTH_WIDTH_MIN_N (N)
SMOOTH_WIDTH_REL = 1e-3
SMOOTH_WIDTH_MIN_N = 1e-6


def _across(v, cols: int):
    """A column of per-CCL values repeated across ``cols`` node columns (CasADi does not
    broadcast; numpy does)."""
    if cols == 1 or isinstance(v, np.ndarray):
        return v
    return ca.repmat(v, 1, cols)


def eq29(theta, dtheta, P) -> tuple:
    """Eq. 29 for every CCL at every node: (async, dasync, dF), each (n-1) x N, from the
    hinge angles and rates ``theta``, ``dtheta`` (n x N) and the CCL parameters
    ``P["kc"]``, ``P["ra"]``, ``P["rb"]``, ``P["cc"]`` ((n-1) x 1).

    One pulley pair per CCL: ``ra`` at hinge i, ``rb`` at hinge i+1. The paper's ratio
    theta_{i+1}(0)/theta_i(0) equals -ra/rb by the kinematic synchronization condition
    (checked by :class:`~ccl_opt.array.Array`), so

        async_i = rho_i theta_i - theta_{i+1},   rho_i = -ra_i / rb_i
        dF_i    = k_i rb_i async_i + c_i rb_i d(async_i)/dt   (cable damping c_i optional)

    The CCL force is then exactly the gradient of the cable energy
    k_i (ra_i theta_i + rb_i theta_{i+1})^2 and does no net work along the ideal motion."""
    m = theta.shape[0] - 1
    cols = theta.shape[1]
    rho = _across(-P["ra"] / P["rb"], cols)
    asyn = rho * theta[:m, :] - theta[1:, :]
    dasyn = rho * dtheta[:m, :] - dtheta[1:, :]
    dF = _across(P["kc"] * P["rb"], cols) * asyn + _across(P["cc"] * P["rb"], cols) * dasyn
    return asyn, dasyn, dF


def ccl_parameters(array) -> dict:
    """:func:`eq29`'s parameters of an :class:`~ccl_opt.array.Array` as numpy columns."""
    return {k: np.array([[getattr(c, a)] for c in array.ccls]) for k, a in
            (("kc", "stiffness_N_per_m"), ("ra", "radius_a_m"), ("rb", "radius_b_m"), ("cc", "damping_Ns_per_m"))}


class SwitchRow(NamedTuple):
    """One switching function g = a . x + b of the simulator: its ``kind`` (an event kind
    of :mod:`ccl_opt.simulation.events`), hinge or CCL ``index`` and ``strand`` (+1, -1, 0)."""

    a: np.ndarray
    b: float
    kind: str
    index: int
    strand: int


#: the modules whose files are among the compiled Functions' sources already
#: (:data:`ccl_opt.integrator.SIMULATOR_SOURCES`): their classes need no source hash
_KEYED_MODULES = ("ccl_opt.laws", "ccl_opt.integrator")


@lru_cache(maxsize=None)
def _class_source(cls) -> str:
    try:
        return inspect.getsource(cls)
    except (OSError, TypeError):  # defined where no source is kept (an interactive session)
        return repr(sorted(vars(cls)))


def source_key(obj) -> str:
    """The object's name and a hash of its class's source and its own attributes: part of
    the compiled Functions' keys, so that a law or scheme changed under the same name is
    compiled again (the built-in ones: the name, their files key the Functions)."""
    cls = type(obj)
    if cls.__module__ in _KEYED_MODULES and not vars(obj):
        return obj.name
    src = _class_source(cls) + repr(sorted(vars(obj).items()))
    return f"{obj.name}:{hashlib.sha1(src.encode()).hexdigest()[:10]}"


def valid_name(name) -> bool:
    """A law's or scheme's name: lower-case letters, digits and single underscores, a
    letter first (it becomes part of the compiled Functions' names)."""
    return isinstance(name, str) and re.fullmatch(r"[a-z][a-z0-9]*(_[a-z0-9]+)*", name) is not None


class CableLaw:
    """What the strands of a CCL carry (module docstring). Subclasses set ``name`` and, if
    their strands go slack, ``clips = True`` and :meth:`clip`."""

    name: str = ""
    #: a strand can go slack: the simulator locates T0 +- dF = 0 (:meth:`strand_rows`)
    clips: bool = False
    #: simulate and the Monte Carlos accept the law (the smooth law is the sizing NLP's)
    simulated: bool = True
    #: while both strands are taut the law is the linear one to the last bit (the ensemble
    #: engine's probe runs use the linear law's compiled step for it)
    linear_while_taut: bool = True

    @property
    def key(self) -> str:
        return source_key(self)

    def clip(self, T, P):
        """The part added to a strand's linear tension T (None: nothing)."""
        return None

    def node_outputs(self, theta, dtheta, P) -> tuple:
        """(async, dF) of Eq. 29 (:func:`eq29`) on matrices of nodes: what the sizing NLP
        constrains."""
        asyn, _, dF = eq29(theta, dtheta, P)
        return asyn, dF

    def strands(self, dF, P) -> tuple:
        """Strand tensions (T+, T-) = (T0 + dF, T0 - dF) plus their clip: written as
        T0 +- dF + clip so that, with both strands taut (clip 0), T+ - T- is 2 dF to the
        last bit (the linear law's torques exactly)."""
        Tp, Tm = P["T0"] + dF, P["T0"] - dF
        cp, cm = self.clip(Tp, P), self.clip(Tm, P)
        if cp is not None:
            Tp, Tm = Tp + cp, Tm + cm
        return Tp, Tm

    def net(self, dF, P):
        """The CCL force T+ - T-: 2 dF plus the difference of the clips."""
        cp, cm = self.clip(P["T0"] + dF, P), self.clip(P["T0"] - dF, P)
        return 2 * dF if cp is None else 2 * dF + (cp - cm)

    def energy(self, stretch, P):
        """The cable energy of every CCL, summed; ``stretch`` = ra theta_i + rb theta_{i+1}.
        A law that clips: per strand (1/(2k)) max(0, T0 +- k s)^2 less T0^2/(2k) (s = rb a =
        -stretch, the elastic stretch), so that every law reads the same energy while taut."""
        s_el = -stretch
        up = ca.fmax(0, P["T0"] + P["kc"] * s_el)
        um = ca.fmax(0, P["T0"] - P["kc"] * s_el)
        return ca.sum1((up**2 + um**2 - 2 * P["T0"] ** 2) / (2 * P["kc"]))

    def strand_rows(self, array) -> list[SwitchRow]:
        """The switching rows T0_i +- dF_i(x) of a law that clips (none otherwise): dF is
        linear in the state, so its row is :func:`eq29` at the unit states."""
        if not self.clips:
            return []
        n = array.n
        eye = np.eye(2 * n)
        _, _, G = eq29(eye[:n], eye[n:], ccl_parameters(array))  # (m, 2n): d dF_i / dx
        rows = []
        for i, c in enumerate(array.ccls):
            for sg in (+1, -1):
                rows.append(SwitchRow(sg * G[i], c.pretension_N, "strand", i, sg))
        return rows


class LinearLaw(CableLaw):
    """Eq. 29 as the paper writes it: T+- = T0 +- dF, whatever their sign."""

    name = "linear"

    def energy(self, stretch, P):
        return ca.sum1(P["kc"] * stretch**2)  # two strands, each (k/2) stretch^2


class TensionOnlyLaw(CableLaw):
    """A strand never pushes: T+- = max(0, T0 +- dF) (dF with the cable damping)."""

    name = "tension_only"
    clips = True

    def clip(self, T, P):
        return ca.fmax(0, -T)


class SmoothLaw(CableLaw):
    """The tension-only law with max(0, -T) replaced by the softplus w log(1 + exp(-T/w))
    of width w = SMOOTH_WIDTH_REL T0 + SMOOTH_WIDTH_MIN_N (for the sizing NLP, whose
    derivatives need a smooth law): each strand tension is above the exact one by at most
    w ln 2 (at T = 0), and the gap falls as w exp(-|T|/w) away from the kink."""

    name = "smooth"
    simulated = False

    def clip(self, T, P):
        w = SMOOTH_WIDTH_REL * P["T0"] + SMOOTH_WIDTH_MIN_N
        y = -T / w
        return w * (ca.fmax(y, 0) + ca.log1p(ca.exp(-ca.fabs(y))))


#: the cable laws by name
CABLE_LAWS: dict[str, CableLaw] = {}


def register(registry: dict, obj, what: str, ok: bool):
    """Add ``obj`` to ``registry`` under its name: ``ok`` (its own checks) and a name of
    lower-case letters, digits and single underscores (it names compiled Functions), new
    or of the same class again; ValueError naming ``what`` otherwise."""
    if not (ok and valid_name(getattr(obj, "name", None))):
        raise ValueError(f"register_{what.replace(' ', '_')}: {obj!r} is not a valid {what} named by letters, digits "
                         f"and single underscores (name {getattr(obj, 'name', None)!r})")
    old = registry.get(obj.name)
    if old is not None and type(old) is not type(obj):
        raise ValueError(f"register_{what.replace(' ', '_')}: a {what} named {obj.name!r} exists ({type(old).__name__})")
    registry[obj.name] = obj
    return obj


def register_cable_law(law: CableLaw) -> CableLaw:
    """Add a law to :data:`CABLE_LAWS` (:func:`register`)."""
    return register(CABLE_LAWS, law, "cable law", isinstance(law, CableLaw))


for _law in (LinearLaw(), TensionOnlyLaw(), SmoothLaw()):
    register_cable_law(_law)


def lookup(registry: dict, name, where: str, field: str):
    """The registered object of that name (ValueError naming the field, the value and the
    names registered otherwise)."""
    obj = registry.get(name) if isinstance(name, str) else None
    if obj is None:
        raise ValueError(f"{where}: field '{field}' = {name!r}; expected one of {list(registry)}")
    return obj


def cable_law(name: str) -> CableLaw:
    """The registered law of that name."""
    return lookup(CABLE_LAWS, name, "model", "cable_law")


class LatchModel:
    """The latch stop (Kelvin-Voigt, never pulls) and the perfect lock at theta_i = 0."""

    def torque(self, theta, dtheta, P) -> tuple:
        """(tau_L, pen, f): the latch-stop torque per hinge (signed, generalized), the
        penetration past theta_i = 0 and the stop force magnitude f >= 0. Contact is
        pen > 0, or as the mode parameter ``cmode`` fixes it (:class:`~ccl_opt.model.ParamLayout`)."""
        sgn = ca.sign(P["theta_stow"])
        pen = -sgn * theta
        dpen = -sgn * dtheta
        F = ca.fmax(0, P["kL"] * pen + P["cL"] * dpen)
        f = ca.if_else(P["cmode"] < 0, ca.if_else(pen > 0, F, 0), P["cmode"] * F)
        return sgn * f, pen, f

    def energy(self, pen, P):
        """(kL/2) pen^2 of every stop in contact."""
        return 0.5 * ca.sum1(P["kL"] * ca.fmax(0, pen) ** 2)

    def hold(self, M, tau, V, P, solve) -> tuple:
        """Eq. 21 with the perfect locks' mask L = diag(lock), F = I - L:
        (F M F + L) ddtheta = F (tau - V), and the locks' holding torque
        lambda = L (M ddtheta - (tau - V)). Returns (ddtheta, lambda)."""
        Lk = P["lock"]
        Fr = 1 - Lk
        M_lock = ca.diag(Fr) @ M @ ca.diag(Fr) + ca.diag(Lk)
        ddth = solve(M_lock, Fr * (tau - V))  # Eq. 21 for the free hinges
        return ddth, Lk * (ca.mtimes(M, ddth) - (tau - V))

    def impact(self, M, dtheta, lock, solve):
        """The generalized velocities just after a plastic impact of the perfect locks
        marked in ``lock`` (1: held, 0: free), from those just before (positions unchanged).

        Over the impact the smooth torques give no impulse, so Eq. 21 integrated over it
        reads M (dtheta+ - dtheta-) = L iota with L dtheta+ = 0 (L = diag(lock), iota the
        impulsive torques): dtheta+ minimizes (1/2) (u - dtheta-)^T M (u - dtheta-) over u
        with L u = 0 (Gauss's principle of least constraint). With F = I - L its free rows
        give F M F u = F M dtheta-, i.e.

            dtheta+ = F (F M F + L)^-1 F M dtheta-

        (F M F + L is symmetric positive definite; the locked rows are exactly 0; a lock
        already held changes nothing). The simulator's numeric form is
        :func:`ccl_opt.simulation.events.lock_impact` (the same velocities, tested)."""
        Fr = 1 - lock
        A = ca.diag(Fr) @ M @ ca.diag(Fr) + ca.diag(lock)
        return Fr * solve(A, Fr * ca.mtimes(M, dtheta))

    def end_rows(self, array, stop: str) -> list[SwitchRow]:
        """``end``: s0 theta_1 = 0, the latch of hinge 1 that ends a ``latch1`` run."""
        if stop != "latch1":
            return []
        a = np.zeros(2 * array.n)
        a[0] = math.copysign(1.0, array.stowed_angles_rad[0])
        return [SwitchRow(a, 0.0, "end", 0, 0)]

    def hinge_rows(self, array, stop: str) -> list[SwitchRow]:
        """Per hinge: ``lock`` (pen = -sg theta_i crossing 0 upward engages a perfect lock;
        not hinge 1's in a ``latch1`` run, which ends it), or for a stop ``pen`` (contact
        and separation) and, with stop damping, ``force`` (kL pen + cL dpen/dt = 0, where
        the stop force's clamp at 0 switches)."""
        n = array.n
        rows = []
        for i, h in enumerate(array.hinges):
            sg = math.copysign(1.0, h.stowed_angle_rad)
            if h.latch_lock:
                if i == 0 and stop == "latch1":
                    continue
                a = np.zeros(2 * n)
                a[i] = -sg
                rows.append(SwitchRow(a, 0.0, "lock", i, 0))
                continue
            if not h.has_stop:
                continue
            a = np.zeros(2 * n)
            a[i] = -sg
            rows.append(SwitchRow(a, 0.0, "pen", i, 0))
            if h.latch_damping_Nms_per_rad > 0:
                a = np.zeros(2 * n)
                a[i], a[n + i] = -sg * h.latch_stiffness_Nm_per_rad, -sg * h.latch_damping_Nms_per_rad
                rows.append(SwitchRow(a, 0.0, "force", i, 0))
        return rows


#: the latch model of every hinge
LATCH = LatchModel()
