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
* rho = sqrt(sum_k w_k |p_k|^2 / W - |c|^2): the spread of the load about c [m];
* D_kj = r_kj(t) - 2 r_kj(t - 1) + r_kj(t - 2): the second difference of taxel k's count on
  axis j (x, y shear, z normal) over the last three frames [counts], and its load-weighted
  energies E_s = sum_k w_k (D_kx^2 + D_ky^2) / W and E_n = sum_k w_k D_kz^2 / W [counts^2];
  E-bar is their exponential average over frames, E-bar <- E-bar + alpha (E - E-bar) with
  alpha = ``vibration_smoothing`` (0.1: a time constant of about 10 frames, 65 ms), and E-tilde
  the same with alpha' = ``vibration_smoothing_long`` (0.025: about 40 frames, 270 ms);
* T = |F_t| / max(m, 1) + t_0: the shear per loaded taxel [counts], t_0 = ``vibration_scale``.

A frame is in contact when W > ``min_contact_weight``. The features that need a contact
(ratio, motion, vibration, spread change) are computed over the TRAILING run of L frames in
contact (the newest frames), and are 0 when L < 3, so that noise on an empty pad never looks
like motion and a contact that has just formed is judged on its own frames, not on the empty
ones before it. Slopes are ordinary least-squares slopes over the frames' timestamps, so that
a dropped frame does not distort them; "first" below is the first frame of that run, "last"
the newest frame.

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
7. ``spread_change`` = log(1 + |rho_last - rho_first| / 0.1 mm): the contact patch grows,
   shrinks or splits (two contact points) when the contact moves, rolls onto an edge or
   loses its seat; a stable press keeps its footprint.
8. ``active_taxels`` = m / 10: a spread-out, well-seated contact excites several taxels; an
   edge or a vanishing contact few.
9. ``shear_vibration`` = log(1 + 10 sqrt(mean_run E_s) / T), over the run's L - 2 second
   differences (the first two of the run reach frames before it): the high-frequency energy
   of the shear at the loaded taxels, against the shear they carry. A sliding elastomer
   contact stick-slips: each slip event drops the friction force by a fraction of itself,
   so the shear of the taxels under the contact fluctuates by a fraction of its value,
   whatever the load; a sticking contact's shear follows the (smooth) load. Per taxel and
   weighted by the load, not on the summed F_t, so that the noise of the unloaded taxels
   stays out and fluctuations of neighbouring taxels do not cancel.
10. ``shear_vibration_now`` = the same from the newest two second differences: the onset and
    the end of a slide within two frames (re-stick, break-away).
11. ``shear_vibration_slow`` = the same from E-bar_s: a slow, steady slide whose vibration is
    weak against the noise, averaged over a longer time than the window.
12. ``shear_vs_normal_vibration`` = log((mean_run E_s + 1) / (mean_run E_n + 1)): stick-slip
    shakes the shear axes, far less the normal one, while white noise shakes all three
    alike (the feature is then about log 2, two shear axes against one normal): a measure of
    the vibration that needs no knowledge of the sensor's noise level.
13. ``shear_vs_normal_vibration_slow`` = log((E-bar_s + 1) / (E-bar_n + 1)): the same,
    averaged longer (slow slides).
14. ``shear_excess_vibration_slow`` = log(1 + 10 sqrt(max(E-bar_s - 2 E-bar_n, 0)) / T): the
    shear vibration in excess of the sensor's white noise, against the shear per loaded
    taxel. The noise shakes the three axes of a taxel alike, so 2 E_n estimates the noise's
    share of E_s (two shear axes) whatever the noise level, and the excess is the stick-slip
    alone: its amplitude against the tangential load grows with the sliding speed (from
    0.5 mm/s) and does not depend on the load. Features 11 and 13 hold the same two energies,
    but a logistic regression cannot form a difference of energies under a square root
    from their logarithms; the difference tells a slow slide under a light tangential load
    (vibration a few counts, near the noise) from the noise of a stable press.
15. ``shear_excess_vibration_long`` = the same from E-tilde (270 ms): slides at 1-2 mm/s,
    whose excess is a fraction of the noise from frame to frame, show on average; a contact
    creeping below 1 mm/s (labelled stable, and vibrating a little already) stays lower.

Schema version 3 adds features 14 and 15 and drops version 2's ``centroid_step`` (the last
step of the centroid), which added nothing to the cross-validated accuracy once
``centroid_speed`` and the vibration were there; features and prediction stay within 15 us
per frame.

