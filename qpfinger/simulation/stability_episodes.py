"""Simulated episodes of the stability dataset: MuJoCo, the simulated uSkin and the
experimenter's force law (see :mod:`qpfinger.stability.dataset` for the episodes, the labels
and the file format; that module only holds and reads the data).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from joblib import Parallel, delayed

from qpfinger.geometry import matrix_to_rpy
from qpfinger.hand import HandModel
from qpfinger.simulation.world import ObjectSpec, World, WorldSettings
from qpfinger.stability.dataset import (
    EpisodeData,
    EpisodeSpec,
    GeneratorSettings,
    StabilityDataset,
    assemble,
    draw_episode,
    episode_seeds,
    find_onsets,
    step_labels,
)
from qpfinger.tactile import TactileSensorSettings, TaxelLayout, XelaSensor
from qpfinger.types import ContactPoint, FloatArray

# -- simulation -----------------------------------------------------------------------------
_HAND: HandModel | None = None


def _hand() -> HandModel:
    global _HAND
    if _HAND is None:
        _HAND = HandModel()
    return _HAND


def _interp(t: float, ts: list[float], xs: list[float]) -> float:
    return float(np.interp(t, ts, xs))


class _EpisodeRunner:
    """Runs one episode: world, sensor, experimenter's force law, ground truth."""

    D = 0.01  # joint damping of the force law [N m s/rad]
    K0 = 0.05  # null-space posture stiffness [N m/rad]
    D0 = 0.005  # null-space posture damping [N m s/rad]
    KP_HOLD = 0.6  # joint PD stiffness when holding free [N m/rad]
    KD_HOLD = 0.02  # [N m s/rad]

    def __init__(self, spec: EpisodeSpec, settings: GeneratorSettings) -> None:
        self.spec = spec
        self.settings = settings
        hand = _hand()
        self.hand = hand
        desc = hand.description
        self.sl = desc.finger_slice(spec.finger)
        q0 = hand.neutral()
        q0[self.sl] = np.clip(
            q0[self.sl] + np.asarray(spec.q_offset),
            hand.q_min[self.sl] + 0.05,
            hand.q_max[self.sl] - 0.05,
        )
        self.q0 = q0
        layout = TaxelLayout.load(spec.finger, description=desc)
        surf = layout.surface
        assert surf is not None
        _, s_t = surf.to_chart(layout.positions)
        s_lo, s_hi = float(s_t.min()), float(s_t.max())
        s_aim = s_lo + spec.aim_s * (s_hi - s_lo)
        p_aim, n_aim = surf.from_chart(np.array([spec.aim_phi]), np.array([s_aim]))
        self.aim_E = p_aim[0]
        self.aim_n_E = n_aim[0]
        hand.update(q0, np.zeros(16))
        p_tip, R = hand.tip_pose(spec.finger)
        n = R @ self.aim_n_E
        p = p_tip + R @ self.aim_E
        # tangent axes about n: a from the fingertip axis, rotated by axis_angle
        z = R[:, 2] - (R[:, 2] @ n) * n
        z /= np.linalg.norm(z)
        y = np.cross(n, z)
        ca, sa = math.cos(spec.axis_angle), math.sin(spec.axis_angle)
        a1 = ca * z + sa * y
        a2 = np.cross(n, a1)
        # box: x (its half-size size[0]) along n; sphere: any; cylinder/capsule: axis z along a1
        centre = p + n * (spec.size[0] + spec.gap)
        if spec.shape in ("box", "sphere"):
            Ro = np.column_stack([n, a1, a2])
        else:
            Ro = np.column_stack([n, a2, a1])
        rpy = matrix_to_rpy(Ro)
        self.obj = ObjectSpec(
            name="object",
            shape=spec.shape,
            size=spec.size,
            position=tuple(centre),
            rpy=(float(rpy[0]), float(rpy[1]), float(rpy[2])),
            friction=spec.friction,
            fixed=True,
        )
        self.world = World(desc, [self.obj], WorldSettings(timestep=settings.physics_timestep))
        self.world.reset(q0)
        ns = spec.noise_std
        self.sensor = XelaSensor(
            layout,
            TactileSensorSettings(
                rate_hz=settings.sensor_rate_hz,
                latency_s=settings.sensor_latency_s,
                noise_std=ns,
                offset_std=1.5 * ns,
                drift_std=0.5 * ns,
                seed=spec.sensor_seed,
            ),
        )

    # -- the experimenter's plan -------------------------------------------------------
    def _tangent(self, n: FloatArray, angle: float, R: FloatArray) -> FloatArray:
        z = R[:, 2] - (R[:, 2] @ n) * n
        nz = float(np.linalg.norm(z))
        z = z / nz if nz > 1e-9 else np.cross(n, R[:, 1])
        y = np.cross(n, z)
        return math.cos(angle) * z + math.sin(angle) * y

    def run(self) -> EpisodeData:
        spec, st = self.spec, self.settings
        world, hand, sensor = self.world, self.hand, self.sensor
        dt = world.timestep
        mu = spec.friction
        n_max = round(st.max_duration / dt)
        fn_gt = np.zeros(n_max + 1)
        vs_gt = np.zeros(n_max + 1)
        cov_gt = np.ones(n_max + 1)
        frames_counts: list[FloatArray] = []
        frames_t: list[float] = []
        frames_r: list[float] = []
        last_frame_t = -1.0
        t_contact: float | None = None
        t_end = st.max_duration
        mode = "approach"
        q_hold = self.q0.copy()
        tdir = None
        held_rho = 0.0
        retract_start = -1.0
        reapproach_at = math.inf
        friction_restore_at = math.inf
        ev_done = False
        cs = world.contacts(spec.finger)
        k = 0
        while True:
            t = world.time
            # ---- ground truth now, sensor sample from the same state -----------------
            fn, vs, pc, nc = self._ground_truth(cs)
            fn_gt[k] = fn
            vs_gt[k] = vs
            p_tip, R = world.tip_pose(spec.finger)
            if fn > 0.0:
                cov_gt[k] = self._coverage(pc, nc, p_tip, R)
            frame = sensor.update(t, cs, p_tip, R)
            if frame is not None and frame.timestamp > last_frame_t:
                last_frame_t = frame.timestamp
                frames_counts.append(np.asarray(frame.counts, dtype=np.float32))
                frames_t.append(frame.timestamp)
                frames_r.append(frame.received)
            if t_contact is None and fn >= st.contact_force_threshold:
                t_contact = t
                t_end = min(t + spec.hold_time + spec.event_time, st.max_duration)
                mode = "hold"
            if t_contact is None and t > 0.6:  # never touched: stop early, all unlabelled
                t_end = t
            if k >= n_max or t >= t_end - 1e-9:
                break
            # ---- command ----------------------------------------------------------------
            jst = world.joint_state()
            hand.update(jst.q, jst.v)
            tau = hand.gravity_torques()
            others = np.ones(16, dtype=bool)
            others[self.sl] = False
            tau[others] += (
                self.KP_HOLD * (self.q0[others] - jst.q[others]) - self.KD_HOLD * jst.v[others]
            )
            in_contact = fn >= 0.01
            if in_contact:
                point_E = R.T @ (pc - p_tip)
                n = nc
            else:
                point_E = self.aim_E
                n = R @ self.aim_n_E
            kin = hand.finger_kinematics(spec.finger, point_E)
            f_cmd = np.zeros(3)
            free_hold = False
            if mode == "approach":
                f_cmd = spec.approach_force * n
            else:
                assert t_contact is not None
                tc = t - t_contact
                t_ev = spec.hold_time
                n_keys = len(spec.keys_fn)
                key_t = [0.0] + [0.15 + (t_ev - 0.15) * i / n_keys for i in range(1, n_keys + 1)]
                fn_keys = [spec.approach_force, *spec.keys_fn]
                rho_keys = [0.0, *spec.keys_rho]
                fn_c = _interp(tc, key_t, fn_keys)
                rho_c = _interp(tc, key_t, rho_keys) * mu
                ang = _interp(tc, key_t[1:], list(np.unwrap(spec.tangent_angles)))
                tdir = self._tangent(n, ang, R)
                if tc >= t_ev:
                    te = tc - t_ev
                    fn_c, rho_c = fn_keys[-1], rho_keys[-1] * mu
                    ev, prm = spec.event, spec.event_params
                    if ev == "push":
                        rho_end, ramp, restick, slide = prm
                        rho_c = _interp(te, [0.0, ramp], [rho_c, rho_end * mu])
                        if restick > 0.5 and te > ramp + slide:
                            rho_c = _interp(
                                te, [ramp + slide, ramp + slide + 0.05], [rho_end * mu, 0.2 * mu]
                            )
                    elif ev == "friction_drop":
                        ratio, restore, t_restore = prm
                        if not ev_done:
                            held_rho = max(rho_c, 0.05)
                            world.set_object_friction("object", max(ratio * held_rho, 0.02))
                            ev_done = True
                            if restore > 0.5:
                                friction_restore_at = t + t_restore
                        if t >= friction_restore_at:
                            world.set_object_friction("object", mu)
                            friction_restore_at = math.inf
                    elif ev == "retract":
                        _, again, t_off = prm
                        if not ev_done:
                            ev_done = True
                            retract_start = t
                            if again > 0.5:
                                reapproach_at = t + 0.08 + t_off
                        if t < retract_start + 0.08:
                            mode = "retract"
                        elif t < reapproach_at:
                            if mode != "free":
                                q_hold = jst.q.copy()
                            mode = "free"
                        else:
                            mode = "reapproach"
                    elif ev == "unload":
                        (t_unload,) = prm
                        ft_abs = rho_c * fn_c
                        fn_c = _interp(te, [0.0, t_unload], [fn_c, 0.0])
                        rho_c = ft_abs / max(fn_c, 1e-3)
                        if fn_c <= 0.0:
                            rho_c = 0.0
                            if te < t_unload + 0.08:
                                mode = "retract"
                            else:
                                if mode != "free":
                                    q_hold = jst.q.copy()
                                mode = "free"
                if mode == "retract":
                    f_cmd = (
                        -spec.event_params[0] * (R @ self.aim_n_E)
                        if spec.event == "retract"
                        else -0.3 * (R @ self.aim_n_E)
                    )
                elif mode == "free":
                    free_hold = True
                elif mode == "reapproach":
                    f_cmd = spec.approach_force * n
                else:
                    f_cmd = fn_c * n + rho_c * fn_c * tdir
            if free_hold:
                tau[self.sl] += self.KP_HOLD * (q_hold[self.sl] - kin.q) - self.KD_HOLD * kin.v
            else:
                J = kin.J_v
                Nproj = np.eye(4) - J.T @ np.linalg.pinv(J.T)
                tau[self.sl] = (
                    kin.g
                    + J.T @ f_cmd
                    - self.D * kin.v
                    + Nproj @ (self.K0 * (self.q0[self.sl] - kin.q) - self.D0 * kin.v)
                )
            world.step(tau)
            cs = world.contacts(spec.finger)
            k += 1
        n_steps = k + 1
        fn_gt = fn_gt[:n_steps]
        vs_gt = vs_gt[:n_steps]
        cov_gt = cov_gt[:n_steps]
        return self._package(
            np.array(frames_counts, dtype=np.float64).reshape(-1, 30, 3),
            np.array(frames_t),
            np.array(frames_r),
            fn_gt,
            vs_gt,
            cov_gt,
            dt,
            t_contact if t_contact is not None else math.inf,
            world.time,
        )

    def _ground_truth(self, cs: list[Any]) -> tuple[float, float, FloatArray, FloatArray]:
        """(F_n [N], weighted sliding speed [m/s], centre of pressure, mean normal)."""
        if not cs:
            return 0.0, 0.0, np.zeros(3), np.zeros(3)
        fn = np.array([max(float(c.force @ c.normal), 0.0) for c in cs])
        total = float(fn.sum())
        if total <= 1e-9:
            return 0.0, 0.0, cs[0].position, cs[0].normal
        w = fn / total
        vs = float(sum(wi * c.slip_speed for wi, c in zip(w, cs, strict=True)))
        pc = np.sum([wi * c.position for wi, c in zip(w, cs, strict=True)], axis=0)
        nc = np.sum([wi * c.normal for wi, c in zip(w, cs, strict=True)], axis=0)
        nc = nc / max(float(np.linalg.norm(nc)), 1e-12)
        return total, vs, pc, nc

    def _coverage(self, pc: FloatArray, nc: FloatArray, p_tip: FloatArray, R: FloatArray) -> float:
        """Fraction of a normal load at the centre of pressure that the taxels sense [-]."""
        unit = ContactPoint(position=pc, normal=nc, force=nc, slip_speed=0.0)
        shares = self.sensor.force_shares([unit], p_tip, R)
        return float(shares.sum(axis=0) @ (R.T @ nc))

    def _package(
        self,
        counts: FloatArray,
        ts: FloatArray,
        rs: FloatArray,
        fn_gt: FloatArray,
        vs_gt: FloatArray,
        cov_gt: FloatArray,
        dt: float,
        t_contact: float,
        duration: float,
    ) -> EpisodeData:
        st = self.settings
        lab_steps = step_labels(
            fn_gt,
            vs_gt,
            st.contact_force_threshold,
            st.slip_speed_threshold,
            cov_gt,
            st.min_coverage,
        )
        idx = np.clip(np.round(ts / dt).astype(int), 0, len(fn_gt) - 1)
        on_t, on_k = find_onsets(
            lab_steps,
            fn_gt >= st.contact_force_threshold,
            dt,
            st.onset_min_stable_s,
            st.onset_min_unstable_s,
        )
        return EpisodeData(
            spec=self.spec,
            counts=counts,
            timestamp=ts,
            received=rs,
            label=lab_steps[idx].astype(np.int8),
            normal_force=fn_gt[idx].astype(np.float32),
            slip_speed=vs_gt[idx].astype(np.float32),
            coverage=cov_gt[idx].astype(np.float32),
            onset_time=on_t,
            onset_kind=on_k,
            first_contact=t_contact,
            duration=duration,
        )


