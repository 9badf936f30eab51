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
  f_k = G_k^-1 counts_k, so that a calibrated sensor gives Newtons; with a ``force_map`` (a
  fitted calibration, :class:`~qpfinger.tactile.taxel_force_map.TaxelForceMap`) each active
  taxel's share is its polynomial f_k = W_k phi(counts_k / scale). A map that gives a
  non-finite share for a frame makes the estimate invalid ("calibration gave a non-finite
  force"), never NaN.
* The pseudo-force sums the ACTIVE taxels only: the readings of the untouched ones are their
  offset, drift and noise (about 16 counts in all for 30 taxels at the default settings),
  which would tilt a light contact's force by several degrees; the kernel tails they drop are
  parallel to the force and do not change its direction.

Then f_E = sum_k R_Ek f_k, f_C = R_EC^T f_E and f_W = R_WE R_EC f_C = R_WE f_E. An all-zero
frame, a frame with too little signal or too few active taxels, or a frame with a saturated
reading gives ``valid = False`` with finite values (the pad centre, its normal, zero force),
never NaN.

The per-frame arithmetic is one compiled kernel (:func:`_estimate_kernel`, one pass over the
taxels); the validation, the invalid reasons and the returned objects stay in Python.
"""

from __future__ import annotations

import math

import numpy as np

from qpfinger.exceptions import InputError, UnknownNameError
from qpfinger.geometry import tangent_basis
from qpfinger.jit import kernel
from qpfinger.tactile.taxel_force_map import TaxelForceMap, monomials_into, n_features
from qpfinger.tactile.taxel_layout import TaxelLayout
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
        force_map: a fitted calibration's per-taxel map to Newtons (instead of ``gains``).

    Raises:
        InputError: bad gains, thresholds, or a force map of another finger or taxel count;
            both ``gains`` and ``force_map``.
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
        force_map: TaxelForceMap | None = None,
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
        # per taxel k: [p_k | n_k | x_k | R_Ek row-major | b_k], the kernel's one geometry
        # table (b_k = 1 on the array's boundary)
        self.boundary = layout.boundary()
        self._geom = np.ascontiguousarray(
            np.hstack(
                [
                    layout.positions,
                    layout.normals,
                    layout.rotations[:, :, 0],
                    layout.rotations.reshape(n, 9),
                    self.boundary[:, None].astype(float),
                ]
            ),
            dtype=np.float64,
        )
        # inverse gains: (n, 3) per axis, (n, 9) row-major 3x3 matrices, (0, 3) otherwise
        self._inv_gain: FloatArray = np.zeros((0, 3))
        self._gain_code = _RAW
        self._scale = 1.0
        self._gain_mode = "raw"
        self._map_w: FloatArray = np.zeros((0, 3, 1))
        self._map_degree = 0
        self._map_inv_scale = 1.0
        self._phi = np.empty(1)
        self.force_map = force_map
        if gains is not None and force_map is not None:
            raise InputError("give calibration gains or a force map, not both")
        if gains is not None:
            self._set_gains(gains)
        if force_map is not None:
            self._set_force_map(force_map)
        surf = layout.surface
        self._capsule = (
            (surf.radius, surf.half_length, surf.centre_z) if surf is not None else (1.0, 0.0, 0.0)
        )
        self._full_scale = math.inf if self.full_scale is None else self.full_scale
        self._out = np.empty(_OUT_SIZE)
        c, nrm = layout.pad_centre()
        self._pad_c = c
        hint = layout.rotations[:, :, 0].mean(axis=0)
        pad_R = np.empty(9)
        n0, n1, n2 = (float(v) for v in nrm)
        h0, h1, h2 = (float(v) for v in hint)
        _frame_into(n0, n1, n2, h0, h1, h2, pad_R, 0)
        self._pad_R = pad_R.reshape(3, 3)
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
            self._inv_gain = np.ascontiguousarray(1.0 / g)
            self._gain_code = _DIAG
            self._gain_mode = "diag"
        elif g.shape == (n, 3, 3):
            if np.any(np.abs(np.linalg.det(g)) < 1e-12):
                raise InputError("calibration gain matrices must be invertible")
            self._inv_gain = np.ascontiguousarray(np.linalg.inv(g).reshape(n, 9))
            self._gain_code = _MATRIX
            self._gain_mode = "matrix"
        else:
            raise InputError(
                f"calibration gains must be a scalar, ({n}, 3) or ({n}, 3, 3), got {g.shape}"
            )

    def _set_force_map(self, force_map: TaxelForceMap) -> None:
        if not isinstance(force_map, TaxelForceMap):
            raise InputError(f"force_map must be a TaxelForceMap, got {type(force_map).__name__}")
        if force_map.finger != self.finger:
            raise InputError(
                f"force map of finger {force_map.finger!r} given to the estimator of "
                f"{self.finger!r}"
            )
        if force_map.n_taxels != self.n_taxels:
            raise InputError(
                f"force map of {force_map.n_taxels} taxels given to an estimator of {self.n_taxels}"
            )
        self._map_w = force_map.weights
        self._map_degree = force_map.degree
        self._map_inv_scale = 1.0 / force_map.scale
        self._phi = np.empty(n_features(force_map.degree))
        self._gain_code = _MAP
        self._gain_mode = "map"

    @property
    def in_newtons(self) -> bool:
        """Whether the estimates are in Newtons (gains or a force map), not raw counts."""
        return self._gain_mode != "raw"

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
        if not counts.flags.c_contiguous:
            counts = np.ascontiguousarray(counts)
        R = R_WE if isinstance(R_WE, np.ndarray) else np.asarray(R_WE, dtype=float)
        if R.shape != (3, 3):
            raise InputError(f"R_WE must be a finite (3, 3) rotation, got shape {R.shape}")
        if R.dtype != np.float64 or not R.flags.c_contiguous:
            R = np.ascontiguousarray(R, dtype=np.float64)
        radius, half_length, centre_z = self._capsule
        status, n_active, total = _estimate_kernel(
            counts,
            self._geom,
            self._gain_code,
            self._inv_gain,
            self._scale,
            R,
            self._thr2,
            self._full_scale,
            self.min_active_taxels,
            self.min_total_signal,
            self.project_to_surface,
            radius,
            half_length,
            centre_z,
            self._map_w,
            self._map_degree,
            self._map_inv_scale,
            self._phi,
            self._out,
        )
        if status != _VALID:
            if status == _NOT_FINITE:  # NaN or Inf counts propagate to the total signal
                self.check_frame(frame)  # raises, naming the taxels
                return self._invalid(R, n_active, 0.0, "saturated")  # finite but overflowing
            if status == _BAD_ROTATION:
                raise InputError("R_WE must be a finite (3, 3) rotation, got NaN or Inf")
            return self._invalid(R, n_active, total, _REASONS[status])
        self.last_reason = ""
        out = self._out.copy()  # the buffer is reused: the estimate owns a fresh copy
        return ContactEstimate(
            valid=True,
            position_E=out[0:3],
            R_EC=out[3:12].reshape(3, 3),
            force_C=out[12:15],
            force_W=out[15:18],
            normal_W=out[18:21],
            active_taxels=n_active,
            total_signal=total,
            in_newtons=self.in_newtons,
            edge_share=float(out[21]),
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
            in_newtons=self.in_newtons,
        )


# gain modes of the kernel
_RAW, _DIAG, _MATRIX, _MAP = 0, 1, 2, 3
# kernel status codes; the invalid reasons of the codes that return an estimate
_VALID, _NOT_FINITE, _BAD_ROTATION, _SATURATED, _LITTLE_SIGNAL, _NO_NORMAL, _MAP_NOT_FINITE = range(
    7
)
_REASONS = {
    _SATURATED: "saturated",
    _LITTLE_SIGNAL: "too little signal",
    _NO_NORMAL: "no mean normal",
    _MAP_NOT_FINITE: "calibration gave a non-finite force",
}
# output buffer: c (3), R_EC row-major (9), force_C (3), force_W (3), normal_W (3),
# edge_share (1)
_OUT_SIZE = 22


@kernel
def _frame_into(
    n0: float, n1: float, n2: float, h0: float, h1: float, h2: float, out: FloatArray, at: int
) -> None:
    """Write the rotation with columns (o, t, n), row-major, into ``out[at:at + 9]``: the
    tangent basis of the unit n with o along the hint h
    (:func:`~qpfinger.geometry.tangent_basis`)."""
    o, t = tangent_basis((n0, n1, n2), (h0, h1, h2))
    out[at + 0], out[at + 1], out[at + 2] = o[0], t[0], n0
    out[at + 3], out[at + 4], out[at + 5] = o[1], t[1], n1
    out[at + 6], out[at + 7], out[at + 8] = o[2], t[2], n2


@kernel
def _estimate_kernel(
    counts: FloatArray,
    geom: FloatArray,
    gain_code: int,
    inv_gain: FloatArray,
    scale: float,
    R_WE: FloatArray,
    thr2: float,
    full_scale: float,
    min_active: int,
    min_total: float,
    project: bool,
    radius: float,
    half_length: float,
    centre_z: float,
    map_w: FloatArray,
    map_degree: int,
    map_inv_scale: float,
    phi: FloatArray,
    out: FloatArray,
) -> tuple[int, int, float]:
    """The arithmetic of :meth:`ContactEstimator.estimate` on one frame.

    Inputs, for the n taxels k:

    * ``counts[k]``: reading in {k} [counts]; ``geom[k]`` = [p_k | n_k | x_k | R_Ek row-major |
      b_k]: position [m], normal z_k and x axis of the taxel in {E}, the rotation R_Ek, and
      b_k = 1 for a taxel on the array's boundary (0 inside).
    * ``gain_code``: 0 raw counts (f_k = counts_k; a scalar gain is applied through
      ``scale`` only), 1 per-axis ``inv_gain[k, i]`` = 1/g_ki (f_ki = counts_ki / g_ki),
      2 matrices ``inv_gain[k]`` = G_k^-1 row-major (f_k = G_k^-1 counts_k) [N/count],
      3 a force map: f_k = ``map_w[k]`` phi(counts_k ``map_inv_scale``), phi the monomials of
      degree <= ``map_degree`` (:func:`~qpfinger.tactile.taxel_force_map.monomials_into`,
      into the work buffer ``phi``), for the active taxels only.
    * ``scale``: factor of the force and total signal (1/g of a scalar gain, else 1).
    * ``R_WE`` (3, 3); ``thr2``: squared activity threshold [counts^2]; ``full_scale``
      [counts] (inf: no saturation check); ``min_active`` [-], ``min_total`` [counts];
      ``project`` with the capsule (``radius``, ``half_length``, ``centre_z``) [m].

    The maths (a_k = 1 when ||counts_k||^2 > thr2, else 0):

    * weights w_k = a_k ||f_k|| (counts, or N with gains), W = sum_k w_k; raw total signal
      sum_k a_k ||counts_k|| [counts] (W itself without per-taxel gains); edge share
      sum_k b_k w_k / W [-].
    * centroid c = sum_k w_k p_k / W [m]; mean normal n = sum_k w_k n_k / ||.|| [-];
      tangent hint h = sum_k w_k x_k (the weighted mean x axis, made orthogonal to n:
      R_EC = (o, t, n), o = (h - (h.n) n)/||.||, t = n x o).
    * with ``project``: c moves to the closest capsule point and n becomes the capsule's
      normal there, when that is within 60 deg of the mean normal.
    * force sum f_E = scale sum_k a_k R_Ek f_k in {E} (counts, or N); force_C = R_EC^T f_E,
      force_W = R_WE f_E, normal_W = R_WE n.

    Returns:
        (status, number of active taxels, total signal W scale). Status 0: valid, ``out``
        holds c, R_EC (row-major), force_C, force_W, normal_W, edge share; 1: W not finite
        (NaN or Inf counts, or an overflow; total 0); 2: R_WE not finite; 3: a |count| >=
        full_scale; 4: fewer than ``min_active`` active taxels or a raw total below ``min_total``;
        5: the weighted normals cancel; 6: the force map gave a non-finite share for an
        active taxel (finite counts). ``out`` is left unchanged unless valid.
    """
    n = counts.shape[0]
    n_active = 0
    W = 0.0
    raw_total = 0.0
    peak = 0.0  # max |count|
    map_bad = False
    nf = map_w.shape[2]
    sx = sy = sz = nx = ny = nz = ox = oy = oz = 0.0
    fx = fy = fz = 0.0
    edge = 0.0
    for k in range(n):
        c0, c1, c2 = counts[k, 0], counts[k, 1], counts[k, 2]
        raw2 = c0 * c0 + c1 * c1 + c2 * c2
        a = 0.0  # a NaN reading is inactive (and makes W NaN below)
        if raw2 > thr2:
            a = 1.0
            n_active += 1
        peak = max(peak, abs(c0), abs(c1), abs(c2))
        if gain_code == 3:
            if a == 0.0:  # not evaluated; NaN or Inf counts still make W NaN
                f0, f1, f2 = 0.0 * c0, 0.0 * c1, 0.0 * c2
            else:
                monomials_into(
                    c0 * map_inv_scale, c1 * map_inv_scale, c2 * map_inv_scale, map_degree, phi
                )
                f0 = f1 = f2 = 0.0
                for j in range(nf):
                    f0 += map_w[k, 0, j] * phi[j]
                    f1 += map_w[k, 1, j] * phi[j]
                    f2 += map_w[k, 2, j] * phi[j]
                # a non-finite share, or one whose norm overflows (finite counts only: NaN
                # or Inf counts are the frame's fault, reported below)
                if not math.isfinite(f0 * f0 + f1 * f1 + f2 * f2) and math.isfinite(raw2):
                    map_bad = True
                    f0 = f1 = f2 = 0.0
        elif gain_code == 1:
            f0 = c0 * inv_gain[k, 0]
            f1 = c1 * inv_gain[k, 1]
            f2 = c2 * inv_gain[k, 2]
        elif gain_code == 2:
            g = inv_gain[k]
            f0 = g[0] * c0 + g[1] * c1 + g[2] * c2
            f1 = g[3] * c0 + g[4] * c1 + g[5] * c2
            f2 = g[6] * c0 + g[7] * c1 + g[8] * c2
        else:
            f0, f1, f2 = c0, c1, c2
        w = a * math.sqrt(f0 * f0 + f1 * f1 + f2 * f2)  # NaN for NaN counts, active or not
        W += w
        raw_total += a * math.sqrt(raw2)
        if a == 0.0:
            continue
        p = geom[k]
        sx += w * p[0]
        sy += w * p[1]
        sz += w * p[2]
        nx += w * p[3]
        ny += w * p[4]
        nz += w * p[5]
        ox += w * p[6]
        oy += w * p[7]
        oz += w * p[8]
        fx += p[9] * f0 + p[10] * f1 + p[11] * f2
        fy += p[12] * f0 + p[13] * f1 + p[14] * f2
        fz += p[15] * f0 + p[16] * f1 + p[17] * f2
        edge += w * p[18]
    if not math.isfinite(W):
        return 1, n_active, 0.0
    r_sum = 0.0
    for i in range(3):
        r_sum += R_WE[i, 0] + R_WE[i, 1] + R_WE[i, 2]
    if not math.isfinite(r_sum):
        return 2, n_active, 0.0
    if map_bad:
        return 6, n_active, 0.0
    total = W * scale
    if peak >= full_scale:
        return 3, n_active, total
    if n_active < min_active or raw_total < min_total:
        return 4, n_active, total
    nn = math.sqrt(nx * nx + ny * ny + nz * nz)
    if nn < 1e-9 * W:  # opposite taxels cancel: no usable normal
        return 5, n_active, total
    inv = 1.0 / W
    cx, cy, cz = sx * inv, sy * inv, sz * inv
    n0, n1, n2 = nx / nn, ny / nn, nz / nn
    if project:  # closest point of the capsule: a + r (c - a)/|c - a|, a on the axis segment
        ax = centre_z + min(max(cz - centre_z, -half_length), half_length)
        dz = cz - ax
        d = math.sqrt(cx * cx + cy * cy + dz * dz)
        if d < 1e-12:  # on the axis: the palmar normal +x
            cx, cy, cz = radius, 0.0, ax
            m0, m1, m2 = 1.0, 0.0, 0.0
        else:
            m0, m1, m2 = cx / d, cy / d, dz / d
            cx, cy, cz = radius * m0, radius * m1, ax + radius * m2
        if m0 * n0 + m1 * n1 + m2 * n2 > 0.5:  # the skin's normal at c (else keep the mean)
            n0, n1, n2 = m0, m1, m2
    out[0], out[1], out[2] = cx, cy, cz
    _frame_into(n0, n1, n2, ox, oy, oz, out, 3)
    fx, fy, fz = scale * fx, scale * fy, scale * fz
    for i in range(3):  # force_C = R_EC^T f_E (row i of R_EC^T: column i of R_EC)
        out[12 + i] = out[3 + i] * fx + out[6 + i] * fy + out[9 + i] * fz
    for i in range(3):
        r0, r1, r2 = R_WE[i, 0], R_WE[i, 1], R_WE[i, 2]
        out[15 + i] = r0 * fx + r1 * fy + r2 * fz
        out[18 + i] = r0 * out[5] + r1 * out[8] + r2 * out[11]
    out[21] = edge * inv
    return 0, n_active, total
