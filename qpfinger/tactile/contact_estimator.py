"""Contact frame and pseudo-force from one tactile frame (paper, "Contact Pose" and "Contact
pseudo-force estimation"), with the corrections of the design notes.

For taxel k with pose (p_k, R_Ek) in {E} (normal n_k = z_k) and reading f_k (in {k}; counts, or
Newtons after calibration gains), the paper computes

    Delta_k = ||f_k||,   [c, phi_c] = sum_k Delta_k u_k / Delta,   Delta = (sum_k Delta_k)/n_tx
    f_C = R(phi_c)^T sum_k R(phi_k) f_k.

Where and why this implementation departs from it:

* Normalisation by the SUM of the weights, W = sum_k Delta_k: the paper divides by the mean
  weight, which scales the position by n_tx (30x too far from the tip frame's origin).
* Orientation from the weighted mean NORMAL, n = sum_k Delta_k n_k / ||.||, not from averaged
  roll-pitch-yaw angles: angles do not average (they wrap at +-pi, and a mean of rpy is not
  the rpy of a mean rotation). {C} = (o, t, n) with o the weighted mean of the taxels' x_k
  made orthogonal to n (Gram-Schmidt: the projection of the mean rotation back onto SO(3)
  that keeps n), t = n x o.
* Activity threshold: only taxels whose reading norm exceeds ``activity_threshold`` counts
  take part (Delta_k = 0 otherwise). Without it the noise and drift of the 25-odd untouched
  taxels pull the centroid towards the middle of the pad.
* Projection onto the skin (``project_to_surface``, default on, needs the layout's capsule):
  the weighted mean of points on a curved surface lies beneath it (by about sigma^2 / 2r);
  c is moved to the closest point of the fingertip capsule, and n becomes the capsule's normal
  there. On the cylinder the two normals coincide (the centroid's offset from the axis is
  r times the mean normal); where the curvature changes (cylinder to tip dome) the mean of
  the few taxel normals around the contact is off by up to 6 deg, the skin normal at c by
  (error of c)/r. The mean normal is kept (and used without a surface) when the two differ
  by more than 60 deg.
* Calibration: with ``gains`` (the taxels' counts per Newton) the readings are converted first,
  f_k = G_k^-1 counts_k, so that a calibrated sensor gives Newtons.
* The pseudo-force sums the ACTIVE taxels only: the readings of the untouched ones are their
  offset, drift and noise (about 16 counts in all for 30 taxels at the default settings),
  which would tilt a light contact's force by several degrees; the kernel tails they drop are
  parallel to the force and do not change its direction.

Then f_E = sum_k R_Ek f_k (one 3 x 3n matrix product), f_C = R_EC^T f_E and
f_W = R_WE R_EC f_C = R_WE f_E. An all-zero frame, a frame with too little signal or too few
active taxels, or a frame with a saturated reading gives ``valid = False`` with finite values
(the pad centre, its normal, zero force), never NaN.
"""

from __future__ import annotations

import math

import numpy as np

from qpfinger.exceptions import InputError, UnknownNameError
from qpfinger.tactile.taxel_layout import CapsuleSurface, TaxelLayout
from qpfinger.tactile.xela_sensor import XelaSensor
from qpfinger.types import FINGERS, ContactEstimate, FloatArray, TactileFrame


