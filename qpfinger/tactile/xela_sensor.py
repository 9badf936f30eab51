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
   The silicone is not linear (``stiffening``, ``hysteresis``): with c_k = max(n_k . s_k, 0)
   the normal load on taxel k [N] (n_k its normal in {E}), a per-taxel play operator with a
   width proportional to the load

       p_k <- clip(p_k, (1 - eta) c_k, (1 + eta) c_k)          (p_k = 0 at rest)

   lags the load on unloading (rate-independent hysteresis: the loading branch reads
   (1 - eta) c_k, the unloading branch up to (1 + eta) c_k, a loop of area > 0 for any cycle),
   and the compressed silicone stiffens, so that the reading grows sub-linearly with load:

       r_k = (1 + kappa dT) G_k R_Ek^T s_k h_k,   h_k = (p_k / c_k) / (1 + beta_k p_k)

   (h_k = 1 when c_k = 0). Along the normal the reading is g_n p_k / (1 + beta_k p_k), strictly
   increasing in p_k (monotonic, concave). beta_k = stiffening exp(stiffening_spread z_k),
   z_k ~ N(0, 1). kappa = ``gain_tempco`` is the temperature coefficient of the gain and dT
   the temperature deviation of step 3.
3. Baseline: a residual offset o_k ~ N(0, offset_std^2) left by the tare, a slow drift
   b_k(t) (random walk: b_k(t + dt) = b_k(t) + drift_std sqrt(dt) N(0, 1)), and the
   temperature drift d_k (dT(t) - dT_tare), d_k ~ N(0, offset_tempco^2) per taxel and axis
   [counts/K]. The temperature deviation dT(t) [K] is one Ornstein-Uhlenbeck process per
   fingertip (stationary standard deviation ``temperature_std``, time constant
   ``temperature_time_constant``, exact discretisation
   dT <- dT e^{-dt/tau} + temperature_std sqrt(1 - e^{-2 dt/tau}) N(0, 1)), clipped to
   +-3 temperature_std: slow, random, and bounded.
4. White noise n_k ~ N(0, noise_std^2) per sample, and, while a contact slides, a shear
   vibration (``slip_vibration``: stick-slip and texture, from the onset of slip on).
5. Saturation to +-full_scale and quantisation to multiples of ``quantisation`` counts:

       counts_k = q round(clip(r_k + o_k + b_k + d_k dT + n_k, -full_scale, full_scale) / q)

The ideal sensor (``calibrated = True``) has unit gains (g_n on every axis), no stiffening, no
hysteresis and no temperature effects; its random stream and frames are those of the linear
model.

Rate and latency: :meth:`XelaSensor.update` takes a sample when the next sample time of its
grid (period 1/rate_hz from the first call) is due, stamps it with the time of the state it
was given, and delivers it ``latency_s`` later; it returns the latest DELIVERED frame (None
before the first one), which is what a controller holds. All randomness comes from one
``numpy.random.Generator`` seeded by ``settings.seed``: the same calls give the same frames.

