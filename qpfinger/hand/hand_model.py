"""Pinocchio model of the hand: M, h, g and Jacobians per finger, computed once per tick.

Joints are addressed BY NAME: pinocchio may number the joints of a URDF in another order than
MuJoCo (and than the project's ff, mf, rf, th order), so the model keeps index maps from the
project's 16-vectors to pinocchio's q and v.

Dynamics convention (fixed palm): M(q) qdd + h(q, v) = tau + sum_c J_c^T f_c, with
h = C(q, v) v + g(q) and the armature added to the diagonal of M.

The fingers are independent kinematic chains on a fixed palm, so M is block diagonal and each
finger's M, h, g and Jacobians depend on its own 4 joints only. The per-finger terms come from
a 4-joint model of that finger (pinocchio's ``buildReducedModel`` with the other 12 joints
locked): the same numbers as the 16-joint model's blocks (tested to 1e-15), at a third of the
cost; so do the tip poses. The whole-hand quantities (:meth:`HandModel.mass_matrix`,
``gravity_torques``, ``nonlinear_torques``) come from the 16-joint model. Everything is computed
lazily: :meth:`HandModel.update` stores the state, and a finger's terms (or the whole hand's)
are computed at the first request after it, once.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from qpfinger.exceptions import InputError, ModelError, require_finite
from qpfinger.hand.hand_description import HandDescription
from qpfinger.jit import kernel
from qpfinger.types import FINGERS, FingerKinematics, FingerLimits, FloatArray

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def _finite16(name: str, x: FloatArray) -> FloatArray:
    arr = np.asarray(x, dtype=float)
    # one dot product instead of isfinite + all: NaN and Inf make the sum of squares fail
    if arr.shape != (16,) or not arr.dot(arr) < math.inf:
        return require_finite(name, x, (16,))  # raises with the precise message
    return arr


@kernel
def _point_terms(
    out: FloatArray, J6: FloatArray, acc: FloatArray, R: FloatArray, p: FloatArray, M: FloatArray,
    full_M: bool, nle: FloatArray, g: FloatArray, q: FloatArray, v: FloatArray,
    idx_q: npt.NDArray[np.int64], idx_v: npt.NDArray[np.int64], px: float, py: float, pz: float,
) -> None:  # fmt: skip
    """One tick's terms of a finger at the point p_E of its tip frame {E}, into ``out`` (the
    layout of :func:`_point_views`, joints in the project's order).

    From the tip frame's Jacobian ``J6`` = [J_o; J_w] (LOCAL_WORLD_ALIGNED), its classical
    acceleration at zero joint acceleration ``acc`` = [a_o; alpha] and its placement (``R`` =
    R_WE, ``p`` = p_tip), with r = R_WE p_E the lever from the tip origin to the point and
    w = J_w v:

        p_point = p_tip + r,   J_v = J_o - S(r) J_w   (the point's velocity v_o + w x r),
        dJ_v v = a_o + alpha x r + w x (w x r),   dJ_w v = alpha.

    M is made symmetric (its lower triangle from the upper one when pinocchio filled only
    that); q, v, M, h, g are gathered into the project's joint order.
    """
    n = idx_v.shape[0]
    for i in range(n):
        out[i] = q[idx_q[i]]
        out[n + i] = v[idx_v[i]]
    k = 2 * n
    for i in range(n):
        for j in range(n):
            a, b = idx_v[i], idx_v[j]
            out[k + i * n + j] = M[a, b] if (full_M or a <= b) else M[b, a]
    k += n * n
    for i in range(n):
        out[k + i] = nle[idx_v[i]]
        out[k + n + i] = g[idx_v[i]]
    k += 2 * n
    r0 = R[0, 0] * px + R[0, 1] * py + R[0, 2] * pz
    r1 = R[1, 0] * px + R[1, 1] * py + R[1, 2] * pz
    r2 = R[2, 0] * px + R[2, 1] * py + R[2, 2] * pz
    w0 = w1 = w2 = 0.0
    for j in range(n):
        c = idx_v[j]
        w0 += J6[3, c] * v[c]
        w1 += J6[4, c] * v[c]
        w2 += J6[5, c] * v[c]
    # p_tip, R_WE, p_point, point_E
    for i in range(3):
        out[k + i] = p[i]
        for j in range(3):
            out[k + 3 + 3 * i + j] = R[i, j]
    out[k + 12] = p[0] + r0
    out[k + 13] = p[1] + r1
    out[k + 14] = p[2] + r2
    out[k + 15] = px
    out[k + 16] = py
    out[k + 17] = pz
    # dJ_v v = a_o + alpha x r + w x (w x r);  dJ_w v = alpha
    al0, al1, al2 = acc[3], acc[4], acc[5]
    u0, u1, u2 = w1 * r2 - w2 * r1, w2 * r0 - w0 * r2, w0 * r1 - w1 * r0  # w x r
    out[k + 18] = acc[0] + (al1 * r2 - al2 * r1) + (w1 * u2 - w2 * u1)
    out[k + 19] = acc[1] + (al2 * r0 - al0 * r2) + (w2 * u0 - w0 * u2)
    out[k + 20] = acc[2] + (al0 * r1 - al1 * r0) + (w0 * u1 - w1 * u0)
    out[k + 21] = al0
    out[k + 22] = al1
    out[k + 23] = al2
    # J_v = J_o - S(r) J_w (row-major 3 x n), J_w
    k += 24
    for j in range(n):
        c = idx_v[j]
        jw0, jw1, jw2 = J6[3, c], J6[4, c], J6[5, c]
        out[k + j] = J6[0, c] - (r1 * jw2 - r2 * jw1)
        out[k + n + j] = J6[1, c] - (r2 * jw0 - r0 * jw2)
        out[k + 2 * n + j] = J6[2, c] - (r0 * jw1 - r1 * jw0)
        out[k + 3 * n + j] = jw0
        out[k + 4 * n + j] = jw1
        out[k + 5 * n + j] = jw2


def _point_views(buf: FloatArray, n: int) -> tuple[FloatArray, ...]:
    """(q, v, M, h, g, p_tip, R_WE, p_point, point_E, dJv_v, dJw_v, J_v, J_w) viewing ``buf``
    (the layout :func:`_point_terms` writes)."""
    k = 4 * n + n * n
    return (
        buf[0:n], buf[n : 2 * n], buf[2 * n : 2 * n + n * n].reshape(n, n),
        buf[2 * n + n * n : 3 * n + n * n], buf[3 * n + n * n : k], buf[k : k + 3],
        buf[k + 3 : k + 12].reshape(3, 3), buf[k + 12 : k + 15], buf[k + 15 : k + 18],
        buf[k + 18 : k + 21], buf[k + 21 : k + 24], buf[k + 24 : k + 24 + 3 * n].reshape(3, n),
        buf[k + 24 + 3 * n : k + 24 + 6 * n].reshape(3, n),
    )  # fmt: skip


class _FingerChain:
    """The 4-joint pinocchio model of one finger and its per-tick terms.

    Args:
        full: the 16-joint model (armature already set).
        finger_joints: the finger's joint names, in the project's order.
        tip_frame: name of the finger's tip frame {E}.
    """

    def __init__(self, full: pin.Model, finger_joints: list[str], tip_frame: str) -> None:
        keep = set(finger_joints)
        locked = [
            full.getJointId(full.names[j])
            for j in range(1, full.njoints)
            if full.names[j] not in keep
        ]
        # the locked joints' positions do not matter: no finger's chain passes through another
        model = pin.buildReducedModel(full, locked, pin.neutral(full))
        ids = [model.getJointId(n) for n in finger_joints]
        self.idx_q = np.array([model.joints[i].idx_q for i in ids])
        self.idx_v = np.array([model.joints[i].idx_v for i in ids])
        # the reduced model keeps the joints' armature; set it again by name to be explicit
        full_v = [full.joints[full.getJointId(n)].idx_v for n in finger_joints]
        model.armature[self.idx_v] = full.armature[full_v]
        self.tip = model.getFrameId(tip_frame)
        self.model = model
        self.data = model.createData()
        self.kinematics_size = 10 * model.nv + model.nv * model.nv + 24  # _point_terms
        self.q = np.zeros(model.nq)
        self.v = np.zeros(model.nv)
        self._lower = np.tril_indices(model.nv, -1)
        # pinocchio 3 fills only the upper triangle of M, pinocchio 4 all of it: probe once
        # (with the call compute() makes)
        pin.computeAllTerms(model, self.data, pin.randomConfiguration(model), np.zeros(model.nv))
        probe = self.data.M.copy()
        self.full_mass_matrix = bool(np.array_equal(probe, probe.T)) and bool(
            np.any(probe[self._lower] != 0.0)
        )
        # numpy views of the data's M, nle, g and of the tip frame's placement, taken once:
        # pinocchio writes into the same memory at every compute() (each attribute access
        # would build a new view, about 0.5 us)
        self.M, self.nle, self.g = self.data.M, self.data.nle, self.data.g
        placement = self.data.oMf[self.tip]  # a reference into data.oMf
        self.R_WE, self.p_tip = placement.rotation, placement.translation
        self.fresh = False

    def compute(self, q: FloatArray, v: FloatArray) -> None:
        """All first-order terms at (q, v) (the finger's 4 joints, project order)."""
        m, d = self.model, self.data
        self.q[self.idx_q] = q
        self.v[self.idx_v] = v
        # ONE pass for M (upper triangle or all of it, see full_mass_matrix), h = nle, g, the
        # joint Jacobians, placements, velocities and, at zero acceleration, the drift dJ v
        # in data.a: the same numbers as crba + nonLinearEffects + computeGeneralizedGravity
        # + forwardKinematics(q, v, 0) + computeJointJacobians (tested), in half the time
        pin.computeAllTerms(m, d, self.q, self.v)
        pin.updateFramePlacement(m, d, self.tip)
        self.fresh = True


class HandModel:
    """The controller's model of the hand.

    Usage per tick::

        model.update(q, v)                  # once: stores the state
        kin = model.finger_kinematics("index", point_E)   # that finger's terms, computed now

    Args:
        description: the hand description (default: the bundled Allegro + Xela hand).
        gravity: gravity in the palm frame [m/s^2] (the palm is fixed; default -z).
    """

    def __init__(
        self,
        description: HandDescription | None = None,
        gravity: FloatArray | None = None,
    ) -> None:
        self.description = description or HandDescription.load()
        urdf = Path(self.description.urdf_path)
        try:
            self.model = pin.buildModelFromUrdf(str(urdf))
        except Exception as exc:  # pinocchio raises plain ValueError/RuntimeError
            raise ModelError(f"pinocchio cannot parse the URDF {urdf}: {exc}") from exc
        self.model.armature[:] = self.description.armature
        if gravity is not None:
            self.model.gravity.linear = require_finite("gravity", gravity, (3,))
        self.data = self.model.createData()
        names = self.description.joint_names
        missing = [n for n in names if not self.model.existJointName(n)]
        if missing:
            raise ModelError(f"URDF {urdf} lacks the joints {missing}")
        ids = [self.model.getJointId(n) for n in names]
        self.idx_q = np.array([self.model.joints[i].idx_q for i in ids])
        self.idx_v = np.array([self.model.joints[i].idx_v for i in ids])
        self.tip_frame_id: dict[str, int] = {}
        for f in FINGERS:
            frame = self.description.fingers[f].tip_frame
            if not self.model.existFrame(frame):
                raise ModelError(f"URDF {urdf} has no tip frame {frame!r} for finger {f}")
            self.tip_frame_id[f] = self.model.getFrameId(frame)
        self.q_min = self.model.lowerPositionLimit[self.idx_q].copy()
        self.q_max = self.model.upperPositionLimit[self.idx_q].copy()
        self.tau_max = self.model.effortLimit[self.idx_v].copy()
        self.v_max = self.model.velocityLimit[self.idx_v].copy()
        self._q = pin.neutral(self.model)
        self._v = np.zeros(self.model.nv)
        self._M = np.zeros((self.model.nv, self.model.nv))
        self._lower = np.tril_indices(self.model.nv, -1)
        self._finger_s = {f: self.description.finger_slice(f) for f in FINGERS}
        self._chains = {
            f: _FingerChain(
                self.model,
                list(self.description.joint_names[self._finger_s[f]]),
                self.description.fingers[f].tip_frame,
            )
            for f in FINGERS
        }
        self._q16 = np.zeros(16)  # the state of the last update, project order
        self._v16 = np.zeros(16)
        self._hand_fresh = {"M": False, "h": False, "g": False}
        self.update(self.neutral(), np.zeros(16))

    @classmethod
    def load(cls, path: str | Path | None = None) -> HandModel:
        """Build the model of a hand description TOML (default: the bundled hand)."""
        return cls(HandDescription.load(path))

    # -- state -------------------------------------------------------------------------
    def neutral(self) -> FloatArray:
        """Mid-range configuration of the 16 joints [rad]."""
        return 0.5 * (self.q_min + self.q_max)

    def to_pinocchio(self, q: FloatArray) -> FloatArray:
        """Map a 16-vector in the project's joint order to pinocchio's q ordering."""
        out = np.zeros(self.model.nq)
        out[self.idx_q] = q
        return out

    def update(self, q: FloatArray, v: FloatArray) -> None:
        """Set the state (q, v) of this tick; the terms are computed when first asked for.

        Args:
            q: 16 joint positions [rad] in the project's order.
            v: 16 joint velocities [rad/s].

        Raises:
            InputError: wrong length or non-finite values.
        """
        self._q16[:] = _finite16("q", q)
        self._v16[:] = _finite16("v", v)
        for chain in self._chains.values():
            chain.fresh = False
        self._hand_fresh.update(M=False, h=False, g=False)

    def _hand_term(self, term: str) -> None:
        """Compute one whole-hand term ("M", "h" or "g") of the 16-joint model, once per update."""
        if self._hand_fresh[term]:
            return
        m, d = self.model, self.data
        self._q[self.idx_q] = self._q16
        if term == "M":
            pin.crba(m, d, self._q)  # fills the upper triangle
            self._M[:] = d.M
            self._M[self._lower] = self._M.T[self._lower]
        elif term == "h":
            self._v[self.idx_v] = self._v16
            pin.nonLinearEffects(m, d, self._q, self._v)
        else:
            pin.computeGeneralizedGravity(m, d, self._q)
        self._hand_fresh[term] = True

    def _chain(self, finger: str) -> _FingerChain:
        """The finger's 4-joint model, its terms computed at the last update."""
        chain = self._chains.get(finger)
        if chain is None:
            self.description.finger(finger)  # raises UnknownNameError listing the fingers
            raise AssertionError("unreachable")  # pragma: no cover
        if not chain.fresh:
            s = self._finger_s[finger]
            chain.compute(self._q16[s], self._v16[s])
        return chain

    # -- per finger --------------------------------------------------------------------
    def tip_pose(self, finger: str) -> tuple[FloatArray, FloatArray]:
        """Position [m] and rotation of the tip frame {E} in {W} at the last update."""
        chain = self._chain(finger)
        return chain.p_tip.copy(), chain.R_WE.copy()

    def finger_kinematics(self, finger: str, point_E: FloatArray | None = None) -> FingerKinematics:
        """The finger's M, h, g and Jacobians at the last :meth:`update`.

        With r = R_WE point_E the lever from the tip origin to the point, the point's linear
        Jacobian is J_v = J_o - S(r) J_w and its drift acceleration is
        dJ_v v = a_o + alpha x r + w x (w x r), where (a_o, alpha) is the tip frame's
        classical acceleration at zero joint acceleration.

        Args:
            finger: one of index, middle, ring, thumb.
            point_E: point in {E} [m] (default: the tip frame origin).
        """
        chain = self._chain(finger)
        if point_E is None:
            px = py = pz = 0.0
        elif type(point_E) is np.ndarray and point_E.dtype == np.float64 and point_E.shape == (3,):
            px, py, pz = point_E.tolist()  # the usual case
            if not abs(px) + abs(py) + abs(pz) < math.inf:  # NaN fails the comparison
                require_finite("point_E", point_E, (3,))  # raises with the precise message
        else:
            try:
                px, py, pz = (float(c) for c in point_E)
            except (TypeError, ValueError):
                px = py = pz = math.nan
            if not abs(px) + abs(py) + abs(pz) < math.inf:  # NaN fails the comparison
                require_finite("point_E", point_E, (3,))  # raises with the precise message
        m, d = chain.model, chain.data
        tip = chain.tip
        # fresh arrays from pinocchio, then every term copied into one fresh buffer: the
        # kinematics of this tick do not change at the next update
        J6 = pin.getFrameJacobian(m, d, tip, _LWA)
        acc = pin.getFrameClassicalAcceleration(m, d, tip, _LWA).vector
        buf = np.empty(chain.kinematics_size)
        _point_terms(buf, J6, acc, chain.R_WE, chain.p_tip, chain.M, chain.full_mass_matrix,
                     chain.nle, chain.g, chain.q, chain.v, chain.idx_q, chain.idx_v,
                     px, py, pz)  # fmt: skip
        q, v, M, h, g, p_tip, R_WE, p_point, p_E, dJv_v, dJw_v, J_v, J_w = _point_views(
            buf, len(chain.idx_v)
        )
        return FingerKinematics(finger, q, v, M, h, g, p_tip, R_WE, p_E, p_point, J_v, J_w,
                                dJv_v, dJw_v)  # fmt: skip

    def limits(self, finger: str) -> FingerLimits:
        """Torque [N m], position [rad] and velocity [rad/s] limits of a finger's joints."""
        s = self.description.finger_slice(finger)
        return FingerLimits(
            self.tau_max[s].copy(), self.q_min[s].copy(), self.q_max[s].copy(), self.v_max[s].copy()
        )

    # -- whole hand (parity checks, runner) --------------------------------------------
    def mass_matrix(self) -> FloatArray:
        """Full 16x16 M(q) in the project's order (armature included) at the last update."""
        self._hand_term("M")
        return self._M[np.ix_(self.idx_v, self.idx_v)].copy()

    def gravity_torques(self) -> FloatArray:
        """g(q) [N m] in the project's order at the last update."""
        self._hand_term("g")
        return self.data.g[self.idx_v].copy()

    def nonlinear_torques(self) -> FloatArray:
        """h(q, v) = C v + g [N m] in the project's order at the last update."""
        self._hand_term("h")
        return self.data.nle[self.idx_v].copy()

    def random_configuration(self, rng: np.random.Generator) -> FloatArray:
        """Uniformly random joint positions within the limits [rad]."""
        return rng.uniform(self.q_min, self.q_max)

    def check_configuration(self, q: FloatArray, name: str = "q") -> FloatArray:
        """Validate a 16-joint configuration (length, finite, within limits)."""
        arr = require_finite(name, q, (16,))
        if np.any(arr < self.q_min - 1e-9) or np.any(arr > self.q_max + 1e-9):
            bad = [
                f"{n}={x:.3f} not in [{lo:.3f}, {hi:.3f}]"
                for n, x, lo, hi in zip(
                    self.description.joint_names, arr, self.q_min, self.q_max, strict=True
                )
                if x < lo - 1e-9 or x > hi + 1e-9
            ]
            raise InputError(f"{name} is outside the joint limits: {'; '.join(bad)}")
        return arr
