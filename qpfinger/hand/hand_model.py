"""Pinocchio model of the hand: M, h, g and Jacobians per finger, computed once per tick.

Joints are addressed BY NAME: pinocchio may number the joints of a URDF in another order than
MuJoCo (and than the project's ff, mf, rf, th order), so the model keeps index maps from the
project's 16-vectors to pinocchio's q and v.

Dynamics convention (fixed palm): M(q) qdd + h(q, v) = tau + sum_c J_c^T f_c, with
h = C(q, v) v + g(q) and the armature added to the diagonal of M.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin

from qpfinger.exceptions import InputError, ModelError, require_finite
from qpfinger.geometry import cross3, skew
from qpfinger.hand.hand_description import HandDescription
from qpfinger.types import FINGERS, FingerKinematics, FingerLimits, FloatArray

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def _finite16(name: str, x: FloatArray) -> FloatArray:
    arr = np.asarray(x, dtype=float)
    if arr.shape != (16,) or not np.isfinite(arr).all():
        return require_finite(name, x, (16,))  # raises with the precise message
    return arr


class HandModel:
    """The controller's model of the hand.

    Usage per tick::

        model.update(q, v)                  # once: all terms for all fingers
        kin = model.finger_kinematics("index", point_E)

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
        self._finger_v = {f: self.idx_v[self.description.finger_slice(f)] for f in FINGERS}
        self.q_min = self.model.lowerPositionLimit[self.idx_q].copy()
        self.q_max = self.model.upperPositionLimit[self.idx_q].copy()
        self.tau_max = self.model.effortLimit[self.idx_v].copy()
        self.v_max = self.model.velocityLimit[self.idx_v].copy()
        self._q = pin.neutral(self.model)
        self._v = np.zeros(self.model.nv)
        self._zero_a = np.zeros(self.model.nv)
        self._M = np.zeros((self.model.nv, self.model.nv))
        self._lower = np.tril_indices(self.model.nv, -1)
        self._finger_block = {f: np.ix_(self._finger_v[f], self._finger_v[f]) for f in FINGERS}
        self._finger_q = {f: self.idx_q[self.description.finger_slice(f)] for f in FINGERS}
        self._g = np.zeros(self.model.nv)
        self._h = np.zeros(self.model.nv)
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
        """Compute, once per tick, everything the fingers need at (q, v).

        Args:
            q: 16 joint positions [rad] in the project's order.
            v: 16 joint velocities [rad/s].

        Raises:
            InputError: wrong length or non-finite values.
        """
        q = _finite16("q", q)
        v = _finite16("v", v)
        m, d = self.model, self.data
        self._q[self.idx_q] = q
        self._v[self.idx_v] = v
        pin.crba(m, d, self._q)  # fills the upper triangle
        self._M[:] = d.M
        self._M[self._lower] = self._M.T[self._lower]
        self._h[:] = pin.nonLinearEffects(m, d, self._q, self._v)
        self._g[:] = pin.computeGeneralizedGravity(m, d, self._q)
        # first-order kinematics with zero acceleration: data.a holds the drift dJ v
        pin.forwardKinematics(m, d, self._q, self._v, self._zero_a)
        pin.computeJointJacobians(m, d, self._q)
        pin.updateFramePlacements(m, d)

    # -- per finger --------------------------------------------------------------------
    def _check_finger(self, finger: str) -> None:
        self.description.finger(finger)

    def tip_pose(self, finger: str) -> tuple[FloatArray, FloatArray]:
        """Position [m] and rotation of the tip frame {E} in {W} at the last update."""
        self._check_finger(finger)
        oMf = self.data.oMf[self.tip_frame_id[finger]]
        return oMf.translation.copy(), oMf.rotation.copy()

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
        self._check_finger(finger)
        point = np.zeros(3) if point_E is None else np.asarray(point_E, dtype=float)
        if point.shape != (3,) or not np.isfinite(point).all():
            point = require_finite("point_E", point_E, (3,))
        fid = self.tip_frame_id[finger]
        m, d = self.model, self.data
        cols = self._finger_v[finger]
        J6 = pin.getFrameJacobian(m, d, fid, _LWA)[:, cols]
        oMf = d.oMf[fid]
        R = oMf.rotation.copy()
        r = R @ point
        J_w = J6[3:]
        J_v = J6[:3] - skew(r) @ J_w
        acc = pin.getFrameClassicalAcceleration(m, d, fid, _LWA)
        vel = pin.getFrameVelocity(m, d, fid, _LWA)
        w = vel.angular
        alpha = acc.angular
        w_r = cross3(w, r)
        dJv_v = acc.linear + cross3(alpha, r) + cross3(w, w_r)
        return FingerKinematics(
            finger=finger,
            q=self._q[self._finger_q[finger]],
            v=self._v[cols],
            M=self._M[self._finger_block[finger]],
            h=self._h[cols].copy(),
            g=self._g[cols].copy(),
            p_tip=oMf.translation.copy(),
            R_WE=R,
            point_E=point,
            p_point=oMf.translation + r,
            J_v=J_v,
            J_w=J_w,
            dJv_v=dJv_v,
            dJw_v=alpha.copy(),
        )

    def limits(self, finger: str) -> FingerLimits:
        """Torque [N m], position [rad] and velocity [rad/s] limits of a finger's joints."""
        s = self.description.finger_slice(finger)
        return FingerLimits(
            self.tau_max[s].copy(), self.q_min[s].copy(), self.q_max[s].copy(), self.v_max[s].copy()
        )

    # -- whole hand (parity checks, runner) --------------------------------------------
    def mass_matrix(self) -> FloatArray:
        """Full 16x16 M(q) in the project's order (armature included) at the last update."""
        return self._M[np.ix_(self.idx_v, self.idx_v)].copy()

    def gravity_torques(self) -> FloatArray:
        """g(q) [N m] in the project's order at the last update."""
        return self._g[self.idx_v].copy()

    def nonlinear_torques(self) -> FloatArray:
        """h(q, v) = C v + g [N m] in the project's order at the last update."""
        return self._h[self.idx_v].copy()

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
