"""The n-DOF model of a yoke plus panels as CasADi symbolic functions (Eqs. 1-29).

The model knows no numbers of a particular array and no solver. Every physical
quantity, including the design variables the sizing NLP differentiates with respect to
(cable stiffness, pulley radii, pretension), is a symbolic *parameter* collected in one
vector ``p`` whose layout is described by :class:`ParamLayout`. A model is built once per
number of bodies ``n`` and reused for every array of that size.

Functions (all ``casadi.Function`` with named inputs and outputs, see :class:`Model`):

* ``mass_matrix``   (theta, p) -> M                 Eq. 22
* ``bias``          (theta, dtheta, p) -> V         Eq. 23
* ``spring_torque`` (theta, p) -> tau_s             Eq. 28
* ``ccl``           (theta, dtheta, p) -> dF, tau_c, async_angle   Eq. 29
* ``rhs``           (x, p) -> xdot                  Eq. 21 with Eqs. 26-29
* ``energy``        (x, p) -> T, U                  Eqs. 17-18 plus the cable and latch-stop energy
* ``strands``       (x, p) -> T_plus, T_minus        strand tensions under the cable law
* ``friction``      (x, p) -> F, tau_f               Coulomb capacity and smoothed friction torque
* ``latch``         (x, p) -> tau_L, pen             latch-stop torque and penetration per hinge
* ``power_nc``      (x, p) -> P_nc                   power of every non-conservative force

Beyond the paper, all optional and off for an array that does not set them (the force
laws are objects of :mod:`ccl_opt.laws`: the cable laws and the latch model):

* **Cable law** (``build_model(n, cable_law)``, a name of :data:`ccl_opt.laws.CABLE_LAWS`). ``"linear"`` is Eq. 29 as the paper
  writes it: strand tensions T0 + dF and T0 - dF, whatever their sign. ``"tension_only"``:
  a strand never pushes, T+- = max(0, T0 +- dF) (dF includes the cable damping); the CCL
  torques are ra (T+ - T-) at hinge i and rb (T+ - T-) at hinge i+1, which is Eq. 29's
  2 ra dF while both strands are taut. Cable energy per strand (1/(2k)) max(0, T0 +- k s)^2
  (s = rb a the elastic stretch), less the constant T0^2/k so that both laws read the
  same energy while taut. ``"smooth"`` (for the sizing NLP, whose derivatives need a
  smooth law): the tension-only law with max(0, -T) replaced by the softplus
  w log(1 + exp(-T/w)) of width w = SMOOTH_WIDTH_REL T0 + SMOOTH_WIDTH_MIN_N; each strand
  tension is then above the exact one by at most w ln 2 (at T = 0), so the CCL force
  T+ - T- within w ln 2 of the tension-only law's, and the gap falls as w exp(-|T|/w)
  away from the kink (``tests/test_physics.py``).
* **Friction** (smoothed Coulomb, width ``wf`` rad/s): at hinge i the capacity
  F_i = tauf_i + sum over the CCL pulleys at hinge i of mu_j r_bear (T+_j + T-_j) (the
  bearing carries the radial load of its two strands), and the torque
  tau_f,i = -F_i w_i / sqrt(w_i^2 + wf^2), w_i = dtheta_i: |tau_f,i - (-F_i sign w_i)| <= F_i
  and the two agree to F_i wf^2 / (2 w^2) for |w| >> wf.
* **Latch stop** at theta_i = 0 (stiffness ``kL`` N*m/rad, damping ``cL`` N*m*s/rad, off
  with kL = 0): with the penetration pen_i = -sign(theta_i(0)) theta_i past the deployed
  angle, the stop pushes back with f_i = max(0, kL pen_i + cL dpen_i/dt) while pen_i > 0
  (a Kelvin-Voigt stop that never pulls, as MuJoCo's soft joint limits); energy (kL/2) pen_i^2.
* **Perfect lock** (parameter ``lock``, per hinge 0 or 1, set by the simulator when the
  hinge locks at theta_i = 0): a locked hinge is held, ddtheta_i = 0. With the lock mask
  L = diag(lock) and F = I - L, Eq. 21 becomes (F M F + L) ddtheta = F (tau - V), i.e.
  M_ff ddtheta_f = (tau - V)_f for the free hinges, and the holding torque is
  lambda = L (M ddtheta - (tau - V)) (the ``latch`` Function adds it to tau_L and reports
  it, oriented as the stop force, in f_L: > 0 against overtravel, < 0 when the lock pulls).
  It does no work (dtheta_i = 0 while locked). The plastic impact when a lock engages is
  ``impact`` (:meth:`ccl_opt.laws.LatchModel.impact`), applied by the sizing NLP.

``power_nc`` is the power of every force that is not the gradient of U (dampers, RHDA,
friction, the strand damping, the stop damping and clamp): tau . dtheta + dU/dt. The
energy balance E(t) - E(0) = int P_nc dt then holds exactly for the continuous system.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from ccl_opt.array import Array
from ccl_opt.laws import CABLE_LAWS, LATCH, SMOOTH_WIDTH_MIN_N, SMOOTH_WIDTH_REL, eq29  # noqa: F401 (re-exported)
from ccl_opt.laws import cable_law as cable_law_of


class ParamLayout:
    """Names and positions of the entries of the parameter vector ``p`` for n bodies.

    Per body (n each): ``m`` kg, ``J`` kg*m^2, ``l`` m, ``e`` m.
    Per hinge (n each): ``ks`` N*m/rad, ``theta0`` rad (Eq. 28 neutral angle),
    ``theta_stow`` rad (theta_i(0)), ``ch`` N*m*s/rad (hinge damping).
    Per CCL (n-1 each): ``kc`` N/m, ``ra`` m (pulley at hinge i), ``rb`` m (pulley at
    hinge i+1), ``T0`` N (pretension), ``cc`` N*s/m (cable damping).
    RHDA (1 each): ``tauA`` N*m, ``cA`` N*m*s/rad.
    Appended after those, so that their positions are unchanged: per hinge ``tauf``
    N*m (constant friction), ``kL`` N*m/rad and ``cL`` N*m*s/rad (latch stop), ``cmode``
    (the stop's contact mode: -1 decided by the state, pen > 0, the default; 0 out of
    contact, 1 in contact: set by the simulator between located transitions, so that no
    integrator stage sees the jump of the damped stop force at contact); per CCL
    ``mu`` (bearing friction coefficient), ``rba``/``rbb`` m (bearing radius of the pulley
    at hinge i / i+1); ``wf`` rad/s (1 each, the friction smoothing width); per hinge
    ``lock`` (1: the hinge is held by its perfect lock, 0: free; set by the simulator at
    each lock event, 0 at release).
    """

    BODY = ("m", "J", "l", "e")
    HINGE = ("ks", "theta0", "theta_stow", "ch")
    CCL = ("kc", "ra", "rb", "T0", "cc")
    RHDA = ("tauA", "cA")
    HINGE2 = ("tauf", "kL", "cL", "cmode")
    CCL2 = ("mu", "rba", "rbb")
    GLOBAL = ("wf",)
    HINGE3 = ("lock",)

    def __init__(self, n: int):
        if n < 2:
            raise ValueError(f"ParamLayout: field 'n' = {n} must be >= 2")
        self.n = n
        self.slices: dict[str, slice] = {}
        pos = 0
        for names, size in ((self.BODY, n), (self.HINGE, n), (self.CCL, n - 1), (self.RHDA, 1),
                            (self.HINGE2, n), (self.CCL2, n - 1), (self.GLOBAL, 1),
                            (self.HINGE3, n)):
            for name in names:
                self.slices[name] = slice(pos, pos + size)
                pos += size
        self.size = pos

    def split(self, p):
        """Dict of named pieces of a parameter vector (numeric or symbolic)."""
        return {k: p[s] for k, s in self.slices.items()}

    def pack(self, array: Array) -> np.ndarray:
        """Numeric parameter vector of an :class:`~ccl_opt.array.Array`."""
        if array.n != self.n:
            raise ValueError(f"ParamLayout.pack: array has n = {array.n}; this layout is for n = {self.n}")
        p = np.zeros(self.size)
        vals = {
            "m": [b.mass_kg for b in array.bodies],
            "J": [b.inertia_kgm2 for b in array.bodies],
            "l": [b.length_m for b in array.bodies],
            "e": [b.com_m for b in array.bodies],
            "ks": [h.stiffness_Nm_per_rad for h in array.hinges],
            "theta0": [h.neutral_angle_rad for h in array.hinges],
            "theta_stow": [h.stowed_angle_rad for h in array.hinges],
            "ch": [h.damping_Nms_per_rad for h in array.hinges],
            "kc": [c.stiffness_N_per_m for c in array.ccls],
            "ra": [c.radius_a_m for c in array.ccls],
            "rb": [c.radius_b_m for c in array.ccls],
            "T0": [c.pretension_N for c in array.ccls],
            "cc": [c.damping_Ns_per_m for c in array.ccls],
            "tauA": [array.rhda.torque_Nm],
            "cA": [array.rhda.damping_Nms_per_rad],
            "tauf": [h.friction_torque_Nm for h in array.hinges],
            "kL": [h.latch_stiffness_Nm_per_rad for h in array.hinges],
            "cL": [h.latch_damping_Nms_per_rad for h in array.hinges],
            "cmode": [-1.0] * self.n,
            "mu": [c.bearing_friction for c in array.ccls],
            "rba": [c.bearing_radius_a_m for c in array.ccls],
            "rbb": [c.bearing_radius_b_m for c in array.ccls],
            "wf": [array.friction_width_rad_s],
            "lock": [0.0] * self.n,
        }
        for k, v in vals.items():
            p[self.slices[k]] = v
        return p


def ldl_solve(M, b):
    """Solve M x = b for a small symmetric positive definite SX matrix by an explicit
    LDL^T factorization (no pivoting; M(theta) of Eq. 22 is SPD for positive masses)."""
    n = M.shape[0]
    L = [[None] * n for _ in range(n)]
    d = [None] * n
    for j in range(n):
        s = M[j, j]
        for k in range(j):
            s = s - L[j][k] * L[j][k] * d[k]
        d[j] = s
        for i in range(j + 1, n):
            s = M[i, j]
            for k in range(j):
                s = s - L[i][k] * L[j][k] * d[k]
            L[i][j] = s / d[j]
    y = [None] * n
    for i in range(n):
        s = b[i]
        for k in range(i):
            s = s - L[i][k] * y[k]
        y[i] = s
    x = [None] * n
    for i in reversed(range(n)):
        s = y[i] / d[i]
        for k in range(i + 1, n):
            s = s - L[k][i] * x[k]
        x[i] = s
    return ca.vertcat(*x)


def _relative_trig(theta, n):
    """cos(alpha_j - alpha_k) and sin(alpha_j - alpha_k) for j < k (alpha of Eq. 11).

    Computed from cos/sin of the absolute angles alpha_j by the angle-difference
    identities: 2n transcendental calls instead of n(n-1), the dominant cost of the
    right-hand side in compiled code. Identical in exact arithmetic.
    """
    alpha = [ca.sum1(theta[: i + 1]) for i in range(n)]
    c = [ca.cos(a) for a in alpha]
    s = [ca.sin(a) for a in alpha]
    cos_jk = {(j, k): c[j] * c[k] + s[j] * s[k] for k in range(n) for j in range(k)}
    sin_jk = {(j, k): s[j] * c[k] - c[j] * s[k] for k in range(n) for j in range(k)}
    return cos_jk, sin_jk


def _pair_coefficients(P, n):
    """C_jk = sum_{i >= k} m_i g_ij g_ik for j < k: the coefficient of cos(alpha_j - alpha_k)
    in Eq. 22 and of sin(alpha_j - alpha_k) in Eq. 23, with the sum over bodies i done once.
    By Eq. 12, g_ij = l_j (j < i) and g_kk = e_k, so C_jk = l_j (m_k e_k + l_k sum_{i>k} m_i)."""
    C = {}
    for k in range(1, n):
        outer = 0
        for i in range(k + 1, n):
            outer = outer + P["m"][i]
        ck = P["m"][k] * P["e"][k] + P["l"][k] * outer
        for j in range(k):
            C[(j, k)] = P["l"][j] * ck
    return C


def mass_matrix_expr(theta, P, n):
    """M(theta) by Eq. 22, with s_uj of Eq. 24 and alpha_i of Eq. 11.

    The triple sums of Eq. 22 are regrouped (exactly) so that each body sum is done once:
    M_uv = D_max(u,v) + sum_{j<k} (s_uk s_vj + s_uj s_vk) C_jk cos(alpha_j - alpha_k),
    D_w = sum_{i} sum_{j=w}^{i} m_i g_ij^2 + sum_{i>=w} J_i,
    and the weighted pair sum is evaluated with suffix sums (O(n^2) additions).
    """
    cos_jk, _ = _relative_trig(theta, n)
    C = _pair_coefficients(P, n)
    Pc = {jk: C[jk] * cos_jk[jk] for jk in C}  # shared nodes
    # D_w = sum_{j>=w} (sum_{i>=j} m_i g_ij^2 + J_j): the first and third sums of Eq. 22,
    # which depend on u, v only through w = max(u, v); built as suffix sums.
    E = []
    for j in range(n):
        outer = 0
        for i in range(j + 1, n):
            outer = outer + P["m"][i]
        E.append(P["m"][j] * P["e"][j] ** 2 + P["l"][j] ** 2 * outer + P["J"][j])
    D = [None] * n
    acc = 0
    for w in reversed(range(n)):
        acc = acc + E[w]
        D[w] = acc
    # S(a, b) = sum_{j>=a, k>=b, j<k} C_jk cos(alpha_j - alpha_k) by suffix sums; for u <= v
    # the weights of Eq. 22 give M_uv = D_v + S(v, v) + S(u, v).
    row_suffix = {}
    for j in range(n):
        acc = 0
        for k in reversed(range(j + 1, n)):
            acc = acc + Pc[(j, k)]
            row_suffix[(j, k)] = acc
    S = {}
    for b in range(n):
        acc = 0
        for a in reversed(range(n)):
            c0 = max(b, a + 1)
            if c0 < n:
                acc = acc + row_suffix[(a, c0)]
            S[(a, b)] = acc
    M = ca.SX.zeros(n, n)
    for u in range(n):
        for v in range(u, n):
            val = D[v] + S[(v, v)] + S[(u, v)]
            M[u, v] = val
            M[v, u] = val
    return M


def bias_expr(theta, dtheta, P, n):
    """V(theta, dtheta) by Eq. 23 (centrifugal and Coriolis terms), regrouped as in
    :func:`mass_matrix_expr`. With Q_jk = C_jk sin(alpha_j - alpha_k), the bracket of
    Eq. 23 is -(da_j^2 - da_k^2) for u <= j, -da_j^2 for j < u <= k, and 0 for u > k
    (s_uj of Eq. 24), so
    V_u = -sum_{u<=j<k} Q_jk (da_j^2 - da_k^2) - sum_{j<u<=k} Q_jk da_j^2."""
    _, sin_jk = _relative_trig(theta, n)
    C = _pair_coefficients(P, n)
    da = [ca.sum1(dtheta[: i + 1]) for i in range(n)]
    da2 = [d * d for d in da]
    Q = {jk: C[jk] * sin_jk[jk] for jk in C}
    A = {(j, k): Q[(j, k)] * (da2[j] - da2[k]) for (j, k) in Q}
    B = {(j, k): Q[(j, k)] * da2[j] for (j, k) in Q}
    V = []
    for u in range(n):
        val = 0
        for (j, k) in Q:
            if u <= j:
                val = val - A[(j, k)]
            elif u <= k:
                val = val - B[(j, k)]
        V.append(val)
    return ca.vertcat(*V)


def spring_torque_expr(theta, P):
    """tau_s = k_s (theta_0 - theta), Eq. 28."""
    return P["ks"] * (P["theta0"] - theta)


def check_cable_law(cable_law: str) -> str:
    """The name of a registered cable law (:data:`ccl_opt.laws.CABLE_LAWS`), or ValueError."""
    return cable_law_of(cable_law).name


def ccl_expr(theta, dtheta, P, n, cable_law: str = "linear"):
    """CCL tension changes, joint torques and asynchronous angles: Eq. 29
    (:func:`ccl_opt.laws.eq29`) with the CCL force T+ - T- of the cable law at both
    pulleys, tau_{i,i} = ra_i (T+ - T-) and tau_{i+1,i} = rb_i (T+ - T-) (2 ra_i dF_i and
    2 rb_i dF_i while both strands are taut)."""
    asyn, _, dF = eq29(theta, dtheta, P)
    net = cable_law_of(cable_law).net(dF, P)
    tau = ca.vertcat(P["ra"] * net, 0) + ca.vertcat(0, P["rb"] * net)
    return dF, tau, asyn


def friction_expr(dtheta, Tp, Tm, P, n):
    """(F, tau_f): the Coulomb capacity per hinge, F_i = tauf_i + mu r_bear (T+ + T-) of
    every CCL pulley at hinge i, and the smoothed Coulomb torque
    tau_f,i = -F_i dtheta_i / sqrt(dtheta_i^2 + wf^2) (see the module docstring)."""
    load = Tp + Tm
    Fa = P["mu"] * P["rba"] * load  # CCL i's pulley at hinge i
    Fb = P["mu"] * P["rbb"] * load  # CCL i's pulley at hinge i+1
    F = P["tauf"] + ca.vertcat(Fa, 0) + ca.vertcat(0, Fb)
    tau_f = -F * dtheta / ca.sqrt(dtheta**2 + P["wf"] ** 2)
    return F, tau_f


@dataclass(frozen=True)
class Model:
    """CasADi Functions of the n-DOF model. Build with :func:`build_model` (cached)."""

    n: int
    layout: ParamLayout
    mass_matrix: ca.Function
    bias: ca.Function
    spring_torque: ca.Function
    ccl: ca.Function
    rhs: ca.Function
    energy: ca.Function
    hinge_torque: ca.Function
    strands: ca.Function
    friction: ca.Function
    latch: ca.Function
    power_nc: ca.Function
    impact: ca.Function
    cable_law: str = "linear"

    @property
    def nx(self) -> int:
        return 2 * self.n


@lru_cache(maxsize=None)
def build_model(n: int, cable_law: str = "linear", contact: bool = True, friction: bool | None = None,
                lock: bool = False) -> Model:
    """Build (once per n, cable law and contact flag) the named CasADi Functions of the
    n-DOF model.

    ``cable_law``: ``"linear"`` (Eq. 29 as written; the default here, so the sizing NLP and
    every paper reproduction keep it) or ``"tension_only"`` (module docstring).
    ``contact=False`` leaves the friction and latch-stop torques out of the right-hand side
    (for a sizing NLP that models neither: they are zero there, but their expressions made
    each derivative of the NLP's trajectory 5x as expensive); the parameter layout is the
    same. ``friction`` (default: as ``contact``) keeps the friction torques on their own:
    ``contact=False, friction=True`` is the sizing NLP's model of an array with friction
    (bearing friction grows with the pretension, so T0 enters the deployment). ``lock``:
    the perfect locks' mask in Eq. 21 (module docstring; with or without ``contact``); without it
    the ``lock`` parameters are ignored, and the default path pays nothing for them."""
    if friction is None:
        friction = contact
    law = cable_law_of(cable_law)
    lay = ParamLayout(n)
    th = ca.SX.sym("theta", n)
    dth = ca.SX.sym("dtheta", n)
    p = ca.SX.sym("p", lay.size)
    P = lay.split(p)
    M = mass_matrix_expr(th, P, n)
    V = bias_expr(th, dth, P, n)  # shares the trig nodes of M (same SX expressions)
    tau_s = spring_torque_expr(th, P)
    dF, tau_c, asyn = ccl_expr(th, dth, P, n, cable_law)
    Tp, Tm = law.strands(dF, P)
    F_fr, tau_f = friction_expr(dth, Tp, Tm, P, n)
    tau_L, pen, f_L = LATCH.torque(th, dth, P)
    # Eq. 26-27 plus the optional dampers: hinge viscous damping and the RHDA at hinge 1
    tau_d = -P["ch"] * dth
    tau_A = P["tauA"] - P["cA"] * dth[0]
    if not friction:
        tau_f = ca.SX.zeros(n)
    if not contact:
        tau_L = ca.SX.zeros(n)
    tau = tau_s + tau_c + tau_d + ca.vertcat(tau_A, ca.SX.zeros(n - 1)) + tau_f + tau_L
    if lock:  # perfect locks (module docstring): rows and columns of locked hinges out
        ddth, lam = LATCH.hold(M, tau, V, P, ldl_solve)  # Eq. 21 for the free hinges, the locks' torque
        sgn = ca.sign(P["theta_stow"])
        tau_L = tau_L + lam
        f_L = f_L + sgn * lam
    else:
        ddth = ldl_solve(M, tau - V)  # Eq. 21
    x = ca.vertcat(th, dth)
    # the plastic impact of the perfect locks set in P["lock"] (the latch model's)
    impact = ca.vertcat(th, LATCH.impact(M, dth, P["lock"], ldl_solve))
    T = 0.5 * ca.dot(dth, ca.mtimes(M, dth))
    U_s = 0.5 * ca.sum1(P["ks"] * (P["theta0"] - th) ** 2)  # Eq. 18
    stretch = P["ra"] * th[: n - 1] + P["rb"] * th[1:]
    U = U_s + law.energy(stretch, P) + LATCH.energy(pen, P)
    # power of every force that is not -grad U: tau . dtheta + dU/dt
    P_nc = ca.dot(tau, dth) + ca.dot(ca.gradient(U, th), dth)
    return Model(
        n=n,
        layout=lay,
        mass_matrix=ca.Function("mass_matrix", [th, p], [M], ["theta", "p"], ["M"]),
        bias=ca.Function("bias", [th, dth, p], [V], ["theta", "dtheta", "p"], ["V"]),
        spring_torque=ca.Function("spring_torque", [th, p], [tau_s], ["theta", "p"], ["tau_s"]),
        ccl=ca.Function(
            "ccl", [th, dth, p], [dF, tau_c, asyn], ["theta", "dtheta", "p"], ["dF", "tau_c", "async_angle"]
        ),
        rhs=ca.Function("rhs", [x, p], [ca.vertcat(dth, ddth)], ["x", "p"], ["xdot"]),
        energy=ca.Function("energy", [x, p], [T, U], ["x", "p"], ["T", "U"]),
        hinge_torque=ca.Function(
            "hinge_torque", [x, p], [tau, tau_s, tau_c], ["x", "p"], ["tau", "tau_s", "tau_c"]
        ),
        strands=ca.Function("strands", [x, p], [Tp, Tm], ["x", "p"], ["T_plus", "T_minus"]),
        friction=ca.Function("friction", [x, p], [F_fr, tau_f], ["x", "p"], ["F", "tau_f"]),
        latch=ca.Function("latch", [x, p], [tau_L, pen, f_L], ["x", "p"], ["tau_L", "pen", "f_L"]),
        power_nc=ca.Function("power_nc", [x, p], [P_nc], ["x", "p"], ["P_nc"]),
        impact=ca.Function("impact", [x, p], [impact], ["x", "p"], ["x_plus"]),
        cable_law=cable_law,
    )
