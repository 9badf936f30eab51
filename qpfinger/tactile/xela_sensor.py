"""A simulated Xela uSkin fingertip: 30 tri-axial taxels read as uncalibrated counts.

The sensor never sees the simulator: it is given, at time t, the ground-truth contact points
of its fingertip (:class:`qpfinger.types.ContactPoint`, in {W}) and the fingertip pose
(p_tip, R_WE), and returns :class:`qpfinger.types.TactileFrame` samples at its own rate and
latency.

Model of one sample (all per taxel k and axis; contact i with point c_i and force F_i, both
expressed in {E}):

1. Spreading through the silicone. Each contact point is projected onto the fingertip
   surface and its force is shared among the taxels with a Gaussian kernel over the distance
   along the surface d_ik (see :meth:`CapsuleSurface.surface_distance`):

       w_ik = A exp(-d_ik^2 / (2 sigma^2)),     s_k = sum_i w_ik F_i          [N]

   The FULL force vector is shared, normal and tangential parts alike, so a contact that
   sticks while it is sheared reads shear (MuJoCo's own tactile sensor reads penetration and
   slip speed, hence no shear under stick). A is set so that a contact on a taxel of the
   array's interior puts 100 % of its force on the array (the median over the taxels of
   sum_k w_ik is 1); near the edge part of the load falls beside the array and is not sensed.
2. The taxel's magnet reads its share in its own frame {k} through an uncalibrated,
   anisotropic gain matrix G_k [counts/N]:  r_k = G_k R_Ek^T s_k, with
   G_k = diag(g_s e^{a_kx}, g_s e^{a_ky}, g_n e^{a_kz}) (I + X_k); a ~ N(0, gain_spread^2)
   is the taxel-to-taxel variation of sensitivity, X_k (zero diagonal, entries
   ~ N(0, crosstalk^2)) the cross-talk between axes. A calibrated sensor has G_k = g_n I.
3. Baseline: a residual offset o_k ~ N(0, offset_std^2) left by the tare, plus a slow drift
   b_k(t) (random walk: b_k(t + dt) = b_k(t) + drift_std sqrt(dt) N(0, 1)).
4. White noise n_k ~ N(0, noise_std^2) per sample, and, while a contact slides, a shear
   vibration (``slip_vibration``: stick-slip and texture, from the onset of slip on).
5. Saturation to +-full_scale and quantisation to multiples of ``quantisation`` counts:

       counts_k = q round(clip(r_k + o_k + b_k + n_k, -full_scale, full_scale) / q)

Rate and latency: :meth:`XelaSensor.update` takes a sample when the next sample time of its
grid (period 1/rate_hz from the first call) is due, stamps it with the time of the state it
was given, and delivers it ``latency_s`` later; it returns the latest DELIVERED frame (None
before the first one), which is what a controller holds. All randomness comes from one
``numpy.random.Generator`` seeded by ``settings.seed``: the same calls give the same frames.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, fields

import numpy as np

from qpfinger.exceptions import ConfigError, InputError, require_finite
from qpfinger.tactile.taxel_layout import TaxelLayout
from qpfinger.types import ContactPoint, FloatArray, TactileFrame


@dataclass(frozen=True)
class TactileSensorSettings:
    """Parameters of the simulated uSkin fingertip; defaults and the reasons for them.

    Attributes:
        rate_hz: sampling rate [Hz]. 150: the rate at which the paper logs its uSkin data
            (common uSkin kits run at about 100 Hz).
        latency_s: delay from sampling to delivery [s]. 0.005: one USB/serial transfer plus
            driver and middleware hop, a modelling choice below one sample period.
        kernel_sigma: width sigma of the spreading kernel along the surface [m]. 0.0025: a
            point load on an elastic cover spreads over about its thickness, a few mm for the
            uSkin's silicone; half the taxel pitch (5 mm) makes a point contact excite its
            3-7 nearest taxels, enough for a centroid that is smooth between taxels.
        gain_normal: nominal normal sensitivity g_n [counts/N]. 1000 (1 count = 1 mN on one
            taxel): uSkin readings are raw magnetometer counts with no published force scale
            (the paper's "pseudo-force"); the value only sets the units.
        gain_shear: nominal shear sensitivity g_s [counts/N]. 1500: the magnet of a taxel moves
            more under shear than under the same normal load, silicone being softer in shear
            (G = E/3 for an incompressible elastomer) than in compression; the ratio 1.5 is a
            modelling choice. It biases the uncalibrated force direction towards the tangent.
        gain_spread: standard deviation of the log of each taxel's and axis's gain [-]. 0.10:
            magnet strength and silicone thickness vary from taxel to taxel; a few to ten
            percent is typical of moulded magnet-elastomer arrays (modelling choice).
        crosstalk: standard deviation of the coupling between a taxel's axes [-]. 0.03:
            magnets slightly off-axis under their Hall sensor (modelling choice).
        offset_std: residual offset per axis after the tare [counts]. 3: the tare averages a
            few noisy samples, and the baseline keeps moving (modelling choice).
        drift_std: random-walk drift of the baseline [counts/sqrt(s)]. 1: magnetometer
            readings drift slowly with temperature and the silicone's relaxation; about
            8 counts (8 mN) after a minute (modelling choice).
        noise_std: white noise per axis and sample [counts]. 2: about 2 mN at the nominal
            normal gain, in line with the roughly 1 mN (0.1 gf) detection threshold Xela
            states.
        quantisation: size of one count step [counts]. 1: the readings are integers.
        full_scale: saturation of the reading [counts]. 5000: with gain_normal 1000 the normal
            axis saturates at 5 N on one taxel, above the safe 3 N per taxel of the uSkin, so
            that saturation flags an overload (shear saturates at 3.3 N).
        slip_vibration: shear vibration while the contact slides [-]. 0.3: a sliding
            elastomer contact does not glide smoothly; stick-slip and surface texture modulate
            the friction force by tens of percent at 10^2 Hz, which is how tactile skins sense
            slip. Each sample adds to the shear axes of the taxels under a contact a random
            force of standard deviation slip_vibration |F_t| r(v), with |F_t| the contact's
            tangential load, v its sliding speed and r the onset ramp

                r(v) = clip((v - slip_speed_stick) / (slip_speed_ref - slip_speed_stick), 0, 1),

            shared by the same kernel as the load (modelling choice). Zero while the contact
            sticks. Stick-slip of a soft pad (Baumberger and Caroli, Adv. Phys. 55, 2006;
            Schallamach waves of rubber) drops the friction force by about (mu_s - mu_k) F_n,
            a fraction of |F_t|, at each slip event, whatever the driving speed; the speed
            sets how often: with the pad's tangential stiffness k_t ~ 10^3-10^4 N/m an event
            slips delta = (mu_s - mu_k) F_n / k_t ~ 10 um, so from about 1 mm/s on the events
            come at v / delta ~ 10^2 Hz, about once per 150 Hz sample or faster, and the
            sampled shear fluctuates by their full size. Below that the contact sticks.
        slip_speed_stick: sliding speed below which the contact is taken to stick [m/s].
            0.0005: MuJoCo's soft contact creeps at about 0.2 mm/s under a tangential load
            inside the friction cone (a regularisation artefact, not sliding: a sticking real
            pad only deforms); from about 0.5 mm/s the load is at the cone's edge, where the
            rim of a soft pad slips first (partial slip), and the vibration starts.
        slip_speed_ref: sliding speed at which the vibration is full [m/s]. 0.002 (2 mm/s:
            gross slip, stick-slip events at about the sampling rate or faster, see above).
        calibrated: True gives an ideal, calibrated sensor: every axis of every taxel has
            the gain g_n (no spread, no cross-talk, no shear/normal difference), so
            counts / gain_normal are Newtons. Offset, drift, noise, quantisation, saturation,
            rate and latency stay. False (default): the uncalibrated uSkin of the paper.
        seed: seed of the random generator (gains, offsets, drift, noise) [-]. 0.
    """

    rate_hz: float = 150.0
    latency_s: float = 0.005
    kernel_sigma: float = 0.0025
    gain_normal: float = 1000.0
    gain_shear: float = 1500.0
    gain_spread: float = 0.10
    crosstalk: float = 0.03
    offset_std: float = 3.0
    drift_std: float = 1.0
    noise_std: float = 2.0
    quantisation: float = 1.0
    full_scale: float = 5000.0
    slip_vibration: float = 0.3
    slip_speed_stick: float = 0.0005
    slip_speed_ref: float = 0.002
    calibrated: bool = False
    seed: int = 0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name in ("calibrated", "seed"):
                continue
            if not isinstance(v, int | float) or not math.isfinite(v):
                raise ConfigError(
                    f"tactile sensor setting {f.name} must be a finite number, got {v!r}"
                )
        positive = (
            "rate_hz",
            "kernel_sigma",
            "gain_normal",
            "gain_shear",
            "full_scale",
            "slip_speed_ref",
        )
        for name in positive:
            if getattr(self, name) <= 0:
                raise ConfigError(
                    f"tactile sensor setting {name} must be > 0, got {getattr(self, name)}"
                )
        non_negative = (
            "latency_s",
            "gain_spread",
            "crosstalk",
            "offset_std",
            "drift_std",
            "noise_std",
            "quantisation",
            "slip_vibration",
            "slip_speed_stick",
        )
        for name in non_negative:
            if getattr(self, name) < 0:
                raise ConfigError(
                    f"tactile sensor setting {name} must be >= 0, got {getattr(self, name)}"
                )
        if self.slip_speed_ref <= self.slip_speed_stick:
            raise ConfigError(
                f"tactile sensor setting slip_speed_ref ({self.slip_speed_ref} m/s) must exceed "
                f"slip_speed_stick ({self.slip_speed_stick} m/s)"
            )
        if not isinstance(self.seed, int) or isinstance(self.seed, bool):
            raise ConfigError(f"tactile sensor setting seed must be an integer, got {self.seed!r}")


class XelaSensor:
    """One simulated uSkin fingertip (see the module docstring for the model).

    Args:
        layout: the fingertip's taxel layout; its ``surface`` (the capsule) is used to put
            contact points on the skin and to measure distances along it (without a surface,
            contact points are used as given and distances are straight lines).
        settings: sensor parameters (default :class:`TactileSensorSettings`).

    Attributes:
        finger: the fingertip's finger.
        gain_matrices: (n, 3, 3) true gain matrices G_k [counts/N]: r_k = G_k f_k, f_k the
            force share in {k}. They are what a calibration against a reference force sensor
            would find; pass them to the estimator to get Newtons from an uncalibrated sensor.
    """

    def __init__(self, layout: TaxelLayout, settings: TactileSensorSettings | None = None) -> None:
        self.layout = layout
        self.settings = settings or TactileSensorSettings()
        self.finger = layout.finger
        s = self.settings
        n = layout.n_taxels
        self._n = n
        self._P = np.ascontiguousarray(layout.positions)
        self._surface = layout.surface
        self._inv_2s2 = 1.0 / (2.0 * s.kernel_sigma**2)
        self._two_r = 2.0 * layout.surface.radius if layout.surface is not None else 0.0
        # kernel amplitude: a contact on an interior taxel shares 100 % of its force
        d = self._distance(self._P)
        self._amplitude = 1.0 / float(np.median(np.exp(-(d**2) * self._inv_2s2).sum(axis=1)))
        rng = np.random.default_rng(s.seed)
        if s.calibrated:
            G = np.broadcast_to(s.gain_normal * np.eye(3), (n, 3, 3)).copy()
        else:
            nominal = np.array([s.gain_shear, s.gain_shear, s.gain_normal])
            diag = nominal * np.exp(s.gain_spread * rng.standard_normal((n, 3)))
            X = s.crosstalk * rng.standard_normal((n, 3, 3))
            X[:, [0, 1, 2], [0, 1, 2]] = 0.0
            G = diag[:, :, None] * (np.eye(3) + X)
        self.gain_matrices: FloatArray = G
        # counts_k = G_k R_Ek^T s_k: one (n, 3, 3) matrix per taxel
        self._M = np.ascontiguousarray(np.einsum("kij,klj->kil", G, layout.rotations))
        self._offset0 = s.offset_std * rng.standard_normal((n, 3))
        self._N_taxel = np.ascontiguousarray(layout.rotations[:, :, 2])  # (n, 3) normals in {E}
        self._shear_gain = s.gain_normal if s.calibrated else s.gain_shear  # [counts/N]
        self._rng_state = rng.bit_generator.state
        self._rng = rng
        self.reset()

    # -- state -------------------------------------------------------------------------
    def reset(self) -> None:
        """Back to the state just after construction: same offsets, drift and noise sequence,
        no sample taken, nothing in flight."""
        self._rng.bit_generator.state = self._rng_state
        self._offset = self._offset0.copy()
        self._drift = np.zeros((self._n, 3))
        self._t_last_sample: float | None = None
        self._t_last_call = -math.inf
        self._next_sample = -math.inf
        self._grid0 = 0.0
        self._in_flight: deque[TactileFrame] = deque()
        self._latest: TactileFrame | None = None
        self.samples_taken = 0

    def tare(self) -> None:
        """Zero the baseline (offset and drift), as the uSkin software does on request; the
        residual offset is drawn again from ``offset_std``."""
        self._offset = self.settings.offset_std * self._rng.standard_normal((self._n, 3))
        self._drift[:] = 0.0

    @property
    def latest(self) -> TactileFrame | None:
        """The latest delivered frame (None before the first delivery)."""
        return self._latest

    @property
    def next_sample_time(self) -> float:
        """Time [s] at which :meth:`update` takes its next sample (-inf before the first)."""
        return self._next_sample

    @property
    def period(self) -> float:
        """Sampling period [s]."""
        return 1.0 / self.settings.rate_hz

    def calibration_gains(self) -> FloatArray:
        """(n, 3, 3) gain matrices G_k [counts/N] (a copy), for the estimator's ``gains``."""
        return self.gain_matrices.copy()

    # -- model -------------------------------------------------------------------------
    def _distance(self, points_E: FloatArray) -> FloatArray:
        """(m, n) distances along the surface from points (m, 3) to the taxels [m]."""
        diff = points_E[:, None, :] - self._P[None, :, :]
        chord = np.sqrt(np.einsum("mkj,mkj->mk", diff, diff))
        if self._two_r > 0.0:
            return self._two_r * np.arcsin(np.minimum(chord / self._two_r, 1.0))
        return chord

    def force_shares(
        self, contacts: list[ContactPoint], p_tip: FloatArray, R_WE: FloatArray
    ) -> FloatArray:
        """(n, 3) force share s_k of each taxel, in {E} [N] (step 1 of the model, no noise).

        Args:
            contacts: ground-truth contacts of this fingertip, in {W}.
            p_tip: fingertip frame origin in {W} [m].
            R_WE: rotation of {E} in {W}.
        """
        w, frc_E, _ = self._kernel(contacts, p_tip, R_WE)
        return np.asarray(w.T @ frc_E)

    def _kernel(
        self, contacts: list[ContactPoint], p_tip: FloatArray, R_WE: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Kernel weights w (m, n), contact forces in {E} (m, 3) and slip speeds (m,)."""
        m = len(contacts)
        if m == 0:
            return np.zeros((0, self._n)), np.zeros((0, 3)), np.zeros(0)
        pos = np.empty((m, 3))
        frc = np.empty((m, 3))
        try:
            for i, c in enumerate(contacts):
                pos[i] = c.position
                frc[i] = c.force
        except (AttributeError, TypeError, ValueError) as exc:
            raise InputError(
                f"contacts of {self.finger} must be ContactPoints with 3-vector position and "
                f"force: {exc}"
            ) from exc
        if not (np.isfinite(pos).all() and np.isfinite(frc).all()):
            raise InputError(f"contact positions and forces of {self.finger} must be finite")
        pos_E = (pos - p_tip) @ R_WE  # rows: R_WE^T (p - p_tip)
        frc_E = frc @ R_WE
        if self._surface is not None:
            pos_E, _ = self._surface.closest_point(pos_E)
        w = self._amplitude * np.exp(-(self._distance(pos_E) ** 2) * self._inv_2s2)
        slip = np.array([float(c.slip_speed) for c in contacts])
        return w, frc_E, np.where(np.isfinite(slip), slip, 0.0)

    def ideal_counts(
        self, contacts: list[ContactPoint], p_tip: FloatArray, R_WE: FloatArray
    ) -> FloatArray:
        """(n, 3) noiseless, unsaturated readings G_k R_Ek^T s_k [counts] (steps 1-2)."""
        p, R = self._check_pose(p_tip, R_WE)
        share = self.force_shares(contacts, p, R)
        return np.einsum("kij,kj->ki", self._M, share)

    def measure(
        self, t: float, contacts: list[ContactPoint], p_tip: FloatArray, R_WE: FloatArray
    ) -> TactileFrame:
        """Take one sample NOW, from the state at time ``t`` [s] (no rate, no queue).

        The drift advances by the time since the previous sample. The frame's ``received``
        time is ``t + latency_s``.
        """
        p, R = self._check_pose(p_tip, R_WE)
        s = self.settings
        w, frc_E, slip = self._kernel(contacts, p, R)
        counts = np.einsum("kij,kj->ki", self._M, w.T @ frc_E)
        if s.slip_vibration > 0.0 and np.any(slip > s.slip_speed_stick):
            counts += self._slip_vibration(w, frc_E, slip)
        if self._t_last_sample is not None and s.drift_std > 0.0:
            dt = max(t - self._t_last_sample, 0.0)
            self._drift += (s.drift_std * math.sqrt(dt)) * self._rng.standard_normal((self._n, 3))
        self._t_last_sample = t
        counts += self._offset
        counts += self._drift
        if s.noise_std > 0.0:
            counts += s.noise_std * self._rng.standard_normal((self._n, 3))
        np.clip(counts, -s.full_scale, s.full_scale, out=counts)
        if s.quantisation > 0.0:
            counts = np.round(counts / s.quantisation) * s.quantisation
        self.samples_taken += 1
        return TactileFrame(
            timestamp=t, finger=self.finger, counts=counts, received=t + s.latency_s
        )

    def _slip_vibration(self, w: FloatArray, frc_E: FloatArray, slip: FloatArray) -> FloatArray:
        """(n, 3) shear vibration of sliding contacts [counts] (see ``slip_vibration``)."""
        s = self.settings
        amp = np.zeros(len(slip))
        v0, inv_dv = s.slip_speed_stick, 1.0 / (s.slip_speed_ref - s.slip_speed_stick)
        for i in range(len(slip)):
            ramp = min(max((slip[i] - v0) * inv_dv, 0.0), 1.0)
            if ramp == 0.0:
                continue
            # tangential load about the surface normal under the contact (kernel-weighted)
            n_i = self._N_taxel.T @ w[i]
            nn = float(np.linalg.norm(n_i))
            f = frc_E[i]
            f_t = f - (f @ n_i) * n_i / (nn * nn) if nn > 0 else f
            amp[i] = s.slip_vibration * float(np.linalg.norm(f_t)) * ramp
        std = w.T @ amp  # [N] per taxel
        out = np.zeros((self._n, 3))
        out[:, :2] = (std * self._shear_gain)[:, None] * self._rng.standard_normal((self._n, 2))
        return out

    def update(
        self, t: float, contacts: list[ContactPoint], p_tip: FloatArray, R_WE: FloatArray
    ) -> TactileFrame | None:
        """Advance the sensor to time ``t`` [s] and return the latest delivered frame.

        Call it as often as the simulation allows (every physics step or control tick), with
        the fingertip's contacts and pose at ``t``. A sample is taken when the next time of
        the sampling grid (first call, then every 1/rate_hz) has come; it is delivered at
        ``timestamp + latency_s``. If calls are coarser than the grid, one sample is taken per
        call and the grid skips ahead (no made-up samples).

        Returns:
            The latest frame whose ``received`` time is <= t, or None before the first.

        Raises:
            InputError: ``t`` not finite or earlier than the previous call (call
                :meth:`reset` to start again), or a bad pose or contact.
        """
        if not math.isfinite(t):
            raise InputError(f"time t must be finite, got {t}")
        if t < self._t_last_call:
            raise InputError(
                f"time went backwards ({t} s after {self._t_last_call} s); call reset() first"
            )
        self._t_last_call = t
        eps = 1e-9
        if t >= self._next_sample - eps:
            if self._next_sample == -math.inf:
                self._grid0 = t
            self._in_flight.append(self.measure(t, contacts, p_tip, R_WE))
            k = math.floor((t - self._grid0) * self.settings.rate_hz + eps) + 1
            self._next_sample = self._grid0 + k / self.settings.rate_hz
        while self._in_flight and self._in_flight[0].received <= t + eps:
            self._latest = self._in_flight.popleft()
        return self._latest

    def _check_pose(self, p_tip: FloatArray, R_WE: FloatArray) -> tuple[FloatArray, FloatArray]:
        p = np.asarray(p_tip, dtype=float)
        R = np.asarray(R_WE, dtype=float)
        if p.shape != (3,) or R.shape != (3, 3):
            raise InputError(
                f"p_tip must have shape (3,) and R_WE (3, 3), got {p.shape} and {R.shape}"
            )
        if not (np.isfinite(p).all() and np.isfinite(R).all()):
            require_finite("p_tip", p)
            require_finite("R_WE", R)
        return p, R