Features 9-13 (numbered 10-14 then) replaced, in schema version 2, the vibration of the
summed shear F_t and the turns of the contact normal and of the pseudo-force (version 1),
which added nothing to the trained model's accuracy once the per-taxel vibration was there
and cost the time of the per-taxel second differences.

The schema has a name and version (:data:`FEATURE_SCHEMA_NAME`, :data:`FEATURE_SCHEMA_VERSION`);
a model file records them and :class:`~qpfinger.stability.classifier.StabilityClassifier`
refuses a model of another schema.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import asdict, dataclass
from itertools import islice
from math import isfinite as _isfinite
from math import log as _log
from math import log1p as _log1p
from math import sqrt as _sqrt
from operator import mul as _mul
from typing import Any

import numpy as np

from qpfinger.exceptions import ConfigError, InputError
from qpfinger.types import FloatArray

FEATURE_SCHEMA_NAME = "qpfinger-tactile-stability"
FEATURE_SCHEMA_VERSION = 3
FEATURE_SCHEMA: tuple[str, ...] = (
    "log_signal",
    "log_signal_min",
    "contact_frames",
    "signal_rate",
    "shear_ratio",
    "shear_ratio_rate",
    "centroid_speed",
    "spread_change",
    "active_taxels",
    "shear_vibration",
    "shear_vibration_now",
    "shear_vibration_slow",
    "shear_vs_normal_vibration",
    "shear_vs_normal_vibration_slow",
    "shear_excess_vibration_slow",
    "shear_excess_vibration_long",
)
"""Names of the features, in the order of the feature vector."""