class ContactEstimator:
    """Estimates the contact frame {C} and the (pseudo-)force from one fingertip's frame.

    Args:
        layout: the fingertip's taxel layout.
        gains: calibration, None for raw counts (the paper's pseudo-force), or the taxels'
            sensitivity [counts/N]: a scalar, an (n, 3) array of per-axis gains, or (n, 3, 3)
            matrices G_k with counts_k = G_k f_k (:meth:`XelaSensor.calibration_gains`).
        activity_threshold: a taxel is active when ||counts_k|| exceeds this [counts].
            Default 15: 2.5x the typical norm (6 counts) of the noise and residual offset of
            an untouched taxel at the default sensor settings, 15 mN at the nominal gain.
        min_active_taxels: fewer active taxels give ``valid = False`` [-]. Default 2.
        min_total_signal: a smaller sum of the active taxels' ||counts_k|| gives
            ``valid = False`` [counts]. Default 50 (50 mN at the nominal gain).
        full_scale: a reading with any |count| >= this is saturated and gives
            ``valid = False`` [counts]; None disables the check. Default 5000, the sensor's.
        project_to_surface: move c onto the fingertip capsule and take the capsule's normal
            there (needs ``layout.surface``); False gives the paper's centroid and mean normal.

    Raises:
        InputError: bad gains or thresholds.
    """

    def __init__(
        self,
        layout: TaxelLayout,
        gains: float | FloatArray | None = None,
        activity_threshold: float = 15.0,
        min_active_taxels: int = 2,
        min_total_signal: float = 50.0,
        full_scale: float | None = 5000.0,
        project_to_surface: bool = True,
    ) -> None:
        self.layout = layout
        self.finger = layout.finger
        n = layout.n_taxels
        self.n_taxels = n
        if not (activity_threshold >= 0 and min_total_signal >= 0 and min_active_taxels >= 1):
            raise InputError(
                "activity_threshold and min_total_signal must be >= 0 [counts] and "
                "min_active_taxels >= 1"
            )
        if full_scale is not None and not full_scale > 0:
            raise InputError(f"full_scale must be > 0 [counts] or None, got {full_scale}")
        self.activity_threshold = float(activity_threshold)
        self._thr2 = self.activity_threshold**2
        self._shape = (n, 3)
        self.min_active_taxels = int(min_active_taxels)
        self.min_total_signal = float(min_total_signal)
        self.full_scale = None if full_scale is None else float(full_scale)
        self.project_to_surface = bool(project_to_surface and layout.surface is not None)
        self._surface = layout.surface
        self._P = np.ascontiguousarray(layout.positions)
        self._N = np.ascontiguousarray(layout.normals)
        self._X = np.ascontiguousarray(layout.rotations[:, :, 0])
        # [p_k | n_k | x_k] stacked: one product gives the three weighted sums
        self._PNX = np.ascontiguousarray(np.hstack([self._P, self._N, self._X]))
        # sum_k R_Ek f_k = R_flat @ vec(f): R_flat[:, 3k:3k+3] = R_Ek
        self._R_flat = np.ascontiguousarray(layout.rotations.transpose(1, 0, 2).reshape(3, 3 * n))
        self._inv_gain: FloatArray | None = None
        self._scale = 1.0
        self._gain_mode = "raw"
        if gains is not None:
            self._set_gains(gains)
        c, nrm = layout.pad_centre()
        self._pad_c = c
        self._pad_R = _frame(nrm, self._X.mean(axis=0))
        self._pad_n = self._pad_R[:, 2].copy()
        self.last_reason = ""
        """Why the last estimate was invalid ("" when it was valid)."""

    @classmethod
    def from_sensor(
        cls, sensor: XelaSensor, calibrated: bool = True, **kwargs: float | bool | None
    ) -> ContactEstimator:
        """An estimator matched to a sensor: its layout and full scale, and, with
        ``calibrated``, its gains (true matrices; ``gain_normal`` for a calibrated sensor), so
        that forces come out in Newtons. Without, readings stay raw counts."""
        s = sensor.settings
        gains: float | FloatArray | None = None
        if calibrated:
            gains = s.gain_normal if s.calibrated else sensor.calibration_gains()
        kwargs.setdefault("full_scale", s.full_scale)
        return cls(sensor.layout, gains, **kwargs)  # type: ignore[arg-type]

    def _set_gains(self, gains: float | FloatArray) -> None:
        n = self.n_taxels
        g = np.asarray(gains, dtype=float)
        if not np.all(np.isfinite(g)):
            raise InputError("calibration gains must be finite")
        if g.ndim == 0:
            if g <= 0:
                raise InputError(f"a scalar calibration gain must be > 0 [counts/N], got {g}")
            self._scale = 1.0 / float(g)  # same pose as raw counts: scale at the end
            self._gain_mode = "scalar"
        elif g.shape == (n, 3):
            if np.any(g <= 0):
                raise InputError("per-axis calibration gains must all be > 0 [counts/N]")
            self._inv_gain = 1.0 / g
            self._gain_mode = "diag"
        elif g.shape == (n, 3, 3):
            if np.any(np.abs(np.linalg.det(g)) < 1e-12):
                raise InputError("calibration gain matrices must be invertible")
            self._inv_gain = np.linalg.inv(g)
            self._gain_mode = "matrix"
        else:
            raise InputError(
                f"calibration gains must be a scalar, ({n}, 3) or ({n}, 3, 3), got {g.shape}"
            )

    def check_frame(self, frame: TactileFrame) -> FloatArray:
        """Validate a frame for this fingertip and return its counts as a float array.

        Raises:
            UnknownNameError: the frame's finger is not one of the fingers.
            InputError: not a TactileFrame, another finger, wrong shape, NaN or Inf counts.
        """
        if not isinstance(frame, TactileFrame):
            raise InputError(f"expected a TactileFrame, got {type(frame).__name__}")
        if frame.finger != self.finger:
            if frame.finger not in FINGERS:
                raise UnknownNameError("finger", frame.finger, FINGERS)
            raise InputError(
                f"frame of finger {frame.finger!r} given to the estimator of {self.finger!r}"
            )
        counts = np.asarray(frame.counts, dtype=float)
        if counts.shape != (self.n_taxels, 3):
            raise InputError(
                f"frame counts must have shape ({self.n_taxels}, 3) (taxel, axis "
                f"x/y/z), got {counts.shape}"
            )
        if not np.isfinite(counts).all():
            bad = sorted({int(k) for k in np.argwhere(~np.isfinite(counts))[:, 0]})
            raise InputError(f"frame counts of {self.finger} contain NaN or Inf (taxels {bad})")
        return counts

    def estimate(self, frame: TactileFrame, R_WE: FloatArray) -> ContactEstimate:
        """Contact frame and pseudo-force from one frame.

        Args:
            frame: the fingertip's tactile frame.
            R_WE: rotation of the fingertip frame {E} in {W} at the frame's time.

        Returns:
            The estimate: c and R_EC in {E}, force_C, force_W = R_WE R_EC force_C and
            normal_W = R_WE n (units: counts, or N with calibration gains), ``valid``.

        Raises:
            UnknownNameError, InputError: see :meth:`check_frame`; R_WE not a finite (3, 3).
        """
        # fast path of check_frame: one reduction detects NaN/Inf (they propagate to the sum)
        counts = frame.counts if isinstance(frame, TactileFrame) else None
        if (
            counts is None
            or frame.finger != self.finger
            or not isinstance(counts, np.ndarray)
            or counts.shape != self._shape
            or counts.dtype != np.float64
        ):
            counts = self.check_frame(frame)
        raw2 = np.einsum("ij,ij->i", counts, counts)
        R = R_WE if isinstance(R_WE, np.ndarray) else np.asarray(R_WE, dtype=float)
        if R.shape != (3, 3):
            raise InputError(f"R_WE must be a finite (3, 3) rotation, got shape {R.shape}")
        active = raw2 > self._thr2
        n_active = int(np.count_nonzero(active))
        raw = np.sqrt(raw2)
        if self._inv_gain is None:
            f = counts
            delta = raw
        else:
            f = (
                counts * self._inv_gain
                if self._gain_mode == "diag"
                else np.einsum("kij,kj->ki", self._inv_gain, counts)
            )
            delta = np.sqrt(np.einsum("ij,ij->i", f, f))
        w = delta * active
        W = float(w.sum())
        raw_total = W if self._inv_gain is None else float(raw @ active)
        if not math.isfinite(W):  # NaN or Inf counts propagate to W
            self.check_frame(frame)  # raises, naming the taxels
            return self._invalid(R, n_active, 0.0, "saturated")  # finite but overflowing
        Rl = R.tolist()
        if not math.isfinite(sum(Rl[0]) + sum(Rl[1]) + sum(Rl[2])):
            raise InputError("R_WE must be a finite (3, 3) rotation, got NaN or Inf")
        if (
            self.full_scale is not None
            and not float(raw2.max()) < self.full_scale**2
            and (float(np.abs(counts).max()) >= self.full_scale)
        ):
            return self._invalid(R, n_active, W * self._scale, "saturated")
        if n_active < self.min_active_taxels or raw_total < self.min_total_signal:
            return self._invalid(R, n_active, W * self._scale, "too little signal")
        sx, sy, sz, nx, ny, nz, ox, oy, oz = (w @ self._PNX).tolist()
        nn = math.sqrt(nx * nx + ny * ny + nz * nz)
        if nn < 1e-9 * W:  # opposite taxels cancel: no usable normal
            return self._invalid(R, n_active, W * self._scale, "no mean normal")
        inv = 1.0 / W
        c = (sx * inv, sy * inv, sz * inv)
        W *= self._scale
        n = (nx / nn, ny / nn, nz / nn)
        if self.project_to_surface and self._surface is not None:
            c, n_s = _closest_on_capsule(self._surface, c)
            if n_s[0] * n[0] + n_s[1] * n[1] + n_s[2] * n[2] > 0.5:
                n = n_s  # the skin's normal at c (a centroid far inside: keep the mean)
        R_EC = _frame(n, (ox, oy, oz))
        # f_E = sum over the active taxels of R_Ek f_k; then f_C = R_EC^T f_E, f_W = R_WE f_E
        f0, f1, f2 = (self._scale * (self._R_flat @ (f * active[:, None]).reshape(-1))).tolist()
        (o0, t0, n0), (o1, t1, n1), (o2, t2, n2) = R_EC.tolist()
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = Rl
        self.last_reason = ""
        return ContactEstimate(
            valid=True,
            position_E=np.array(c),
            R_EC=R_EC,
            force_C=np.array(
                (
                    o0 * f0 + o1 * f1 + o2 * f2,
                    t0 * f0 + t1 * f1 + t2 * f2,
                    n0 * f0 + n1 * f1 + n2 * f2,
                )
            ),
            force_W=np.array(
                (
                    r00 * f0 + r01 * f1 + r02 * f2,
                    r10 * f0 + r11 * f1 + r12 * f2,
                    r20 * f0 + r21 * f1 + r22 * f2,
                )
            ),
            normal_W=np.array(
                (
                    r00 * n0 + r01 * n1 + r02 * n2,
                    r10 * n0 + r11 * n1 + r12 * n2,
                    r20 * n0 + r21 * n1 + r22 * n2,
                )
            ),
            active_taxels=n_active,
            total_signal=W,
        )

    def _invalid(
        self, R_WE: FloatArray, n_active: int, total: float, reason: str
    ) -> ContactEstimate:
        self.last_reason = reason
        return ContactEstimate(
            valid=False,
            position_E=self._pad_c.copy(),
            R_EC=self._pad_R.copy(),
            force_C=np.zeros(3),
            force_W=np.zeros(3),
            normal_W=R_WE @ self._pad_n,
            active_taxels=n_active,
            total_signal=total,
        )


