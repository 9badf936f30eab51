"""Hand-crafted contact-stability features from a short window of tactile frames.

Each frame (30 taxels x 3 counts: x, y shear and z normal, in each taxel's frame {k}) is first
reduced to a few numbers (:meth:`FeatureExtractor.push`), kept in a ring buffer of the last
``window`` frames; the features are computed from that buffer, per tick, by compiled kernels
(:func:`qpfinger.jit.kernel`, no scikit-learn). With z_k the normal count of taxel k, p_k, n_k
and R_Ek its position, normal and rotation in {E}, a the activity threshold [counts] and s_0
the signal scale [counts]:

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
``centroid_speed`` and the vibration were there. The per-frame numbers, the window's
features and the logistic regression run in compiled kernels: about 2.7 us per frame.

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
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from qpfinger.exceptions import ConfigError, InputError
from qpfinger.jit import kernel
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


# -- compiled kernels ---------------------------------------------------------------------------
# The extractor's state lives in float64 arrays that the kernels update in place:
#   geo (n, 13): per taxel k, R_Ek row-major (9), p_k (3), |p_k|^2;
#   par (9,): a, s_0, min_contact_weight, t_0, alpha, alpha', the pad centre (3);
#   st (7,): frames pushed since the last reset, L (frames in contact in a row, up to the
#       newest), the row of the newest frame in ``ring``, E-bar_s, E-bar_n, E-tilde_s, E-tilde_n;
#   ring (3, n, 3): the last three frames' counts (row ``st[2]`` the newest);
#   cols (12, N): the window's per-frame numbers, frame number i at column i mod N: t, S, S^+,
#       c_x, c_y, c_z, shear ratio, E_s, E_n, rho, m, |F_t|;
#   out (17,): the features (:data:`FEATURE_SCHEMA` order), then p.
_COLS = 12
_OUT = N_FEATURES + 1


@kernel
def _frame_numbers(C: FloatArray, geo: FloatArray, par: FloatArray) -> tuple[float, ...]:
    """The per-frame numbers of the counts C (n, 3) (module docstring): (S, W, c_x, c_y, c_z,
    n_x, n_y, n_z, F_x, F_y, F_z, F_n, F_t,x, F_t,y, F_t,z, ratio, m, rho), with
    w_k = max(z_k - a, 0), c the load-weighted centroid (the pad centre when W = 0), n the
    normalised load-weighted normal, F = sum_k R_Ek counts_k, F_n = F . n, F_t = F - F_n n,
    ratio = |F_t| / (max(F_n, 0) + s_0), m the taxels with w_k != 0 and
    rho = sqrt(sum_k w_k |p_k|^2 / W - |c|^2) (0 when not positive). A NaN or Inf count makes
    every sum NaN (S, W, F, c, n and the ratio; c is then the pad centre, rho 0)."""
    a = par[0]
    fx = fy = fz = S = W = px = py = pz = nx = ny = nz = p2 = 0.0
    active = 0.0
    bad = 0.0  # 0 while every count is finite, NaN otherwise
    for k in range(C.shape[0]):
        x = C[k, 0]
        y = C[k, 1]
        z = C[k, 2]
        bad += 0.0 * (x + y + z)
        fx += geo[k, 0] * x + geo[k, 1] * y + geo[k, 2] * z
        fy += geo[k, 3] * x + geo[k, 4] * y + geo[k, 5] * z
        fz += geo[k, 6] * x + geo[k, 7] * y + geo[k, 8] * z
        S += z
        w = z - a
        if w < 0.0:
            w = 0.0
        if w != 0.0:
            active += 1.0
        W += w
        px += w * geo[k, 9]
        py += w * geo[k, 10]
        pz += w * geo[k, 11]
        nx += w * geo[k, 2]
        ny += w * geo[k, 5]
        nz += w * geo[k, 8]
        p2 += w * geo[k, 12]
    if bad != 0.0:  # a non-finite count makes every sum NaN (as in a product with all counts)
        fx = fy = fz = S = W = px = py = pz = nx = ny = nz = p2 = math.nan
    if W > 0.0:
        cx = px / W
        cy = py / W
        cz = pz / W
        r2 = p2 / W - cx * cx - cy * cy - cz * cz
        rho = math.sqrt(r2) if r2 > 0.0 else 0.0
    else:
        cx = par[6]
        cy = par[7]
        cz = par[8]
        rho = 0.0
    nn = math.sqrt(nx * nx + ny * ny + nz * nz)
    if nn > 0.0:
        nx = nx / nn
        ny = ny / nn
        nz = nz / nn
    fn = fx * nx + fy * ny + fz * nz
    tx = fx - fn * nx
    ty = fy - fn * ny
    tz = fz - fn * nz
    fp = 0.0 if fn < 0.0 else fn
    ratio = math.sqrt(tx * tx + ty * ty + tz * tz) / (fp + par[1])
    return (S, W, cx, cy, cz, nx, ny, nz, fx, fy, fz, fn, tx, ty, tz, ratio, active, rho)


@kernel
def _summarise_kernel(C: FloatArray, geo: FloatArray, par: FloatArray, out: FloatArray) -> None:
    """Write :func:`_frame_numbers` of the counts C into out[:18]."""
    r = _frame_numbers(C, geo, par)
    for i in range(18):
        out[i] = r[i]


@kernel
def _clip(v: float, lo: float, hi: float) -> float:
    """min(max(v, lo), hi) as Python evaluates it (a NaN v stays NaN)."""
    if lo > v:
        v = lo
    if hi < v:
        v = hi
    return v


@kernel
def _window_features(par: FloatArray, st: FloatArray, cols: FloatArray, out: FloatArray) -> None:
    """Write the features of the window (module docstring, :data:`FEATURE_SCHEMA` order) into
    out[:16]. The window is the last min(st[0], N) frames of ``cols`` (at least one); N below
    is that count. Slopes are least-squares slopes over the timestamps t_i with
    t-bar = sum_i t_i / N: slope(x) = sum_i (t_i - t-bar) x_i / sum_i (t_i - t-bar)^2 (0 when
    the denominator is not positive); the contact features use the trailing run of
    L = min(st[1], N) frames in contact and are 0 when L < 3."""
    s0 = par[1]
    Nw = cols.shape[1]
    count = int(st[0])
    N = count if count < Nw else Nw
    i0 = count - N  # frame number of the oldest frame of the window
    ts = cols[0]
    S = cols[1]
    Sp = cols[2]
    # the whole window: mean time, signal and its minimum
    tsum = 0.0
    spsum = 0.0
    spmin = math.inf
    for i in range(N):
        j = (i0 + i) % Nw
        tsum += ts[j]
        spsum += Sp[j]
        if Sp[j] < spmin:
            spmin = Sp[j]
    tm = tsum / N
    den = 0.0
    sv = 0.0
    for i in range(N):
        j = (i0 + i) % Nw
        tc = ts[j] - tm
        den += tc * tc
        sv += tc * S[j]
    inv = 1.0 / den if den > 0.0 else 0.0
    s_mean = spsum / N + s0
    last = (count - 1) % Nw
    out[0] = math.log1p(Sp[last] / s0)
    out[1] = math.log1p(spmin / s0)
    out[3] = _clip(sv * inv / s_mean, -20.0, 20.0)
    out[8] = cols[10, last] / 10.0
    run = int(st[1])
    L = run if run < N else N
    out[2] = L / N
    if L < 3:
        for i in (4, 5, 6, 7, 9, 10, 11, 12, 13, 14, 15):
            out[i] = 0.0
        return
    # the trailing run of frames in contact
    k = N - L
    if k:
        tsum = 0.0
        for i in range(k, N):
            tsum += ts[(i0 + i) % Nw]
        tm = tsum / L
        den = 0.0
        for i in range(k, N):
            tc = ts[(i0 + i) % Nw] - tm
            den += tc * tc
        inv = 1.0 / den if den > 0.0 else 0.0
    rv = vx = vy = vz = 0.0
    for i in range(k, N):
        j = (i0 + i) % Nw
        tc = ts[j] - tm
        rv += tc * cols[6, j]
        vx += tc * cols[3, j]
        vy += tc * cols[4, j]
        vz += tc * cols[5, j]
    first = (i0 + k) % Nw
    r_last = cols[6, last]
    out[4] = 3.0 if r_last > 3.0 else r_last
    out[5] = _clip(rv * inv, -30.0, 30.0)
    out[6] = math.log1p(math.sqrt(vx * vx + vy * vy + vz * vz) * inv * 1e3)
    out[7] = math.log1p(abs(cols[9, last] - cols[9, first]) * 1e4)
    # the taxels' shear vibration: over the run (its L - 2 second differences; the first two
    # reach frames before it), the newest two, and smoothed over time
    nv = L - 2
    es = cols[7]
    en = cols[8]
    e_s = 0.0
    e_n = 0.0
    for i in range(N - nv, N):
        j = (i0 + i) % Nw
        e_s += es[j]
        e_n += en[j]
    e_s = e_s / nv
    e_n = e_n / nv
    e_now = (es[last] + es[(count - 2) % Nw]) * 0.5 if nv >= 2 else es[last]
    ema_s = st[3]
    ema_n = st[4]
    exc = ema_s - 2.0 * ema_n
    exc2 = st[5] - 2.0 * st[6]
    m = cols[10, last]
    inv_t = 10.0 / (cols[11, last] / (1.0 if m < 1.0 else m) + par[3])
    out[9] = math.log1p(math.sqrt(e_s) * inv_t)
    out[10] = math.log1p(math.sqrt(e_now) * inv_t)
    out[11] = math.log1p(math.sqrt(ema_s) * inv_t)
    out[12] = math.log((e_s + 1.0) / (e_n + 1.0))
    out[13] = math.log((ema_s + 1.0) / (ema_n + 1.0))
    out[14] = math.log1p(math.sqrt(exc) * inv_t) if exc > 0.0 else 0.0
    out[15] = math.log1p(math.sqrt(exc2) * inv_t) if exc2 > 0.0 else 0.0


@kernel
def _push_kernel(
    C: FloatArray,
    t: float,
    geo: FloatArray,
    par: FloatArray,
    st: FloatArray,
    ring: FloatArray,
    cols: FloatArray,
    out: FloatArray,
    wb: FloatArray,
) -> tuple[int, float]:
    """Add the frame (counts C (n, 3), timestamp t) to the window, in place.

    Per frame: the numbers of :func:`_frame_numbers`; L <- L + 1 when W > min_contact_weight,
    else 0; the second differences D_kj of the counts over the last three frames and
    E_s = sum_k w_k (D_kx^2 + D_ky^2) / W, E_n = sum_k w_k D_kz^2 / W (0 until three frames
    are in, or when W = 0); E-bar <- E-bar + alpha (E - E-bar) and E-tilde likewise with alpha'.
    A non-finite t or frame (NaN or Inf in S + W + F) empties the window instead.

    With ``wb`` = (w_1..w_16, b) not empty and the window full, also the features (into
    out[:16]) and the probability of a stable contact p = 1 / (1 + exp(-z)), z = b + w . f,
    evaluated without overflow (into out[16]).

    Returns:
        (-1, 0) the frame was not finite (the window is empty now), (0, 0) the frame was
        added, (1, p) the frame was added and p computed.
    """
    count = int(st[0])
    cur = int(st[2]) + 1
    if cur > 2:
        cur = 0
    n = C.shape[0]
    for k in range(n):
        for j in range(3):
            ring[cur, k, j] = C[k, j]
    r = _frame_numbers(C, geo, par)
    S = r[0]
    W = r[1]
    # NaN and Inf in any reading propagate into S + F or W
    if not (math.isfinite(t) and math.isfinite(S + W + r[8] + r[9] + r[10])):
        st[0] = 0.0
        st[1] = 0.0
        for i in range(3, 7):
            st[i] = 0.0
        return -1, 0.0
    st[2] = cur
    st[1] = st[1] + 1.0 if par[2] < W else 0.0
    if count >= 2 and W > 0.0:  # the second difference spans three frames
        a = par[0]
        c1 = cur - 1 if cur > 0 else 2
        c2 = c1 - 1 if c1 > 0 else 2
        ex = ey = ez = 0.0
        for k in range(n):
            w = C[k, 2] - a
            if w > 0.0:
                dx = ring[cur, k, 0] - 2.0 * ring[c1, k, 0] + ring[c2, k, 0]
                dy = ring[cur, k, 1] - 2.0 * ring[c1, k, 1] + ring[c2, k, 1]
                dz = ring[cur, k, 2] - 2.0 * ring[c1, k, 2] + ring[c2, k, 2]
                ex += w * (dx * dx)
                ey += w * (dy * dy)
                ez += w * (dz * dz)
        es = (ex + ey) / W
        en = ez / W
    else:
        es = en = 0.0
    a = par[4]
    st[3] += a * (es - st[3])
    st[4] += a * (en - st[4])
    a = par[5]
    st[5] += a * (es - st[5])
    st[6] += a * (en - st[6])
    j = count % cols.shape[1]
    cols[0, j] = t
    cols[1, j] = S
    cols[2, j] = S if S > 0.0 else 0.0
    cols[3, j] = r[2]
    cols[4, j] = r[3]
    cols[5, j] = r[4]
    cols[6, j] = r[15]
    cols[7, j] = es
    cols[8, j] = en
    cols[9, j] = r[17]
    cols[10, j] = r[16]
    cols[11, j] = math.sqrt(r[12] * r[12] + r[13] * r[13] + r[14] * r[14])
    count += 1
    st[0] = count
    if wb.shape[0] == 0 or count < cols.shape[1]:
        return 0, 0.0
    _window_features(par, st, cols, out)
    nf = wb.shape[0] - 1
    z = 0.0
    for i in range(nf):
        z += wb[i] * out[i]
    z = wb[nf] + z
    if z >= 0.0:
        p = 1.0 / (1.0 + math.exp(-z))
    elif z > -745.0:
        e = math.exp(z)
        p = e / (1.0 + e)
    else:
        p = 0.0
    out[nf] = p
    return 1, p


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

    The window is held in preallocated float64 arrays (ring buffers of the per-frame numbers
    and of the last three frames' counts) that compiled kernels update in place; this class
    keeps the validation and the public API.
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
        st = self.settings
        self.n_taxels = int(P.shape[0])
        n = self.n_taxels
        self._shape = (n, 3)
        # per taxel: R_Ek row-major, p_k, |p_k|^2
        self._geo = np.ascontiguousarray(
            np.column_stack([R.reshape(n, 9), P, np.einsum("ij,ij->i", P, P)])
        )
        self._par = np.array(
            [
                st.activity_threshold,
                st.signal_scale,
                st.min_contact_weight,
                st.vibration_scale,
                st.vibration_smoothing,
                st.vibration_smoothing_long,
                *P.mean(axis=0),
            ],
            dtype=float,
        )
        self._st = np.zeros(7)
        self._ring = np.zeros((3, n, 3))
        self._cols = np.zeros((_COLS, st.window))
        self._out = np.zeros(_OUT)
        self._no_weights = np.zeros(0)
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
        st = self._st
        st[0] = st[1] = 0.0  # frames since the reset, frames in contact in a row
        st[3:7] = 0.0  # the vibration energies' averages

    @property
    def window(self) -> int:
        """Frames per window N."""
        return self.settings.window

    @property
    def filled(self) -> int:
        """Frames in the window now (at most N)."""
        return min(int(self._st[0]), self.settings.window)

    @property
    def ready(self) -> bool:
        """True when the window holds N frames."""
        return bool(self._st[0] >= self.settings.window)

    @property
    def last_timestamp(self) -> float:
        """Timestamp of the newest frame [s] (-inf when empty)."""
        count = int(self._st[0])
        return float(self._cols[0, (count - 1) % self.settings.window]) if count else -math.inf

    # -- per frame ---------------------------------------------------------------------
    def _counts(self, counts: FloatArray) -> FloatArray:
        C = np.ascontiguousarray(counts, dtype=np.float64)
        if C.shape != self._shape:
            raise InputError(f"tactile counts must have shape ({self.n_taxels}, 3), got {C.shape}")
        return C

    def summarise(self, counts: FloatArray) -> tuple[float, ...]:
        """The per-frame numbers of one frame (see the module docstring): the tuple
        (S, W, c_x, c_y, c_z, n_x, n_y, n_z, F_x, F_y, F_z, F_n, F_t,x, F_t,y, F_t,z, ratio,
        m, rho) with rho the load's spread about c [m]. NaN or Inf in ``counts`` give a
        non-finite S and W (they propagate through the sums)."""
        out = np.empty(18)
        _summarise_kernel(self._counts(counts), self._geo, self._par, out)
        return tuple(out.tolist())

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
        code, _ = _push_kernel(
            self._counts(counts),
            float(timestamp),
            self._geo,
            self._par,
            self._st,
            self._ring,
            self._cols,
            self._out,
            self._no_weights,
        )
        return code >= 0

    def push_and_classify(
        self, counts: FloatArray, timestamp: float, weights: FloatArray
    ) -> tuple[int, float]:
        """:meth:`push`, then, when the window is full, the logistic regression on its
        features in the same compiled call (the classifier's per-frame path).

        Args:
            counts: (n_taxels, 3) readings [counts].
            timestamp: the frame's sample time [s].
            weights: (N_FEATURES + 1,) float64: the logit's weights w, then its bias b
                (z = b + w . features).

        Returns:
            (-1, 0.0) the frame held NaN or Inf (the window is emptied), (0, 0.0) the frame
            was added and the window is not full, (1, p) the frame was added and
            p = 1 / (1 + exp(-z)) (the features are then :meth:`features`).

        Raises:
            InputError: wrong shape.
        """
        code, p = _push_kernel(
            self._counts(counts),
            float(timestamp),
            self._geo,
            self._par,
            self._st,
            self._ring,
            self._cols,
            self._out,
            weights,
        )
        return int(code), float(p)

    # -- per window --------------------------------------------------------------------
    def features(self) -> FloatArray:
        """The feature vector of the current window (:data:`FEATURE_SCHEMA` order).

        Raises:
            InputError: the window holds fewer than N frames (check :attr:`ready`).
        """
        N = self.settings.window
        if self._st[0] < N:
            raise InputError(f"the feature window needs {N} frames, it holds {self.filled}")
        return np.array(self.feature_list())

    def feature_list(self) -> list[float]:
        """:meth:`features` as a list of floats (the batch path of the training); the window
        must be full (a window that is not full gives the features of the frames it holds).

        Raises:
            InputError: the window is empty.
        """
        if self._st[0] < 1:
            N = self.settings.window
            raise InputError(f"the feature window needs {N} frames, it holds 0")
        _window_features(self._par, self._st, self._cols, self._out)
        return self._out[:N_FEATURES].tolist()