N_FEATURES = len(FEATURE_SCHEMA)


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
        vibration_scale: t_0, added to the shear per loaded taxel T [counts] (10: a few times
            the white noise), so that a press with almost no shear does not turn its noise
            into a large relative vibration.
        vibration_smoothing: alpha of the exponential average of the vibration energies [-]
            (0.1 per frame: a time constant of about 10 frames, 65 ms at 150 Hz).
        vibration_smoothing_long: alpha' of the longer exponential average [-] (0.025 per
            frame: about 40 frames, 270 ms), for feature 16.
    """

    window: int = 8
    activity_threshold: float = 10.0
    signal_scale: float = 50.0
    min_contact_weight: float = 60.0
    vibration_scale: float = 10.0
    vibration_smoothing: float = 0.1
    vibration_smoothing_long: float = 0.025

    def __post_init__(self) -> None:
        if not isinstance(self.window, int) or self.window < 3:
            raise ConfigError(f"feature window must be an integer >= 3 frames, got {self.window}")
        names = (
            "activity_threshold",
            "signal_scale",
            "min_contact_weight",
            "vibration_scale",
            "vibration_smoothing",
            "vibration_smoothing_long",
        )
        for name in names:
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise ConfigError(f"feature setting {name} must be finite and >= 0, got {v!r}")
        for name in ("signal_scale", "vibration_scale"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"feature setting {name} must be > 0 [counts]")
        for name in ("vibration_smoothing", "vibration_smoothing_long"):
            v = getattr(self, name)
            if not 0.0 < v <= 1.0:
                raise ConfigError(f"feature setting {name} must be in (0, 1], got {v}")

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
        # F = sum_k R_Ek counts_k and S = sum_k z_k as one (4, 3n) product of the counts,
        # taken axis-major (x of every taxel, then y, then z): column j n + k is taxel k, axis j
        M = np.zeros((3, n, 4))
        M[:, :, :3] = np.transpose(R, (2, 0, 1))  # counts_kj R_Ek[i, j] summed over j and k
        M[2, :, 3] = 1.0
        self._n3 = 3 * n
        # one matrix for both: [[M^T, 0], [0, B^T], [0, dd^2]] (15, 4n); rows 12-14 hold the
        # squared second differences of the counts (axis-major), written per frame, so that the
        # same product also gives their w-weighted sums
        BM = np.zeros((15, 4 * n))
        BM[:4, : 3 * n] = M.reshape(3 * n, 4).T
        BM[4:12, 3 * n :] = self._B.T
        self._BM = BM
        self._dd2 = BM[12:15, 3 * n :]  # (3, n) view, rows contiguous
        # the last three frames' [counts (axis-major), w], as the rows of one ring, newest at
        # row self._cur, and a scratch row for summarise(); with c the ring's coefficients of
        # the newest row (1), the one before (-2) and the oldest (1), c @ ring is the second
        # difference of the counts
        self._ring = np.zeros((3, 4 * n))
        self._bufs = (*(self._views(self._ring[i]) for i in range(3)), self._views(np.zeros(4 * n)))
        self._cur = 0
        coef = np.zeros((3, 3))
        for r in range(3):
            coef[r, r], coef[r, (r - 1) % 3], coef[r, (r - 2) % 3] = 1.0, -2.0, 1.0
        self._coef = tuple(np.ascontiguousarray(c) for c in coef)
        self._dd = np.zeros(4 * n)  # second difference of the ring (counts part used)
        self._dd_counts = self._dd[: 3 * n].reshape(3, n)
        self._pad_centre_list = tuple(float(v) for v in P.mean(axis=0))
        self._shape = (n, 3)
        self._alpha = self.settings.vibration_smoothing
        self._alpha_long = self.settings.vibration_smoothing_long
        self._min_w = self.settings.min_contact_weight
        self._s0 = self.settings.signal_scale
        self._t0 = self.settings.vibration_scale
        # the window: per-frame numbers, load patterns and timestamps, oldest first
        N = self.settings.window
        self._rows: deque[tuple[float, ...]] = deque(maxlen=N)
        # columns: t, S, S^+, c_x, c_y, c_z, shear ratio, E_s and E_n (the taxels'
        # load-weighted second-difference energies, shear and normal)
        self._cols: tuple[deque[float], ...] = tuple(deque(maxlen=N) for _ in range(9))
        self.reset()

    def _views(self, v: FloatArray) -> tuple[FloatArray, ...]:
        """(buffer, counts (3, n) axis-major, normal counts (n,), w (n,)) views of a buffer."""
        n = self.n_taxels
        return (v, v[: 3 * n].reshape(3, n), v[2 * n : 3 * n], v[3 * n :])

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
        self._ema_s = self._ema_n = 0.0
        self._ema2_s = self._ema2_n = 0.0
        self._run = 0  # frames in contact in a row, up to the newest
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
        C = np.asarray(counts, dtype=float)
        if C.shape != self._shape:
            raise InputError(f"tactile counts must have shape ({self.n_taxels}, 3), got {C.shape}")
        views = self._bufs[3]  # the scratch row
        views[1][...] = C.T
        return self._summarise(views)[:18]

    def _summarise(self, views: tuple[FloatArray, ...]) -> tuple[float, ...]:
        """:meth:`summarise` of the counts in ``views``, followed by the w-weighted sums of
        the squared second differences in columns 12-14 of the product (x, y, z)."""
        st = self.settings
        v, _, z, w = views
        np.subtract(z, st.activity_threshold, out=w)
        np.maximum(w, 0.0, out=w)
        fx, fy, fz, S, W, px, py, pz, nx, ny, nz, p2, ex, ey, ez = np.dot(self._BM, v).tolist()
        active = float(np.count_nonzero(w))
        if W > 0.0:
            cx, cy, cz = px / W, py / W, pz / W
            r2 = p2 / W - cx * cx - cy * cy - cz * cz
            rho = _sqrt(r2) if r2 > 0.0 else 0.0
        else:
            cx, cy, cz = self._pad_centre_list
            rho = 0.0
        nn = _sqrt(nx * nx + ny * ny + nz * nz)
        if nn > 0.0:
            nx, ny, nz = nx / nn, ny / nn, nz / nn
        fn = fx * nx + fy * ny + fz * nz
        tx, ty, tz = fx - fn * nx, fy - fn * ny, fz - fn * nz
        ratio = _sqrt(tx * tx + ty * ty + tz * tz) / (max(fn, 0.0) + st.signal_scale)
        return (
            S,
            W,
            cx,
            cy,
            cz,
            nx,
            ny,
            nz,
            fx,
            fy,
            fz,
            fn,
            tx,
            ty,
            tz,
            ratio,
            active,
            rho,
            ex,
            ey,
            ez,
        )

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
        cur = self._cur + 1 if self._cur < 2 else 0
        views = self._bufs[cur]
        views[1][...] = C.T
        # per-taxel second differences of the counts, squared into the product's matrix
        np.dot(self._coef[cur], self._ring, out=self._dd)
        np.square(self._dd_counts, out=self._dd2)
        row = self._summarise(views)
        # NaN and Inf in any reading propagate through the products into S + F or W
        if not (_isfinite(timestamp) and _isfinite(row[0] + row[1] + row[8] + row[9] + row[10])):
            self.reset()
            return False
        self._cur = cur
        load = row[1]  # W
        self._run = self._run + 1 if load > self._min_w else 0
        if self._count >= 2 and load > 0.0:  # the second difference spans three frames
            es, en = (row[18] + row[19]) / load, row[20] / load
        else:
            es = en = 0.0
        a = self._alpha
        self._ema_s += a * (es - self._ema_s)
        self._ema_n += a * (en - self._ema_n)
        a = self._alpha_long
        self._ema2_s += a * (es - self._ema2_s)
        self._ema2_n += a * (en - self._ema2_n)
        S = row[0]
        c_t, c_s, c_sp, c_x, c_y, c_z, c_r, c_es, c_en = self._cols  # length <= N
        c_t.append(float(timestamp))
        c_s.append(S)
        c_sp.append(S if S > 0.0 else 0.0)
        c_x.append(row[2])
        c_y.append(row[3])
        c_z.append(row[4])
        c_r.append(row[15])
        c_es.append(es)
        c_en.append(en)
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
        s0 = self._s0
        ts, S, Sp, cx, cy, cz, ratio, es, en = self._cols
        N = len(ts)
        tm = sum(ts) / N
        tc = [t - tm for t in ts]
        den = sum(map(_mul, tc, tc))
        inv = 1.0 / den if den > 0.0 else 0.0
        s_mean = sum(Sp) / N + s0
        rows = self._rows
        first = rows[0]
        last = rows[N - 1]
        x0 = _log1p(Sp[-1] / s0)
        x1 = _log1p(min(Sp) / s0)
        x3 = min(max(sum(map(_mul, tc, S)) * inv / s_mean, -20.0), 20.0)
        x8 = last[16] / 10.0
        # the trailing run of frames in contact: the contact features use only those frames
        L = self._run if self._run < N else N
        x2 = L / N
        if L < 3:
            return [x0, x1, x2, x3, 0.0, 0.0, 0.0, 0.0, x8, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        k = N - L
        if k:
            tsL = list(islice(ts, k, None))
            tmL = sum(tsL) / L
            tc = [t - tmL for t in tsL]
            den = sum(map(_mul, tc, tc))
            inv = 1.0 / den if den > 0.0 else 0.0
            first = rows[k]
            # the run's samples: tc has L entries, the columns N; skip the first k
            ratio, cx, cy, cz = (islice(c, k, None) for c in (ratio, cx, cy, cz))  # type: ignore[assignment]
        x4 = min(last[15], 3.0)
        x5 = min(max(sum(map(_mul, tc, ratio)) * inv, -30.0), 30.0)
        vx = sum(map(_mul, tc, cx))
        vy = sum(map(_mul, tc, cy))
        vz = sum(map(_mul, tc, cz))
        x6 = _log1p(_sqrt(vx * vx + vy * vy + vz * vz) * inv * 1e3)
        x7 = _log1p(abs(last[17] - first[17]) * 1e4)
        # the taxels' shear vibration: over the run (its L - 2 second differences; the first
        # two reach frames before it), the newest two, and smoothed over time
        nv = L - 2
        e_s = sum(islice(es, N - nv, None)) / nv
        e_n = sum(islice(en, N - nv, None)) / nv
        e_now = (es[-1] + es[-2]) * 0.5 if nv >= 2 else es[-1]
        ema_s = self._ema_s
        ema_n = self._ema_n
        exc = ema_s - 2.0 * ema_n
        exc2 = self._ema2_s - 2.0 * self._ema2_n
        t_k = _sqrt(last[12] * last[12] + last[13] * last[13] + last[14] * last[14])
        inv_t = 10.0 / (t_k / max(last[16], 1.0) + self._t0)
        return [
            x0,
            x1,
            x2,
            x3,
            x4,
            x5,
            x6,
            x7,
            x8,
            _log1p(_sqrt(e_s) * inv_t),
            _log1p(_sqrt(e_now) * inv_t),
            _log1p(_sqrt(ema_s) * inv_t),
            _log((e_s + 1.0) / (e_n + 1.0)),
            _log((ema_s + 1.0) / (ema_n + 1.0)),
            _log1p(_sqrt(exc) * inv_t) if exc > 0.0 else 0.0,
            _log1p(_sqrt(exc2) * inv_t) if exc2 > 0.0 else 0.0,
        ]
