"""Hand-crafted contact-stability features from a short window of tactile frames.

Each frame (30 taxels x 3 counts: x, y shear and z normal, in each taxel's frame {k}) is first
reduced to a few numbers (:meth:`FeatureExtractor.push`), kept in a ring buffer of the last
``window`` frames; the features are computed from that buffer, per tick, in numpy and plain
floats (no scikit-learn). With z_k the normal count of taxel k, p_k, n_k and R_Ek its position,
normal and rotation in {E}, a the activity threshold [counts] and s_0 the signal scale [counts]:

* w_k = max(z_k - a, 0), W = sum_k w_k: the taxels' load above the noise;
* S = sum_k z_k: the total normal signal;
* c = sum_k w_k p_k / W: the contact centroid in {E} [m] (the pad centre when W = 0);
* n = sum_k w_k n_k / ||.||: the contact normal in {E};
* F = sum_k R_Ek counts_k: the pseudo-force in {E}; F_n = F . n, F_t = F - F_n n;
* m = #{k : z_k > a}: the active taxels;
* rho = sqrt(sum_k w_k |p_k|^2 / W - |c|^2): the spread of the load about c [m].

A frame is in contact when W > ``min_contact_weight``. The features that need a contact
(ratio, motion, turns, high-frequency energy, spread change) are computed over the TRAILING
run of L frames in contact (the newest frames), and are 0 when L < 3, so that noise on an
empty pad never looks like motion and a contact that has just formed is judged on its own
frames, not on the empty ones before it. Slopes are ordinary least-squares slopes over the
frames' timestamps, so that a dropped frame does not distort them; "first" below is the first
frame of that run, "last" and "prev" the newest two frames.

The features (:data:`FEATURE_SCHEMA`), and why each tells slip or loss of contact:

0. ``log_signal`` = log(1 + S_last^+ / s_0): the load. Contact loss empties the pad; an
   unloading contact slides sooner (the friction bound mu F_n shrinks).
1. ``log_signal_min`` = log(1 + min_window S^+ / s_0): a drop-out anywhere in the window
   (bouncing, chattering contact while sliding over an edge).
2. ``contact_frames`` = L / N: how long the contact has lasted within the window (1: at least
   the whole window); a new contact is still settling, a vanished one is 0.
3. ``signal_rate`` = slope(S) / (mean S^+ + s_0) [1/s], clipped to +-20: a contact that is
   forming (impact, first millimetres) or being lost (retraction, unloading) changes its
   normal load fast; a stable press changes it slowly.
4. ``shear_ratio`` = |F_t| / (F_n^+ + s_0), last frame, clipped to [0, 3]: how close the load is
   to the friction cone |f_t| <= mu f_n. Sliding pins it at mu (in the sensor's uncalibrated
   units), a stable hold sits below.
5. ``shear_ratio_rate`` = slope of the shear ratio [1/s], clipped to +-30: a tangential load
   that grows towards the cone (incipient slip), or collapses when friction drops and the
   contact breaks loose.
6. ``centroid_speed`` = log(1 + |slope(c)| / 1 mm/s): a sliding contact that rolls or
   creeps across the pad moves its centroid; a sticking one keeps it (to the noise).
7. ``centroid_step`` = log(1 + |c_last - c_prev| / 0.1 mm): the last step of the centroid,
   the fastest cue of a contact that jumps (slides over an edge, breaks loose).
8. ``normal_turn`` = log(1 + angle(n_first, n_last) / 1 deg): the contact normal in {E}
   turns when the fingertip rolls or slides over a curved object.
9. ``force_turn`` = log(1 + angle(F_first, F_last) / 1 deg): the pseudo-force turns when
   friction saturates and its direction follows the sliding velocity instead of the command.
10. ``shear_hf`` = log(1 + 100 rms(second difference of F_t) / (mean S^+ + s_0)): the
    high-frequency energy of the shear: slip makes a tactile skin vibrate (stick-slip,
    texture); in the simulator it marks the jerks of breaking loose and of sticking again.
11. ``spread_change`` = log(1 + |rho_last - rho_first| / 0.1 mm): the contact patch grows,
    shrinks or splits (two contact points) when the contact moves, rolls onto an edge or
    loses its seat; a stable press keeps its footprint.
12. ``active_taxels`` = m / 10: a spread-out, well-seated contact excites several taxels; an
    edge or a vanishing contact few.

The schema has a name and version (:data:`FEATURE_SCHEMA_NAME`, :data:`FEATURE_SCHEMA_VERSION`);
a model file records them and :class:`~qpfinger.stability.classifier.StabilityClassifier`
refuses a model of another schema.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import asdict, dataclass
from itertools import islice
from operator import mul as _mul
from typing import Any

import numpy as np

from qpfinger.exceptions import ConfigError, InputError
from qpfinger.types import FloatArray

FEATURE_SCHEMA_NAME = "qpfinger-tactile-stability"
FEATURE_SCHEMA_VERSION = 1
FEATURE_SCHEMA: tuple[str, ...] = (
    "log_signal",
    "log_signal_min",
    "contact_frames",
    "signal_rate",
    "shear_ratio",
    "shear_ratio_rate",
    "centroid_speed",
    "centroid_step",
    "normal_turn",
    "force_turn",
    "shear_hf",
    "spread_change",
    "active_taxels",
)
"""Names of the features, in the order of the feature vector."""

N_FEATURES = len(FEATURE_SCHEMA)

_RAD2DEG = 180.0 / math.pi


@dataclass(frozen=True)
class FeatureSettings:
    """Parameters of the feature extractor (stored in the model file: features depend on them).

    Attributes:
        window: frames per window N [-] (8 frames: 53 ms at 150 Hz).
        activity_threshold: a taxel's normal count must exceed this to count as loaded
            [counts] (10: 2-5x the white noise of the default sensor levels; a higher
            threshold drops the light edges of the pattern and makes the centroid jumpier).
        signal_scale: s_0, the scale of the normal signal [counts] (50: 50 mN at the nominal
            gain); it keeps ratios finite on an empty pad.
        min_contact_weight: W above which a frame is in contact [counts] (60: a light press
            of 0.3-0.5 N at the edge of the taxel array, where part of the load falls beside
            it, gives W of about 100-150; the noise of an empty pad stays near 0).
    """

    window: int = 8
    activity_threshold: float = 10.0
    signal_scale: float = 50.0
    min_contact_weight: float = 60.0

    def __post_init__(self) -> None:
        if not isinstance(self.window, int) or self.window < 3:
            raise ConfigError(f"feature window must be an integer >= 3 frames, got {self.window}")
        for name in ("activity_threshold", "signal_scale", "min_contact_weight"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise ConfigError(f"feature setting {name} must be finite and >= 0, got {v!r}")
        if self.signal_scale <= 0:
            raise ConfigError("feature setting signal_scale must be > 0 [counts]")

    def to_json(self) -> dict[str, Any]:
        """The settings as plain JSON values."""
        return asdict(self)


class FeatureExtractor:
    """Streaming features of one fingertip: push frames, read the window's feature vector.

    Args:
        positions: (n, 3) taxel positions p_k in {E} [m].
        rotations: (n, 3, 3) taxel rotations R_Ek (z column = outward normal n_k).
        settings: extractor parameters.

    Usage per tick::

        ok = extractor.push(frame.counts, frame.timestamp)   # False: non-finite frame
        if extractor.ready:
            x = extractor.features()                        # (N_FEATURES,) float64
    """

    def __init__(
        self, positions: FloatArray, rotations: FloatArray, settings: FeatureSettings | None = None
    ) -> None:
        P = np.asarray(positions, dtype=float)
        R = np.asarray(rotations, dtype=float)
        if P.ndim != 2 or P.shape[1] != 3 or R.shape != (P.shape[0], 3, 3):
            raise InputError(
                f"taxel positions must be (n, 3) and rotations (n, 3, 3), got {P.shape}, {R.shape}"
            )
        self.settings = settings or FeatureSettings()
        self.n_taxels = int(P.shape[0])
        n = self.n_taxels
        # weighted sums of w_k: [W, c numerator (3), n numerator (3), sum w_k |p_k|^2]
        self._B = np.ascontiguousarray(
            np.column_stack([np.ones(n), P, R[:, :, 2], np.einsum("ij,ij->i", P, P)])
        )
        # F = sum_k R_Ek counts_k and S = sum_k z_k as one (90, 4) product of the flat counts
        M = np.zeros((n, 3, 4))
        M[:, :, :3] = np.transpose(R, (0, 2, 1))  # counts_k . R_Ek^T[:, i] = (R_Ek counts_k)_i
        M[:, 2, 3] = 1.0
        self._M = np.ascontiguousarray(M.reshape(3 * n, 4))
        self._n3 = 3 * n
        self._BM = np.zeros((4 * n, 12))
        self._BM[: 3 * n, :4] = self._M
        self._BM[3 * n :, 4:] = self._B
        self._v = np.zeros(4 * n)
        self._w = self._v[3 * n :]  # a view: the thresholded loads w_k
        self._pad_centre_list = tuple(float(v) for v in P.mean(axis=0))
        self._shape = (n, 3)
        # the window: per-frame numbers, load patterns and timestamps, oldest first
        N = self.settings.window
        self._rows: deque[tuple[float, ...]] = deque(maxlen=N)
        # columns: t, S, S^+, W, c_x, c_y, c_z, shear ratio, |second difference of F_t|^2
        self._cols: tuple[deque[float], ...] = tuple(deque(maxlen=N) for _ in range(9))
        self.reset()

    @classmethod
    def for_finger(cls, finger: str, settings: FeatureSettings | None = None) -> FeatureExtractor:
        """The extractor of a finger of the bundled hand (its taxel layout)."""
        from qpfinger.tactile.taxel_layout import TaxelLayout

        layout = TaxelLayout.load(finger)
        return cls(layout.positions, layout.rotations, settings)

    # -- state -------------------------------------------------------------------------
    def reset(self) -> None:
        """Empty the window."""
        self._count = 0
        self._rows.clear()
        self._ft1 = self._ft2 = (0.0, 0.0, 0.0)  # F_t one and two frames back
        for col in self._cols:
            col.clear()

    @property
    def window(self) -> int:
        """Frames per window N."""
        return self.settings.window

    @property
    def filled(self) -> int:
        """Frames in the window now (at most N)."""
        return min(self._count, self.settings.window)

    @property
    def ready(self) -> bool:
        """True when the window holds N frames."""
        return self._count >= self.settings.window

    @property
    def last_timestamp(self) -> float:
        """Timestamp of the newest frame [s] (-inf when empty)."""
        return self._cols[0][-1] if self._cols[0] else -math.inf

    # -- per frame ---------------------------------------------------------------------
    def summarise(self, counts: FloatArray) -> tuple[float, ...]:
        """The per-frame numbers of one frame (see the module docstring): the tuple
        (S, W, c_x, c_y, c_z, n_x, n_y, n_z, F_x, F_y, F_z, F_n, F_t,x, F_t,y, F_t,z, ratio,
        m, rho) with rho the load's spread about c [m]. NaN or Inf in ``counts`` give a
        non-finite S or W (they propagate through the products)."""
        st = self.settings
        # one product of [flat counts, w] with the block matrix [[M, 0], [0, B]]
        v = self._v
        v[: self._n3] = counts.reshape(-1)
        w = self._w
        np.subtract(counts[:, 2], st.activity_threshold, out=w)
        np.maximum(w, 0.0, out=w)
        fx, fy, fz, S, W, px, py, pz, nx, ny, nz, p2 = (v @ self._BM).tolist()
        active = float(np.count_nonzero(w))
        if W > 0.0:
            cx, cy, cz = px / W, py / W, pz / W
            r2 = p2 / W - cx * cx - cy * cy - cz * cz
            rho = math.sqrt(r2) if r2 > 0.0 else 0.0
        else:
            cx, cy, cz = self._pad_centre_list
            rho = 0.0
        nn = math.sqrt(nx * nx + ny * ny + nz * nz)
        if nn > 0.0:
            nx, ny, nz = nx / nn, ny / nn, nz / nn
        fn = fx * nx + fy * ny + fz * nz
        tx, ty, tz = fx - fn * nx, fy - fn * ny, fz - fn * nz
        ratio = math.sqrt(tx * tx + ty * ty + tz * tz) / (max(fn, 0.0) + st.signal_scale)
        return (S, W, cx, cy, cz, nx, ny, nz, fx, fy, fz, fn, tx, ty, tz, ratio, active, rho)

    def push(self, counts: FloatArray, timestamp: float) -> bool:
        """Add one frame to the window.

        Args:
            counts: (n_taxels, 3) readings [counts].
            timestamp: the frame's sample time [s].

        Returns:
            False (and the window is emptied) when the frame holds NaN or Inf: its numbers
            cannot be used and the window is no longer contiguous.

        Raises:
            InputError: wrong shape.
        """
        C = np.asarray(counts, dtype=float)
        if C.shape != self._shape:
            raise InputError(f"tactile counts must have shape ({self.n_taxels}, 3), got {C.shape}")
        row = self.summarise(C)
        # NaN and Inf in any reading propagate through the products into S + F or W
        if not (
            math.isfinite(timestamp) and math.isfinite(row[0] + row[1] + row[8] + row[9] + row[10])
        ):
            self.reset()
            return False
        S = row[0]
        tx, ty, tz = row[12], row[13], row[14]
        if self._count >= 2:  # newest second difference of the shear F_t
            (bx, by, bz), (ax, ay, az) = self._ft1, self._ft2
            ux = tx - 2.0 * bx + ax
            uy = ty - 2.0 * by + ay
            uz = tz - 2.0 * bz + az
            d2 = ux * ux + uy * uy + uz * uz
        else:
            d2 = 0.0
        self._ft2 = self._ft1
        self._ft1 = (tx, ty, tz)
        c_t, c_s, c_sp, c_w, c_x, c_y, c_z, c_r, c_d2 = self._cols  # deques of length <= N
        c_t.append(float(timestamp))
        c_s.append(S)
        c_sp.append(S if S > 0.0 else 0.0)
        c_w.append(row[1])
        c_x.append(row[2])
        c_y.append(row[3])
        c_z.append(row[4])
        c_r.append(row[15])
        c_d2.append(d2)
        self._rows.append(row)
        self._count += 1
        return True

    # -- per window --------------------------------------------------------------------
    def features(self) -> FloatArray:
        """The feature vector of the current window (:data:`FEATURE_SCHEMA` order).

        Raises:
            InputError: the window holds fewer than N frames (check :attr:`ready`).
        """
        N = self.settings.window
        if self._count < N:
            raise InputError(f"the feature window needs {N} frames, it holds {self.filled}")
        return np.array(self.feature_list())

    def feature_list(self) -> list[float]:
        """:meth:`features` as a list of floats (the classifier's fast path, plain Python
        arithmetic on the window's per-frame numbers); the window must be full."""
        st = self.settings
        s0 = st.signal_scale
        ts, S, Sp, W, cx, cy, cz, ratio, d2 = self._cols
        N = len(ts)
        tm = sum(ts) / N
        tc = [t - tm for t in ts]
        den = sum(map(_mul, tc, tc))
        inv = 1.0 / den if den > 0.0 else 0.0
        s_mean = sum(Sp) / N + s0
        rows = self._rows
        first = rows[0]
        prev = rows[N - 2]
        last = rows[N - 1]
        x = [0.0] * N_FEATURES
        x[0] = math.log1p(Sp[-1] / s0)
        x[1] = math.log1p(min(Sp) / s0)
        x[3] = min(max(sum(map(_mul, tc, S)) * inv / s_mean, -20.0), 20.0)
        x[12] = last[16] / 10.0
        # the trailing run of frames in contact: the contact features use only those frames
        thr = st.min_contact_weight
        L = 0
        for w in reversed(W):
            if not w > thr:
                break
            L += 1
        x[2] = L / N
        if L < 3:
            return x
        k = N - L
        if k:
            tsL = list(islice(ts, k, None))
            tmL = sum(tsL) / L
            tc = [t - tmL for t in tsL]
            den = sum(map(_mul, tc, tc))
            inv = 1.0 / den if den > 0.0 else 0.0
            first = rows[k]
            s_run = sum(islice(Sp, k, None)) / L + s0
        else:
            s_run = s_mean
        x[4] = min(last[15], 3.0)
        if k:  # the run's samples: tc has L entries, the columns N; skip the first k
            ratio, cx, cy, cz = (islice(c, k, None) for c in (ratio, cx, cy, cz))  # type: ignore[assignment]
        x[5] = min(max(sum(map(_mul, tc, ratio)) * inv, -30.0), 30.0)
        vx = sum(map(_mul, tc, cx))
        vy = sum(map(_mul, tc, cy))
        vz = sum(map(_mul, tc, cz))
        x[6] = math.log1p(math.sqrt(vx * vx + vy * vy + vz * vz) * inv * 1e3)
        dx = last[2] - prev[2]
        dy = last[3] - prev[3]
        dz = last[4] - prev[4]
        x[7] = math.log1p(math.sqrt(dx * dx + dy * dy + dz * dz) * 1e4)
        x[8] = math.log1p(_angle_deg(first[5], first[6], first[7], last[5], last[6], last[7]))
        x[9] = math.log1p(_angle_deg(first[8], first[9], first[10], last[8], last[9], last[10]))
        # the first two second differences of the run reach frames before it: left out
        e2 = sum(islice(d2, k + 2, None))
        x[10] = math.log1p(100.0 * math.sqrt(e2 / (L - 2)) / s_run)
        x[11] = math.log1p(abs(last[17] - first[17]) * 1e4)
        return x


def _angle_deg(ax: float, ay: float, az: float, bx: float, by: float, bz: float) -> float:
    """Angle between two 3-vectors [deg] (0 when either is zero), via atan2 (accurate near 0)."""
    cx = ay * bz - az * by
    cy = az * bx - ax * bz
    cz = ax * by - ay * bx
    s = math.sqrt(cx * cx + cy * cy + cz * cz)
    c = ax * bx + ay * by + az * bz
    if s == 0.0 and c == 0.0:
        return 0.0
    return math.atan2(s, c) * _RAD2DEG