def _frame(
    n: tuple[float, float, float] | FloatArray, hint: tuple[float, float, float] | FloatArray
) -> FloatArray:
    """Columns (o, t, n): o = hint made orthogonal to the unit n (or any perpendicular)."""
    n0, n1, n2 = float(n[0]), float(n[1]), float(n[2])
    h0, h1, h2 = float(hint[0]), float(hint[1]), float(hint[2])
    d = h0 * n0 + h1 * n1 + h2 * n2
    o0, o1, o2 = h0 - d * n0, h1 - d * n1, h2 - d * n2
    no = math.sqrt(o0 * o0 + o1 * o1 + o2 * o2)
    if no < 1e-9:
        h0, h1, h2 = (1.0, 0.0, 0.0) if abs(n0) < 0.9 else (0.0, 1.0, 0.0)
        d = h0 * n0 + h1 * n1 + h2 * n2
        o0, o1, o2 = h0 - d * n0, h1 - d * n1, h2 - d * n2
        no = math.sqrt(o0 * o0 + o1 * o1 + o2 * o2)
    o0, o1, o2 = o0 / no, o1 / no, o2 / no
    t0, t1, t2 = n1 * o2 - n2 * o1, n2 * o0 - n0 * o2, n0 * o1 - n1 * o0
    return np.array([[o0, t0, n0], [o1, t1, n1], [o2, t2, n2]])


def _closest_on_capsule(
    surf: CapsuleSurface, p: tuple[float, float, float]
) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """Scalar :meth:`CapsuleSurface.closest_point` of one point (a few us faster)."""
    x, y, z = p
    zc = surf.centre_z
    a = zc + min(max(z - zc, -surf.half_length), surf.half_length)
    dz = z - a
    d = math.sqrt(x * x + y * y + dz * dz)
    if d < 1e-12:
        return (surf.radius, 0.0, a), (1.0, 0.0, 0.0)
    n = (x / d, y / d, dz / d)
    r = surf.radius
    return (r * n[0], r * n[1], a + r * n[2]), n
