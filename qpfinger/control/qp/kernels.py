"""Compiled rows of the shipped QP blocks, and the compiled assembly of a whole formulation.

Every task and constraint shipped with the project writes its rows through the kernels of
this module (one implementation): :func:`fill_rows` (tasks, equalities, inequalities) and
:func:`fill_bounds` (bounds) write one block, :func:`assemble_blocks` writes every shipped
block of a formulation and forms the cost in ONE compiled call. A block written in Python
against :class:`~qpfinger.control.qp.base.Task` / ``Constraint`` (no ``kernel_code``) is
filled by its own ``fill`` before that call, so formulations mix both freely.

The blocks (x = [qdd, lam, tau], nv joints; see each class for the physics):

=====================  ======================================================================
code                   rows written (M, v) or bounds (lo, hi)
=====================  ======================================================================
PIVOT                  [J_c, 0, 0],  -kd J_c v - dJ_c v - kp (p_c - p_c0)
ROTATION               [J_w, 0, 0],  k_theta theta r - k_w J_w v - dJ_w v + k_R e_R
NORMAL_FORCE           [0, n^T, 0],  f_n*
FORCE_DIRECTION        [0, T^T - s* n^T, 0],  0
DYNAMICS               [M, J_c^T, (-I, constant)],  -h
FRICTION_PYRAMID       [0, c_k o^T + s_k t^T - mu_in n^T, 0],  0   (mu_in = max(mu - margin, 0)
                       cos(pi/N))
NORMAL_FORCE_BOUNDS    [0, n^T, 0] <= f_max,  [0, -n^T, 0] <= -f_min
TORQUE_BOUNDS          -s tau_max <= tau <= s tau_max
JOINT_LIMITS           acceleration bounds over a horizon (see ``JointLimits``)
=====================  ======================================================================

The cost of the stacked task rows (A_c, b_c) with weights W is ``P = 2 A_c^T W A_c``,
``q = -2 A_c^T W b_c``, formed as ``P = (S A_c)^T (S A_c)``, ``q = (S A_c)^T (-S b_c)``
with S = sqrt(2 W).

The tick's numbers are the arrays of :class:`~qpfinger.control.qp.QPData`, its kinematics and
limits (:func:`tick_arrays`): one tuple for the kernels of one block, separate trailing
arguments for :func:`assemble_blocks` (numba types separate arrays faster than a tuple). The
kernels do not check bounds: :func:`tick_shapes_ok` checks every shape before they run.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt

from qpfinger.control.qp.problem_data import QPData
from qpfinger.jit import kernel
from qpfinger.types import FloatArray

# block codes (``kernel_code`` of the shipped classes)
NOOP = 0
PIVOT = 1
ROTATION = 2
NORMAL_FORCE = 3
FORCE_DIRECTION = 4
DYNAMICS = 5
FRICTION_PYRAMID = 6
NORMAL_FORCE_BOUNDS = 7
TORQUE_BOUNDS = 8
JOINT_LIMITS = 9

# where a block's rows go
KIND_TASK = 0
KIND_EQUALITY = 1
KIND_INEQUALITY = 2
KIND_BOUNDS = 3


Tick = tuple[Any, ...]
"""The tick's numbers, as :func:`tick_arrays` gives them."""


def tick_arrays(data: QPData) -> Tick:
    """The tick's numbers in the kernels' argument order (no copy).

    (M, h, J_c, J_w, dJ_c v, dJ_w v, q, v, p_c, R_WE, n, T, s*, r, p_c0, R_ref,
    tau_max, q_min, q_max, v_max, mu, f_n*, theta).
    """
    k = data.kinematics
    lim = data.limits
    return (
        k.M, k.h, k.J_v, k.J_w, k.dJv_v, k.dJw_v, k.q, k.v, k.p_point, k.R_WE,
        data.normal, data.tangents, data.direction_ratio, data.axis, data.anchor,
        data.orientation, lim.tau_max, lim.q_min, lim.q_max, lim.v_max,
        float(data.friction), float(data.normal_force), float(data.theta),
    )  # fmt: skip


@kernel
def orientation_error(R_ref: FloatArray, R: FloatArray) -> tuple[float, float, float]:
    """Rotation vector e (axis * angle, in {W}) of ``R_ref R^T``: R_ref = exp([e]) R [rad].

    Exact for angles below pi (angle = atan2(|vee|, (tr - 1)/2)); zero for equal rotations.
    """

    def e(a: int, b: int) -> float:  # (R_ref R^T)[a, b]
        return R_ref[a, 0] * R[b, 0] + R_ref[a, 1] * R[b, 1] + R_ref[a, 2] * R[b, 2]

    x = 0.5 * (e(2, 1) - e(1, 2))
    y = 0.5 * (e(0, 2) - e(2, 0))
    z = 0.5 * (e(1, 0) - e(0, 1))
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-12:
        return (0.0, 0.0, 0.0)
    c = 0.5 * (e(0, 0) + e(1, 1) + e(2, 2) - 1.0)
    k = math.atan2(s, c) / s
    return (k * x, k * y, k * z)