def simulate_episode(spec: EpisodeSpec, settings: GeneratorSettings) -> EpisodeData:
    """Run one episode in MuJoCo and return its frames and ground-truth labels."""
    return _EpisodeRunner(spec, settings).run()


def _run_one(settings: GeneratorSettings, episode_id: int, seed: int) -> EpisodeData:
    return simulate_episode(draw_episode(settings, episode_id, seed), settings)


def generate_dataset(
    settings: GeneratorSettings | None = None, n_jobs: int = 1, first_id: int = 0
) -> StabilityDataset:
    """Simulate ``settings.n_episodes`` episodes (in parallel with joblib) into a dataset.

    Args:
        settings: what to generate (default :class:`GeneratorSettings`).
        n_jobs: joblib workers (-1: all cores).
        first_id: id of the first episode.

    The result is the same for any ``n_jobs``: each episode depends only on its seed.
    """
    cfg = settings or GeneratorSettings()
    seeds = episode_seeds(cfg)
    ids = range(first_id, first_id + cfg.n_episodes)
    if n_jobs == 1:
        eps = [_run_one(cfg, i, s) for i, s in zip(ids, seeds, strict=True)]
    else:
        eps = Parallel(n_jobs=n_jobs)(
            delayed(_run_one)(cfg, i, s) for i, s in zip(ids, seeds, strict=True)
        )
    return assemble(list(eps), cfg)