The per-sample arithmetic is three compiled kernels: :func:`_share_kernel` (steps 1-2 without
the silicone's non-linearity, and the level of the slip vibration, no random numbers),
:func:`_response_kernel` (stiffening and hysteresis, the per-taxel state) and
:func:`_sample_kernel` (steps 3-5). The
validation, the error messages, the random draws (with the sensor's Generator, between the
two kernels, so that a rejected input draws nothing) and the returned frames stay in Python.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, fields

import numpy as np

from qpfinger.exceptions import ConfigError, InputError, require_finite
from qpfinger.jit import kernel
from qpfinger.tactile.sensor_spec import SensorSpec
from qpfinger.tactile.taxel_layout import TaxelLayout
from qpfinger.types import ContactPoint, FloatArray, TactileFrame

_TEMPERATURE_BOUND = 3.0
"""The temperature deviation is clipped to +-this x ``temperature_std``."""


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
            0.0005: a sticking pad only deforms (without MuJoCo's no-slip solver its soft
            contact creeps at about 0.2 mm/s inside the friction cone, a regularisation
            artefact; the scenes run the no-slip solver); from about 0.5 mm/s the load is at
            the cone's edge, where the rim of a soft pad slips first (partial slip), and the
            vibration starts.
        slip_speed_ref: sliding speed at which the vibration is full [m/s]. 0.002 (2 mm/s:
            gross slip, stick-slip events at about the sampling rate or faster, see above).
        stiffening: nominal stiffening beta of the silicone under compression [1/N]. 0.2:
            the normal reading of a taxel is g_n c / (1 + beta c) for a normal load c on it,
            17 % below linear at 1 N and 38 % at 3 N (the safe load). uSkin's published
            load curves are non-linear at high loads (Tomo et al., Sensors 2016; RA-L 2018)
            without a closed form; an elastomer layer stiffens as it is compressed, and the
            1/(1 + beta c) form (a displacement that saturates) is our modelling choice.
        stiffening_spread: standard deviation of the log of beta across taxels [-]. 0.2
            (modelling choice, like ``gain_spread``: silicone thickness varies).
        hysteresis: relative half-width eta of the loading/unloading loop [-]. 0.02: the
            unloading branch reads up to 4 % of the load above the loading branch. Tomo et
            al. report hysteresis for uSkin (more with 3D-printed silicone) but publish no
            percentage (FACTS.md): the value and the model (a play operator whose width is
            proportional to the load, rate-independent) are our choice.
        temperature_std: stationary standard deviation of the temperature deviation dT [K].
            1.5: a fingertip warms up and cools by a few kelvin with the motors and contact
            (modelling choice; Tomo et al. compensate a temperature drift with the chip's
            temperature sensor, which this sensor does not report). dT is clipped to +-3x.
        temperature_time_constant: correlation time of dT [s]. 300 (minutes; modelling
            choice).
        gain_tempco: relative change of every gain per kelvin [1/K]. -0.0012: the reversible
            temperature coefficient of the remanence of NdFeB magnets (about -0.12 %/K),
            the magnets whose field the uSkin's Hall chips read.
        offset_tempco: standard deviation of each taxel's and axis's offset change per kelvin
            [counts/K]. 2 (modelling choice: Hall-sensor offset drift, a few counts per K).
        calibrated: True gives an ideal, calibrated sensor: every axis of every taxel has
            the gain g_n (no spread, no cross-talk, no shear/normal difference), linear, no
            hysteresis, no temperature effects, so counts / gain_normal are Newtons. Offset,
            drift, noise, quantisation, saturation, rate and latency stay. False (default):
            the uncalibrated uSkin, with every effect above.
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
    stiffening: float = 0.2
    stiffening_spread: float = 0.2
    hysteresis: float = 0.02
    temperature_std: float = 1.5
    temperature_time_constant: float = 300.0
    gain_tempco: float = -0.0012
    offset_tempco: float = 2.0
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
            "temperature_time_constant",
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
            "stiffening",
            "stiffening_spread",
            "hysteresis",
            "temperature_std",
            "offset_tempco",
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
        if self.hysteresis >= 0.5:
            raise ConfigError(
                f"tactile sensor setting hysteresis must be in [0, 0.5), got {self.hysteresis}"
            )
        worst = abs(self.gain_tempco) * _TEMPERATURE_BOUND * self.temperature_std
        if worst >= 0.5:
            raise ConfigError(
                "tactile sensor settings gain_tempco and temperature_std change the gain by "
                f"{worst:.0%} at the temperature bound ({_TEMPERATURE_BOUND:g} x "
                "temperature_std); it must stay below 50 %"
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
        gain_matrices: (n, 3, 3) true gain matrices G_k [counts/N]: r_k = G_k f_k h_k, f_k
            the force share in {k}, h_k the silicone's factor (1 at small loads and for the
            ideal sensor). Passed to the estimator they give Newtons from an uncalibrated
            sensor up to its stiffening, hysteresis and temperature drift (an oracle: a
            calibration has to find them, see :mod:`qpfinger.calibration`).
        stiffening: (n,) stiffening beta_k of each taxel [1/N] (zeros for the ideal sensor).
    """

    def __init__(self, layout: TaxelLayout, settings: TactileSensorSettings | None = None) -> None:
        self.layout = layout
        self.settings = settings or TactileSensorSettings()
        self.finger = layout.finger
        s = self.settings
        n = layout.n_taxels
        self._n = n
        self._P = np.ascontiguousarray(layout.positions, dtype=np.float64)
        surface = layout.surface
        inv_2s2 = 1.0 / (2.0 * s.kernel_sigma**2)
        two_r = 2.0 * surface.radius if surface is not None else 0.0
        # kernel amplitude: a contact on an interior taxel shares 100 % of its force
        w_taxels = np.empty((n, n))
        _weights_into(self._P, n, self._P, two_r, inv_2s2, 1.0, w_taxels)
        amplitude = 1.0 / float(np.median(w_taxels.sum(axis=1)))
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
        # the silicone's non-linearity and the temperature: drawn for the uncalibrated sensor
        # only (the ideal sensor keeps the random stream of the linear model)
        if s.calibrated:
            self.stiffening: FloatArray = np.zeros(n)
            self._tempco = np.zeros((n, 3))
            self._temperature0 = 0.0
        else:
            self.stiffening = s.stiffening * np.exp(s.stiffening_spread * rng.standard_normal(n))
            self._tempco = s.offset_tempco * rng.standard_normal((n, 3))
            bound = _TEMPERATURE_BOUND * s.temperature_std
            self._temperature0 = min(max(s.temperature_std * rng.standard_normal(), -bound), bound)
        self._eta = 0.0 if s.calibrated else s.hysteresis
        self._nonlinear = not s.calibrated and (s.stiffening > 0.0 or s.hysteresis > 0.0)
        self._thermal = not s.calibrated and s.temperature_std > 0.0
        self._N_taxel = np.ascontiguousarray(layout.rotations[:, :, 2])  # (n, 3) normals in {E}
        self._shear_gain = s.gain_normal if s.calibrated else s.gain_shear  # [counts/N]
        # constants of the share kernel (see _share_kernel)
        self._par = np.array(
            [
                surface.radius if surface is not None else 0.0,
                surface.half_length if surface is not None else 0.0,
                surface.centre_z if surface is not None else 0.0,
                two_r,
                amplitude,
                inv_2s2,
                s.slip_speed_stick,
                1.0 / (s.slip_speed_ref - s.slip_speed_stick),
                s.slip_vibration,
            ]
        )
        # per-call buffers: contacts (grown on demand), shares, readings, random draws
        self._grow(4)
        self._share = np.empty((n, 3))
        self._ideal = np.empty((n, 3))
        self._std = np.empty(n)
        self._z_slip = np.empty((n, 2))
        self._z_drift = np.empty((n, 3))
        self._z_noise = np.empty((n, 3))
        self._rng_state = rng.bit_generator.state
        self._rng = rng
        self.reset()

    def _grow(self, capacity: int) -> None:
        """(Re)allocate the contact buffers for up to ``capacity`` contacts."""
        self._cap = capacity
        self._pos = np.empty((capacity, 3))
        self._frc = np.empty((capacity, 3))
        self._slip = np.empty(capacity)
        self._frc_E = np.empty((capacity, 3))
        self._w = np.empty((capacity, self._n))

    # -- state -------------------------------------------------------------------------
    def reset(self) -> None:
        """Back to the state just after construction: same offsets, drift and noise sequence,
        no sample taken, nothing in flight."""
        self._rng.bit_generator.state = self._rng_state
        self._offset = self._offset0.copy()
        self._drift = np.zeros((self._n, 3))
        self._play = np.zeros(self._n)  # hysteresis state p_k [N]: at rest
        self._temperature = self._temperature0
        self._temperature_tare = self._temperature0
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
        self._temperature_tare = self._temperature

    @property
    def temperature(self) -> float:
        """The temperature deviation dT from the reference temperature now [K] (0 for the
        ideal sensor); bounded by +-3 ``temperature_std``."""
        return self._temperature

    @property
    def hysteresis_state(self) -> FloatArray:
        """(n,) play-operator state p_k of the taxels [N] (a copy; zeros at rest)."""
        return self._play.copy()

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

    @property
    def spec(self) -> SensorSpec:
        """What a controller knows of this sensor (rate, taxels, saturation, noise, latency):
        the same data a real Xela stream provides."""
        s = self.settings
        return SensorSpec(
            float(s.rate_hz), int(self.layout.n_taxels), float(s.full_scale),
            float(s.noise_std), float(s.latency_s),
        )  # fmt: skip

    def calibration_gains(self) -> FloatArray:
        """(n, 3, 3) gain matrices G_k [counts/N] (a copy), for the estimator's ``gains``: the
        small-load slope of the uncalibrated sensor at the reference temperature (its
        stiffening and hysteresis are not in them)."""
        return self.gain_matrices.copy()

    # -- model -------------------------------------------------------------------------
    def force_shares(
        self, contacts: list[ContactPoint], p_tip: FloatArray, R_WE: FloatArray
    ) -> FloatArray:
        """(n, 3) force share s_k of each taxel, in {E} [N] (step 1 of the model, no noise).

        Args:
            contacts: ground-truth contacts of this fingertip, in {W}.
            p_tip: fingertip frame origin in {W} [m].
            R_WE: rotation of {E} in {W}.
        """
        p, R = self._pose_arrays(p_tip, R_WE)
        self._shares(contacts, p, R, check_pose=False, vibration=False)
        return self._share.copy()

    def ideal_counts(
        self, contacts: list[ContactPoint], p_tip: FloatArray, R_WE: FloatArray
    ) -> FloatArray:
        """(n, 3) noiseless, unsaturated readings G_k R_Ek^T s_k h_k [counts] (steps 1-2) of
        the load applied from rest (the loading branch, p_k = (1 - eta) c_k) at the reference
        temperature (dT = 0); the sensor's state is not changed."""
        p, R = self._pose_arrays(p_tip, R_WE)
        self._shares(contacts, p, R, check_pose=True, vibration=False)
        if self._nonlinear:
            _response_kernel(
                self._share, self._N_taxel, self.stiffening, self._eta, np.zeros(self._n), False,
                self._ideal,
            )  # fmt: skip
        return self._ideal.copy()

    def measure(
        self, t: float, contacts: list[ContactPoint], p_tip: FloatArray, R_WE: FloatArray
    ) -> TactileFrame:
        """Take one sample NOW, from the state at time ``t`` [s] (no rate, no queue).

        The drift advances by the time since the previous sample. The frame's ``received``
        time is ``t + latency_s``.
        """
        p, R = self._pose_arrays(p_tip, R_WE)
        s = self.settings
        # validation and the deterministic part first: a bad input raises before any draw
        vibration = self._shares(contacts, p, R, check_pose=True, vibration=True)
        if self._nonlinear:  # stiffening and hysteresis: the taxels' state moves on
            _response_kernel(
                self._share, self._N_taxel, self.stiffening, self._eta, self._play, True,
                self._ideal,
            )  # fmt: skip
        # the random numbers, in the order of the model: slip vibration, drift, noise, then
        # the temperature
        rng = self._rng
        if vibration:
            rng.standard_normal(out=self._z_slip)
        last = self._t_last_sample
        drift = last is not None and s.drift_std > 0.0
        drift_step = 0.0
        if last is not None and drift:
            dt = max(t - last, 0.0)
            drift_step = s.drift_std * math.sqrt(dt)
            rng.standard_normal(out=self._z_drift)
        self._t_last_sample = t
        noise = s.noise_std > 0.0
        if noise:
            rng.standard_normal(out=self._z_noise)
        gain_factor = 1.0
        temperature_offset = 0.0
        if self._thermal:
            if last is not None:
                decay = math.exp(-max(t - last, 0.0) / s.temperature_time_constant)
                step = s.temperature_std * math.sqrt(1.0 - decay * decay)
                bound = _TEMPERATURE_BOUND * s.temperature_std
                value = self._temperature * decay + step * rng.standard_normal()
                self._temperature = min(max(value, -bound), bound)
            gain_factor = 1.0 + s.gain_tempco * self._temperature
            temperature_offset = self._temperature - self._temperature_tare
        counts = np.empty((self._n, 3))
        _sample_kernel(
            self._ideal,
            vibration,
            self._std,
            self._shear_gain,
            self._z_slip,
            drift,
            drift_step,
            self._z_drift,
            self._drift,
            self._offset,
            noise,
            s.noise_std,
            self._z_noise,
            self._thermal,
            gain_factor,
            self._tempco,
            temperature_offset,
            s.full_scale,
            s.quantisation,
            counts,
        )
        self.samples_taken += 1
        return TactileFrame(
            timestamp=t, finger=self.finger, counts=counts, received=t + s.latency_s
        )

    def _shares(
        self,
        contacts: list[ContactPoint],
        p: FloatArray,
        R: FloatArray,
        check_pose: bool,
        vibration: bool,
    ) -> bool:
        """Steps 1-2 of the model into the buffers ``_share`` and ``_ideal`` (and, with
        ``vibration``, the per-taxel vibration level ``_std``); True when the slip vibration
        is on (``slip_vibration`` > 0 and a contact slides faster than ``slip_speed_stick``).

        Raises, in this order: a non-finite pose (with ``check_pose``), contacts that are not
        ContactPoints with 3-vector position and force, non-finite contact positions or forces,
        then whatever reading a slip speed as a float raises.
        """
        m = len(contacts)
        if m > self._cap:
            self._grow(m)
        pos, frc, slip = self._pos, self._frc, self._slip
        try:
            for i, c in enumerate(contacts):
                pos[i] = c.position
                frc[i] = c.force
        except (AttributeError, TypeError, ValueError) as exc:
            if check_pose:
                _require_finite_pose(p, R)
            raise InputError(
                f"contacts of {self.finger} must be ContactPoints with 3-vector position and "
                f"force: {exc}"
            ) from exc
        try:
            for i, c in enumerate(contacts):
                slip[i] = float(c.slip_speed)
        except Exception:
            if check_pose:
                _require_finite_pose(p, R)
            self._require_finite_contacts(m)
            raise
        status = _share_kernel(
            p,
            R,
            pos,
            frc,
            slip,
            m,
            check_pose,
            vibration,
            self._P,
            self._N_taxel,
            self._M,
            self._par,
            self._frc_E,
            self._w,
            self._share,
            self._ideal,
            self._std,
        )
        if status == _POSE_NOT_FINITE:
            _require_finite_pose(p, R)
        if status == _CONTACT_NOT_FINITE:
            self._require_finite_contacts(m)
        return status == _VIBRATING

    def _require_finite_contacts(self, m: int) -> None:
        if not (np.isfinite(self._pos[:m]).all() and np.isfinite(self._frc[:m]).all()):
            raise InputError(f"contact positions and forces of {self.finger} must be finite")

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

    @staticmethod
    def _pose_arrays(p_tip: FloatArray, R_WE: FloatArray) -> tuple[FloatArray, FloatArray]:
        """The pose as C-contiguous float64 arrays of shapes (3,) and (3, 3) (finiteness is
        checked by the share kernel)."""
        p = np.asarray(p_tip, dtype=float)
        R = np.asarray(R_WE, dtype=float)
        if p.shape != (3,) or R.shape != (3, 3):
            raise InputError(
                f"p_tip must have shape (3,) and R_WE (3, 3), got {p.shape} and {R.shape}"
            )
        return np.ascontiguousarray(p), np.ascontiguousarray(R)


def _require_finite_pose(p: FloatArray, R: FloatArray) -> None:
    """Raise the InputError of a non-finite fingertip pose (nothing when it is finite)."""
    if not (np.isfinite(p).all() and np.isfinite(R).all()):
        require_finite("p_tip", p)
        require_finite("R_WE", R)


# -- compiled kernels ---------------------------------------------------------------------
# status codes of _share_kernel
_STILL, _VIBRATING, _POSE_NOT_FINITE, _CONTACT_NOT_FINITE = range(4)
# entries of the constants vector XelaSensor._par
_RADIUS, _HALF_LENGTH, _CENTRE_Z, _TWO_R, _AMPLITUDE, _INV_2S2, _V_STICK, _INV_DV, _SLIP_VIB = (
    range(9)
)


@kernel
def _weights_into(
    points: FloatArray,
    m: int,
    P: FloatArray,
    two_r: float,
    inv_2s2: float,
    amplitude: float,
    w: FloatArray,
) -> None:
    """Spreading weights of m points on the n taxels, into ``w[:m]`` (m, n) [-].

    For point i (``points[i]``, in {E} [m]) and taxel k (``P[k]``, {E} [m]), with the chord
    c_ik = |points_i - P_k| [m]:

        d_ik = 2r asin(min(c_ik / 2r, 1))   (``two_r`` = 2r > 0: distance along the capsule)
        d_ik = c_ik                          (``two_r`` = 0: no surface, straight line)
        w_ik = amplitude exp(-d_ik^2 inv_2s2),   inv_2s2 = 1 / (2 sigma^2) [1/m^2].
    """
    n = P.shape[0]
    for i in range(m):
        x, y, z = points[i, 0], points[i, 1], points[i, 2]
        for k in range(n):
            d0 = x - P[k, 0]
            d1 = y - P[k, 1]
            d2 = z - P[k, 2]
            d = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
            if two_r > 0.0:
                u = d / two_r
                if u > 1.0:  # NaN stays NaN
                    u = 1.0
                d = two_r * math.asin(u)
            w[i, k] = amplitude * math.exp(-(d * d) * inv_2s2)


@kernel
def _share_kernel(
    p: FloatArray,
    R: FloatArray,
    pos: FloatArray,
    frc: FloatArray,
    slip: FloatArray,
    m: int,
    check_pose: bool,
    vibration: bool,
    P: FloatArray,
    N: FloatArray,
    M: FloatArray,
    par: FloatArray,
    frc_E: FloatArray,
    w: FloatArray,
    share: FloatArray,
    ideal: FloatArray,
    std: FloatArray,
) -> int:
    """Steps 1-2 of the model (no random numbers): validation, spreading and gains.

    Inputs: fingertip pose ``p`` (3,) [m] and ``R`` = R_WE (3, 3); the first m rows of the
    contacts' ``pos`` (m, 3) [m] and ``frc`` (m, 3) [N] in {W} and their ``slip`` speeds
    [m/s]; taxel positions ``P`` (n, 3) [m] and normals ``N`` (n, 3) in {E}; the reading
    matrices ``M[k]`` = G_k R_Ek^T (n, 3, 3) [counts/N]; constants ``par`` (see ``_RADIUS``
    ... ``_SLIP_VIB``: capsule radius, half-length and centre [m], 2r (0 without a surface),
    kernel amplitude, 1/(2 sigma^2) [1/m^2], slip_speed_stick [m/s],
    1/(slip_speed_ref - slip_speed_stick) [s/m], slip_vibration [-]).

    The maths, for contact i and taxel k:

    * contact point and force in {E}: c_i = R^T (pos_i - p), F_i = R^T frc_i, into
      ``frc_E[i]``; with a surface, c_i moves to the closest capsule point a + r u/|u|,
      u = c_i - a, a the closest point of the capsule's axis segment (u = +x on the axis).
    * weights ``w[i, k]`` (:func:`_weights_into`); shares s_k = sum_i w_ik F_i into
      ``share[k]`` [N]; readings r_k = M_k s_k into ``ideal[k]`` [counts].
    * with ``vibration`` and a sliding contact: ramp_i = clip((v_i - v_stick) / dv, 0, 1)
      (a non-finite slip speed counts as 0), n_i = sum_k w_ik N_k, tangential load
      f_t = F_i - (F_i . n_i) n_i / |n_i|^2 (F_i when n_i = 0), amplitude
      a_i = slip_vibration |f_t| ramp_i [N]; ``std[k]`` = sum_i w_ik a_i [N], the standard
      deviation of the shear vibration of taxel k (before the shear gain).

    Returns:
        0: done, no vibration; 1: done, ``std`` holds the vibration (``vibration`` was asked,
        slip_vibration > 0 and a slip speed exceeds v_stick); 2: ``p`` or ``R`` not finite
        (only with ``check_pose``; nothing computed); 3: a contact position or force not
        finite (nothing computed).
    """
    if check_pose:
        for a in range(3):
            if not math.isfinite(p[a]):
                return _POSE_NOT_FINITE
            for b in range(3):
                if not math.isfinite(R[a, b]):
                    return _POSE_NOT_FINITE
    for i in range(m):
        for a in range(3):
            if not (math.isfinite(pos[i, a]) and math.isfinite(frc[i, a])):
                return _CONTACT_NOT_FINITE
    n = P.shape[0]
    radius, half_length, centre_z = par[_RADIUS], par[_HALF_LENGTH], par[_CENTRE_Z]
    two_r = par[_TWO_R]
    # contact points in {E}, projected onto the skin (a small local array)
    pts = np.empty((m, 3))
    for i in range(m):
        d0 = pos[i, 0] - p[0]
        d1 = pos[i, 1] - p[1]
        d2 = pos[i, 2] - p[2]
        for j in range(3):
            pts[i, j] = d0 * R[0, j] + d1 * R[1, j] + d2 * R[2, j]
            frc_E[i, j] = frc[i, 0] * R[0, j] + frc[i, 1] * R[1, j] + frc[i, 2] * R[2, j]
        if two_r > 0.0:
            zc = pts[i, 2] - centre_z
            if zc < -half_length:
                zc = -half_length
            elif zc > half_length:
                zc = half_length
            az = centre_z + zc
            u0 = pts[i, 0] - 0.0
            u1 = pts[i, 1] - 0.0
            u2 = pts[i, 2] - az
            nrm = math.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
            if nrm < 1e-12:
                u0, u1, u2, nrm = 1.0, 0.0, 0.0, 1.0
            pts[i, 0] = 0.0 + radius * (u0 / nrm)
            pts[i, 1] = 0.0 + radius * (u1 / nrm)
            pts[i, 2] = az + radius * (u2 / nrm)
    _weights_into(pts, m, P, two_r, par[_INV_2S2], par[_AMPLITUDE], w)
    for k in range(n):
        for j in range(3):
            acc = 0.0
            for i in range(m):
                acc += w[i, k] * frc_E[i, j]
            share[k, j] = acc
        for a in range(3):
            ideal[k, a] = (
                M[k, a, 0] * share[k, 0] + M[k, a, 1] * share[k, 1] + (M[k, a, 2] * share[k, 2])
            )
    # slip vibration
    v_stick, inv_dv, slip_vib = par[_V_STICK], par[_INV_DV], par[_SLIP_VIB]
    if not (vibration and slip_vib > 0.0):
        return _STILL
    sliding = False
    for i in range(m):
        v = slip[i]
        if math.isfinite(v) and v > v_stick:
            sliding = True
    if not sliding:
        return _STILL
    for k in range(n):
        std[k] = 0.0
    for i in range(m):
        v = slip[i] if math.isfinite(slip[i]) else 0.0
        ramp = (v - v_stick) * inv_dv
        ramp = min(max(ramp, 0.0), 1.0)
        if ramp == 0.0:
            continue
        # tangential load about the surface normal under the contact (kernel-weighted)
        n0 = n1 = n2 = 0.0
        for k in range(n):
            n0 += N[k, 0] * w[i, k]
            n1 += N[k, 1] * w[i, k]
            n2 += N[k, 2] * w[i, k]
        f0, f1, f2 = frc_E[i, 0], frc_E[i, 1], frc_E[i, 2]
        nn2 = n0 * n0 + n1 * n1 + n2 * n2
        nn = math.sqrt(nn2)
        if nn > 0.0:
            fn = f0 * n0 + f1 * n1 + f2 * n2
            q = nn * nn
            f0 = f0 - fn * n0 / q
            f1 = f1 - fn * n1 / q
            f2 = f2 - fn * n2 / q
        amp = slip_vib * math.sqrt(f0 * f0 + f1 * f1 + f2 * f2) * ramp
        for k in range(n):
            std[k] += w[i, k] * amp
    return _VIBRATING


@kernel
def _sample_kernel(
    ideal: FloatArray,
    vibration: bool,
    std: FloatArray,
    shear_gain: float,
    z_slip: FloatArray,
    drift_on: bool,
    drift_step: float,
    z_drift: FloatArray,
    drift: FloatArray,
    offset: FloatArray,
    noise_on: bool,
    noise_std: float,
    z_noise: FloatArray,
    thermal: bool,
    gain_factor: float,
    tempco: FloatArray,
    temperature_offset: float,
    full_scale: float,
    quantisation: float,
    counts: FloatArray,
) -> None:
    """Steps 3-5 of the model: one sample's counts from the noiseless readings.

    With the standard normal draws ``z_slip`` (n, 2), ``z_drift`` (n, 3), ``z_noise``
    (n, 3) (used only when their switch is on), per taxel k and axis j [counts]:

    * x = ideal_kj + shear_gain std_k z_slip_kj on the shear axes j = 0, 1 (``vibration``;
      ``std`` [N], ``shear_gain`` [counts/N]);
    * with ``thermal``: x = gain_factor x + tempco_kj temperature_offset (gain_factor =
      1 + kappa dT [-], ``tempco`` d_kj [counts/K], temperature_offset = dT - dT_tare [K]);
    * the drift random walk advances in place: b_kj += drift_step z_drift_kj
      (``drift_on``; ``drift_step`` = drift_std sqrt(dt) [counts]);
    * x += o_kj + b_kj (``offset``, ``drift``), then x += noise_std z_noise_kj (``noise_on``);
    * counts_kj = q rint(clip(x, -full_scale, full_scale) / q) (rounding half to even; no
      rounding when q = ``quantisation`` = 0), into ``counts`` (n, 3).
    """
    n = ideal.shape[0]
    if drift_on:
        for k in range(n):
            for j in range(3):
                drift[k, j] += drift_step * z_drift[k, j]
    for k in range(n):
        for j in range(3):
            x = ideal[k, j]
            if vibration:
                if j < 2:
                    x += (std[k] * shear_gain) * z_slip[k, j]
                else:
                    x += 0.0
            if thermal:
                x = gain_factor * x + tempco[k, j] * temperature_offset
            x += offset[k, j]
            x += drift[k, j]
            if noise_on:
                x += noise_std * z_noise[k, j]
            if x < -full_scale:
                x = -full_scale
            elif x > full_scale:  # NaN stays NaN
                x = full_scale
            if quantisation > 0.0:
                x = np.rint(x / quantisation) * quantisation
            counts[k, j] = x


@kernel
def _response_kernel(
    share: FloatArray,
    N: FloatArray,
    beta: FloatArray,
    eta: float,
    play: FloatArray,
    update: bool,
    ideal: FloatArray,
) -> None:
    """Stiffening and hysteresis of the silicone (step 2 of the model), in place on the
    linear readings ``ideal`` (n, 3) [counts].

    Per taxel k, with the share ``share[k]`` [N] and the normal ``N[k]`` in {E}:
    c = max(N_k . s_k, 0) [N]; the play operator p = clip(play_k, (1 - eta) c, (1 + eta) c)
    [N] (stored back into ``play[k]`` when ``update``); the factor
    h = (p / c) / (1 + beta_k p) (1 when c = 0) multiplies ``ideal[k]``.
    """
    n = share.shape[0]
    for k in range(n):
        c = N[k, 0] * share[k, 0] + N[k, 1] * share[k, 1] + N[k, 2] * share[k, 2]
        if not c > 0.0:
            c = 0.0
        p = play[k]
        lo = (1.0 - eta) * c
        hi = (1.0 + eta) * c
        if p < lo:
            p = lo
        elif p > hi:
            p = hi
        if update:
            play[k] = p
        h = 1.0
        if c > 0.0:
            h = (p / c) / (1.0 + beta[k] * p)
        ideal[k, 0] *= h
        ideal[k, 1] *= h
        ideal[k, 2] *= h