@kernel
def _larger(a: float, b: float) -> float:
    """Python's ``max(a, b)`` (b only when b > a: NaN in b keeps a)."""
    return b if b > a else a


@kernel
def _smaller(a: float, b: float) -> float:
    """Python's ``min(a, b)``."""
    return b if b < a else a


@kernel
def fill_rows(code: int, p: FloatArray, r: int, Mo: FloatArray, vo: FloatArray, tick: Tick) -> None:
    """Write the rows of block ``code`` (parameters ``p``) into rows ``r..`` of ``Mo``/``vo``.

    ``Mo`` is the (rows, nx) matrix (A_c, A or G) and ``vo`` the vector (b_c, b or h); the
    entries a block never writes keep their value (zero, or the constants its
    ``initialize`` wrote).
    """
    M, h, Jv, Jw, dJv, dJw, _, v, pc, R, n, T, s, axis, anchor, R_ref = tick[:16]
    mu, fn, theta = tick[20], tick[21], tick[22]
    nv = M.shape[0]
    if code == PIVOT:  # p = (kp, kd)
        kp, kd = p[0], p[1]
        for i in range(3):
            vc = 0.0
            for j in range(nv):
                Mo[r + i, j] = Jv[i, j]
                vc += Jv[i, j] * v[j]
            b = -kd * vc - dJv[i]
            if kp != 0.0:
                b = b - kp * (pc[i] - anchor[i])
            vo[r + i] = b
    elif code == ROTATION:  # p = (k_theta, k_omega, k_orientation)
        kt = p[0] * theta
        kw = p[1]
        kr = p[2]
        e0 = e1 = e2 = 0.0
        if kr != 0.0:
            e0, e1, e2 = orientation_error(R_ref, R)
        for i in range(3):
            w = 0.0
            for j in range(nv):
                Mo[r + i, j] = Jw[i, j]
                w += Jw[i, j] * v[j]
            b = kt * axis[i] - kw * w - dJw[i]
            if kr != 0.0:
                b = b + kr * (e0 if i == 0 else (e1 if i == 1 else e2))
            vo[r + i] = b
    elif code == NORMAL_FORCE:
        for k in range(3):
            Mo[r, nv + k] = n[k]
        vo[r] = fn
    elif code == FORCE_DIRECTION:
        for i in range(2):
            for k in range(3):
                Mo[r + i, nv + k] = T[k, i] - s[i] * n[k]
    elif code == DYNAMICS:
        for i in range(nv):
            for j in range(nv):
                Mo[r + i, j] = M[i, j]
            for k in range(3):
                Mo[r + i, nv + k] = Jv[k, i]
            vo[r + i] = -h[i]
    elif code == FRICTION_PYRAMID:  # p = (margin, cos(pi/N), N, c_0, s_0, c_1, s_1, ...)
        mu_in = _larger(mu - p[0], 0.0) * p[1]
        for f in range(int(p[2])):
            c, sn = p[3 + 2 * f], p[4 + 2 * f]
            for k in range(3):
                Mo[r + f, nv + k] = (c * T[k, 0] + sn * T[k, 1]) - mu_in * n[k]
    elif code == NORMAL_FORCE_BOUNDS:  # p = (min_fraction, max_fraction, min_force)
        f_min = _larger(p[0] * fn, p[2])
        f_max = _larger(p[1] * fn, f_min)
        for k in range(3):
            Mo[r, nv + k] = n[k]
            Mo[r + 1, nv + k] = -n[k]
        vo[r] = f_max
        vo[r + 1] = -f_min


@kernel
def fill_bounds(
    code: int, p: FloatArray, r: int, lo: FloatArray, hi: FloatArray, tick: Tick
) -> None:
    """Write the bounds of block ``code`` into ``lo[r:r + nv]`` and ``hi[r:r + nv]``."""
    q, v = tick[6], tick[7]
    tau_max, q_min, q_max, v_max = tick[16], tick[17], tick[18], tick[19]
    nv = q.shape[0]
    if code == TORQUE_BOUNDS:  # p = (fraction,)
        for i in range(nv):
            u = tau_max[i] * p[0]
            hi[r + i] = u
            lo[r + i] = -u
    elif code == JOINT_LIMITS:  # p = (horizon, max_acceleration)
        joint_acceleration_bounds(q, v, q_min, q_max, v_max, p[0], p[1], lo, hi, r)


@kernel
def joint_acceleration_bounds(
    q: FloatArray, v: FloatArray, q_min: FloatArray, q_max: FloatArray, v_max: FloatArray,
    dt: float, a: float, lo: FloatArray, hi: FloatArray, r: int,
) -> None:  # fmt: skip
    """The bounds of ``JointLimits`` into ``lo[r:r + nv]``, ``hi[r:r + nv]`` [rad/s^2]: over the
    horizon ``dt`` [s], qdd in [2 (q_min - q - v dt) / dt^2, 2 (q_max - q - v dt) / dt^2] and in
    [(-v_max - v) / dt, (v_max - v) / dt], intersected (the position interval when they are
    disjoint) and clipped to [-a, a]."""
    k = 2.0 / (dt * dt)
    k_dt = k * dt
    inv_dt = 1.0 / dt
    for i in range(q.shape[0]):
        pred = k * q[i] + k_dt * v[i]
        pos_lo = k * q_min[i] - pred
        pos_hi = k * q_max[i] - pred
        lower = _larger(pos_lo, -v_max[i] / dt - v[i] * inv_dt)
        upper = _smaller(pos_hi, v_max[i] / dt - v[i] * inv_dt)
        if lower > upper:  # disjoint position and velocity intervals: the position one
            lower, upper = pos_lo, pos_hi
        lo[r + i] = a if lower > a else (-a if lower < -a else lower)
        hi[r + i] = a if upper > a else (-a if upper < -a else upper)


@kernel
def tick_shapes_ok(tick: Tick, nv: int) -> bool:
    """True when every array of the tick has the shape the kernels index for ``nv`` joints
    (the kernels do not check bounds: a wrong shape must not reach them)."""
    M, h, Jv, Jw, dJv, dJw, q, v, pc, R, n, T, s, axis, anchor, R_ref = tick[:16]
    tau_max, q_min, q_max, v_max = tick[16], tick[17], tick[18], tick[19]
    ok = M.shape[0] == nv and M.shape[1] == nv and Jv.shape[0] == 3 and Jv.shape[1] == nv
    ok = ok and Jw.shape[0] == 3 and Jw.shape[1] == nv and T.shape[0] == 3 and T.shape[1] == 2
    ok = ok and R.shape[0] == 3 and R.shape[1] == 3 and R_ref.shape[0] == 3
    ok = ok and R_ref.shape[1] == 3 and s.shape[0] == 2
    # one by one, not in a loop: the arrays may differ in layout (a heterogeneous tuple)
    ok = ok and h.shape[0] == nv and q.shape[0] == nv and v.shape[0] == nv
    ok = ok and tau_max.shape[0] == nv and q_min.shape[0] == nv and q_max.shape[0] == nv
    ok = ok and v_max.shape[0] == nv and dJv.shape[0] == 3 and dJw.shape[0] == 3
    return (
        ok
        and pc.shape[0] == 3
        and n.shape[0] == 3
        and axis.shape[0] == 3
        and (anchor.shape[0] == 3)
    )


@kernel
def assemble_blocks(
    blocks: npt.NDArray[np.int64],
    params: FloatArray,
    A_c: FloatArray,
    b_c: FloatArray,
    A: FloatArray,
    b: FloatArray,
    G: FloatArray,
    g: FloatArray,
    lb: FloatArray,
    ub: FloatArray,
    sqrt_2w: FloatArray,
    P: FloatArray,
    qv: FloatArray,
    *tick: Any,
) -> bool:
    """Write every block of ``blocks`` (rows: code, kind, first row or variable) with its
    ``params`` row, then the cost ``P = (S A_c)^T (S A_c)``, ``q = (S A_c)^T (-S b_c)``
    (S = diag(sqrt(2 w))), skipping the zero entries of S A_c (the rows of a task touch a
    few variables). False, and nothing written, when an array of the tick has the wrong
    shape for the layout's nv = (nx - 3) / 2 joints.

    The tick's numbers come as separate trailing arguments (``*tick_arrays(data)``): numba
    types separate arrays about ten times faster than one tuple of them."""
    m, nx = A_c.shape
    if not tick_shapes_ok(tick, (nx - 3) // 2):
        return False
    for i in range(blocks.shape[0]):
        code, kind, r = blocks[i, 0], blocks[i, 1], blocks[i, 2]
        p = params[i]
        if kind == KIND_TASK:
            fill_rows(code, p, r, A_c, b_c, tick)
        elif kind == KIND_EQUALITY:
            fill_rows(code, p, r, A, b, tick)
        elif kind == KIND_INEQUALITY:
            fill_rows(code, p, r, G, g, tick)
        else:
            fill_bounds(code, p, r, lb, ub, tick)
    for j in range(nx):
        qv[j] = 0.0
        for k in range(nx):
            P[j, k] = 0.0
    for i in range(m):
        w = sqrt_2w[i]
        wb = -w * b_c[i]
        for j in range(nx):
            a = w * A_c[i, j]
            if a != 0.0:  # NaN too
                qv[j] += a * wb
                for k in range(j, nx):
                    P[j, k] += a * (w * A_c[i, k])
    for j in range(nx):
        for k in range(j + 1, nx):
            P[k, j] = P[j, k]
    return True


@kernel
def finite_and_bounded(store: FloatArray, lb: FloatArray, ub: FloatArray, bound: float) -> bool:
    """True when every entry of ``store`` is finite and at most ``bound`` in magnitude (the sum
    of squares bounds every entry; NaN and Inf propagate into it) and no bound is NaN."""
    acc = 0.0
    for i in range(store.shape[0]):
        acc += store[i] * store[i]
    if not acc <= bound * bound:
        return False
    for i in range(lb.shape[0]):  # noqa: SIM110 - numba compiles loops, not all(generator)
        if math.isnan(lb[i]) or math.isnan(ub[i]):
            return False
    return True
