"""Tests of the QP's tasks and constraints: blocks, shapes, linear maps vs finite differences."""

from __future__ import annotations

import math

import numpy as np
import pytest

from qpfinger.control.qp import (
    CONSTRAINTS,
    TASKS,
    Chain,
    DynamicsConstraint,
    FingertipContact,
    ForceDirectionTask,
    Formulation,
    FrictionPyramid,
    JointLimits,
    NormalForceBounds,
    NormalForceTask,
    PivotTask,
    Regularization,
    RotationTask,
    TorqueBounds,
    Variables,
)
from qpfinger.control.qp.synthetic import SyntheticFinger, apply_tick, tilted
from qpfinger.exceptions import ConfigError
from qpfinger.geometry import matrix_to_axis_angle

V = Variables([("finger", 4)], ["finger"])
QDD, LAM, TAU = V.slice("qdd"), V.slice("force:finger"), V.slice("tau")


def owners() -> tuple[Chain, FingertipContact]:
    """A chain of 4 joints and its contact (the owners of the blocks)."""
    chain = Chain("finger", 4)
    return chain, FingertipContact("finger", chain)


def formulation_of(blocks: list) -> Formulation:
    """The formulation of blocks built on one chain and one contact (from their owners)."""
    chains, contacts = [], []
    for b in blocks:
        owner = getattr(b, "contact", None) or getattr(b, "chain", None)
        chain = getattr(owner, "chain", owner)
        if isinstance(chain, Chain) and chain not in chains:
            chains.append(chain)
            contacts += [c for c in chain.contacts if c not in contacts]
    return Formulation(chains, contacts, blocks)


def with_pyramid(facets: int = 4, margin: float = 0.1) -> tuple[Formulation, FrictionPyramid]:
    """A formulation with just a friction pyramid (what apply_tick needs)."""
    chain, contact = owners()
    pyramid = FrictionPyramid(contact, facets, margin)
    return formulation_of([pyramid, TorqueBounds(chain)]), pyramid


@pytest.fixture(scope="module")
def finger() -> SyntheticFinger:
    return SyntheticFinger("index", seed=11)


@pytest.fixture(scope="module")
def thumb() -> SyntheticFinger:
    return SyntheticFinger("thumb", seed=12)


def all_blocks() -> tuple[list, list]:
    chain, contact = owners()
    tasks = [
        PivotTask(contact, 1e5, 400.0, 40.0),
        RotationTask(contact, 1.0, 20.0, 9.0),
        NormalForceTask(contact, 1e3),
        ForceDirectionTask(contact, 1e3),
        Regularization(V, 1e-3, 1e-4, 1e-3),
    ]
    constraints = [
        DynamicsConstraint(chain),
        FrictionPyramid(contact, 4, 0.1),
        NormalForceBounds(contact, 0.5, 2.0, 0.05),
        TorqueBounds(chain),
        JointLimits(chain, 0.02),
    ]
    return tasks, constraints


def test_layout() -> None:
    assert V.size == 11
    assert (slice(0, 4), slice(4, 7), slice(7, 11)) == (QDD, LAM, TAU)
    assert len(V.names()) == 11
    with pytest.raises(ConfigError):
        Variables([("finger", 0)])


def test_registry_matches_classes() -> None:
    tasks, constraints = all_blocks()
    # the blocks of one finger (a held object's: tests/test_grasp_formulation.py)
    assert [t.name for t in tasks] == [n for n, c in TASKS.items() if c.scope != "object"]
    assert [c.name for c in constraints] == [
        n for n, c in CONSTRAINTS.items() if c.scope != "object"
    ]


# expected non-zero columns of every block
COLUMNS = {
    "pivot": QDD,
    "rotation": QDD,
    "normal_force": LAM,
    "force_direction": LAM,
    "friction_pyramid": LAM,
    "normal_force_bounds": LAM,
}


def test_blocks_have_right_shapes_and_columns(finger: SyntheticFinger) -> None:
    tasks, constraints = all_blocks()
    apply_tick(formulation_of(tasks + constraints), finger.tick())
    for t in tasks:
        A, b = t.evaluate(V)
        assert A.shape == (t.dim, 11) and b.shape == (t.dim,), t.name
        assert t.row_weights().shape == (t.dim,)
        assert np.isfinite(A).all() and np.isfinite(b).all()
        if t.name in COLUMNS:
            mask = np.ones(11, dtype=bool)
            mask[COLUMNS[t.name]] = False
            assert not A[:, mask].any(), f"{t.name} writes outside its variables"
        P, q = t.cost(V)
        assert P.shape == (11, 11) and q.shape == (11,)
        np.testing.assert_allclose(P, P.T, atol=0)
        assert np.linalg.eigvalsh(P).min() > -1e-9 * max(1.0, np.abs(P).max())
    for c in constraints:
        M, v = c.evaluate(V)
        if c.kind == "bounds":
            assert M.shape == v.shape == (c.dim,)
            assert np.all(v >= M), c.name
        else:
            assert M.shape == (c.dim, 11) and v.shape == (c.dim,), c.name
        if c.name in COLUMNS:
            mask = np.ones(11, dtype=bool)
            mask[COLUMNS[c.name]] = False
            assert not M[:, mask].any(), f"{c.name} writes outside its variables"


def test_assembly_equals_sum_of_task_costs(finger: SyntheticFinger) -> None:
    tasks, constraints = all_blocks()
    formulation = formulation_of(tasks + constraints)
    tick = finger.tick()
    apply_tick(formulation, tick)
    problem = formulation.assemble()
    P = sum(t.cost(V)[0] for t in tasks)
    q = sum(t.cost(V)[1] for t in tasks)
    np.testing.assert_allclose(problem.P, P, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(problem.q, q, rtol=1e-12, atol=1e-12)
    assert problem.A is not None and problem.G is not None
    assert problem.lb is not None and problem.ub is not None
    assert problem.A.shape == (4, 11) and problem.G.shape == (4 + 2, 11)
    assert np.all(np.isinf(problem.lb[LAM])) and np.all(np.isinf(problem.ub[LAM]))
    # a second formulation of fresh blocks gives the same problem
    fresh_tasks, fresh_constraints = all_blocks()
    other = formulation_of(fresh_tasks + fresh_constraints)
    apply_tick(other, tick)
    fresh = other.assemble()
    for name in ("P", "q", "A", "b", "G", "h", "lb", "ub"):
        np.testing.assert_array_equal(getattr(fresh, name), getattr(problem, name))
    # regularisation makes P positive definite: a unique solution
    assert np.linalg.eigvalsh(problem.P).min() > 0.0


def test_overlapping_bounds_are_rejected() -> None:
    chain, contact = owners()
    with pytest.raises(ConfigError, match="overlap"):
        formulation_of([NormalForceTask(contact, 1.0), TorqueBounds(chain), TorqueBounds(chain)])


# -- kinematics behind the tasks, against finite differences -------------------------------


def _at(finger: SyntheticFinger, q4: np.ndarray, v4: np.ndarray, point_E: np.ndarray):
    q = finger.model.neutral()
    v = np.zeros(16)
    q[finger.slice] = q4
    v[finger.slice] = v4
    finger.model.update(q, v)
    return finger.model.finger_kinematics(finger.finger, point_E)


@pytest.mark.parametrize("which", ["finger", "thumb"])
def test_contact_jacobian_and_pivot_acceleration_match_finite_differences(
    which: str, request: pytest.FixtureRequest
) -> None:
    f: SyntheticFinger = request.getfixturevalue(which)
    rng = np.random.default_rng(3)
    chain, contact = owners()
    pivot = PivotTask(contact, 1.0, 400.0, 40.0)
    dyn = DynamicsConstraint(chain)
    formulation = formulation_of([pivot, dyn, FrictionPyramid(contact), TorqueBounds(chain)])
    for _ in range(5):
        v16 = np.zeros(16)
        v16[f.slice] = rng.normal(0.0, 2.0, 4)  # fast enough for dJ v to matter
        tick = f.tick(v=v16)
        kin = tick.kinematics
        q, v, point = kin.q, kin.v, kin.point_E
        assert np.linalg.norm(kin.dJv_v) > 1e-3
        h = 1e-6
        # J_v (the contact Jacobian of the dynamics and pivot blocks) vs central differences
        J_fd = np.column_stack([
            (_at(f, q + h * e, v, point).p_point - _at(f, q - h * e, v, point).p_point) / (2 * h)
            for e in np.eye(4)
        ])  # fmt: skip
        np.testing.assert_allclose(kin.J_v, J_fd, atol=1e-8)
        data = apply_tick(formulation, tick)
        M_dyn, _ = dyn.evaluate(V)
        np.testing.assert_allclose(M_dyn[:, LAM], J_fd.T, atol=1e-8)
        # pivot: A x - b + (the PD target) = contact-point acceleration J qdd + dJ v
        qdd = rng.normal(0.0, 5.0, 4)
        x = np.zeros(11)
        x[QDD] = qdd
        A, b = pivot.evaluate(V)
        target = -400.0 * (kin.p_point - data.anchor) - 40.0 * (kin.J_v @ v)
        acc_model = A @ x - b + target
        hh = 1e-4
        p = [_at(f, q + v * s + 0.5 * qdd * s * s, v, point).p_point for s in (-hh, 0.0, hh)]
        acc_fd = (p[0] - 2 * p[1] + p[2]) / hh**2
        np.testing.assert_allclose(acc_model, acc_fd, atol=1e-6)


def test_rotation_task_matches_finite_differences(finger: SyntheticFinger) -> None:
    rng = np.random.default_rng(4)
    chain, contact = owners()
    task = RotationTask(contact, 1.0, 20.0, 9.0)
    formulation = formulation_of([task, FrictionPyramid(contact), TorqueBounds(chain)])
    for _ in range(5):
        v16 = np.zeros(16)
        v16[finger.slice] = rng.normal(0.0, 2.0, 4)
        tick = finger.tick(v=v16)
        kin = tick.kinematics
        q, v, point = kin.q, kin.v, kin.point_E
        assert np.linalg.norm(kin.dJw_v) > 1e-2
        # J_w v vs the orientation change: log(R(q + v h) R(q - v h)^T) / 2h
        h = 1e-6
        Rp = _at(finger, q + v * h, v, point).R_WE
        Rm = _at(finger, q - v * h, v, point).R_WE
        axis, angle = matrix_to_axis_angle(Rp @ Rm.T)
        np.testing.assert_allclose(kin.J_w @ v, axis * angle / (2 * h), atol=1e-7)
        # angular acceleration J_w qdd + dJ_w v vs d/dt (J_w(q(t)) qdot(t))
        qdd = rng.normal(0.0, 5.0, 4)
        data = apply_tick(formulation, tick)
        x = np.zeros(11)
        x[QDD] = qdd
        A, b = task.evaluate(V)
        target = 20.0 * data.theta * data.axis - 9.0 * (kin.J_w @ v)
        alpha_model = A @ x - b + target
        hh = 1e-5

        def omega(s: float, q=q, v=v, qdd=qdd, point=point) -> np.ndarray:
            k = _at(finger, q + v * s + 0.5 * qdd * s * s, v + qdd * s, point)
            return k.J_w @ (v + qdd * s)

        alpha_fd = (omega(hh) - omega(-hh)) / (2 * hh)
        np.testing.assert_allclose(alpha_model, alpha_fd, atol=1e-6)


def test_force_blocks_linear_maps(finger: SyntheticFinger) -> None:
    """Normal-force, direction and pyramid rows are the derivatives of their definitions."""
    chain, contact = owners()
    pyramid = FrictionPyramid(contact, 6, 0.1)
    normal = NormalForceTask(contact, 1.0)
    direction = ForceDirectionTask(contact, 1.0)
    formulation = formulation_of([normal, direction, pyramid, TorqueBounds(chain)])
    data = apply_tick(formulation, finger.tick(desired_tilt=0.3))
    n, T, s = data.normal, data.tangents, data.ratio.copy()

    def definitions(lam: np.ndarray) -> np.ndarray:
        return np.concatenate([
            [n @ lam - data.normal_force],  # normal force error
            T.T @ lam - s * (n @ lam),  # tangential force minus its target share
            pyramid.facet_normals(T) @ lam - pyramid.inner_coefficient(data.friction) * (n @ lam),
        ])  # fmt: skip

    A = np.vstack([normal.evaluate(V)[0], direction.evaluate(V)[0], pyramid.evaluate(V)[0]])
    lam0 = np.array([0.1, -0.2, 0.4])
    J_fd = np.column_stack([
        (definitions(lam0 + 1e-6 * e) - definitions(lam0 - 1e-6 * e)) / 2e-6 for e in np.eye(3)
    ])  # fmt: skip
    np.testing.assert_allclose(A[:, LAM], J_fd, atol=1e-8)
    # a force along n + T s has zero direction residual, whatever its magnitude
    for f_n in (0.1, 0.5, 2.0):
        x = np.zeros(11)
        x[LAM] = f_n * (n + T @ s)
        A_d, b_d = direction.evaluate(V)
        np.testing.assert_allclose(A_d @ x - b_d, 0.0, atol=1e-12)
        A_n, b_n = normal.evaluate(V)
        assert (A_n @ x - b_n)[0] == pytest.approx(f_n - data.normal_force)


def test_normal_force_bounds_rows() -> None:
    bounds = NormalForceBounds(owners()[1], 0.5, 2.0, 0.05)
    assert bounds.bounds(1.0) == (0.5, 2.0)
    assert bounds.bounds(0.01) == (0.05, 0.05)  # the floor wins, f_max >= f_min
    # the bounds bracket the target and the PI's command: a command above the target raises
    # f_max only, one below lowers f_min only
    assert bounds.bounds(1.0, 1.8) == (0.5, 3.6)
    assert bounds.bounds(1.0, 0.4) == (0.2, 2.0)


# -- friction pyramid -----------------------------------------------------------------------


@pytest.mark.parametrize("facets", [3, 4, 8])
def test_pyramid_is_inside_the_margin_cone_with_a_vertex_on_o(facets: int) -> None:
    pyr = FrictionPyramid(None, facets, 0.1)
    mu = 0.8
    mu_eff = 0.7
    n = np.array([0.0, 0.0, 1.0])
    T = np.eye(3)[:, :2]
    rows = pyr.facet_normals(T)
    mu_in = pyr.inner_coefficient(mu)
    assert mu_in == pytest.approx(mu_eff * math.cos(math.pi / facets))
    # the vertex along +o lies on the boundary of the mu' cone and is feasible
    vertex = n + mu_eff * T[:, 0]
    assert pyr.margin_to_boundary(vertex, n, T, mu) == pytest.approx(0.0, abs=1e-12)
    # every boundary point of the pyramid has tangential ratio <= mu' (conservative)
    for phi in np.linspace(0.0, 2 * math.pi, 721):
        d = np.array([math.cos(phi), math.sin(phi), 0.0])
        r = mu_in / (rows @ d).max()  # where the ray hits the pyramid
        assert r <= mu_eff + 1e-12
    # a force slightly beyond the vertex violates a facet; one slightly inside does not
    assert pyr.margin_to_boundary(n + 1.01 * mu_eff * T[:, 0], n, T, mu) < 0.0
    assert pyr.margin_to_boundary(n + 0.99 * mu_eff * T[:, 0], n, T, mu) > 0.0


def test_closest_feasible_direction() -> None:
    pyr = FrictionPyramid(None, 4, 0.1)
    n = np.array([0.0, 0.0, 1.0])
    fallback = np.array([1.0, 0.0, 0.0])
    alpha_max = math.atan(0.7)
    inside = tilted(n, 0.5, 1.0)
    kept, clamped = pyr.closest_feasible_direction(inside, n, 0.8, fallback)
    assert not clamped
    np.testing.assert_allclose(kept, inside)
    for tilt in (0.7, 1.2, 2.0, 3.0):
        d = tilted(n, tilt, 0.4)
        boundary, clamped = pyr.closest_feasible_direction(d, n, 0.8, fallback)
        out = np.asarray(boundary)
        assert clamped
        assert np.linalg.norm(out) == pytest.approx(1.0)
        assert math.acos(out @ n) == pytest.approx(alpha_max, abs=1e-12)
        # same plane as (n, d), same side: the closest direction on the cone
        assert abs(np.cross(n, d) @ out) < 1e-12
        assert (out - (out @ n) * n) @ (d - (d @ n) * n) > 0.0
        # and no direction on the cone is closer to d
        for phi in np.linspace(0.0, 2 * math.pi, 73):
            c = tilted(n, alpha_max, phi)
            assert c @ d <= out @ d + 1e-12
    # anti-parallel: any boundary direction is closest; the fallback tangent decides
    anti, clamped = pyr.closest_feasible_direction(-n, n, 0.8, fallback)
    assert clamped
    np.testing.assert_allclose(anti, math.cos(alpha_max) * n + math.sin(alpha_max) * fallback)
    # zero effective friction: only the normal is feasible
    only_n, clamped = pyr.closest_feasible_direction(tilted(n, 0.2, 0.0), n, 0.05, fallback)
    assert clamped
    np.testing.assert_allclose(only_n, n, atol=1e-12)


def test_clamp_ratio_and_correction() -> None:
    pyr = FrictionPyramid(None, 4, 0.1)
    mu_in = pyr.inner_coefficient(0.8)
    s, clamped = pyr.clamp_ratio((0.3, 0.0), 0.8)
    assert not clamped and s == (0.3, 0.0)
    s, clamped = pyr.clamp_ratio((0.0, 2.0), 0.8)
    assert clamped
    assert max(c * s[0] + si * s[1] for c, si in pyr._facets_2d) == pytest.approx(mu_in)
    # a correction is shortened, the feasible base is kept: at the vertex (0.7, 0) any
    # outward correction vanishes, an inward one is kept whole
    vertex = (0.7, 0.0)
    s, clamped = pyr.clamp_correction(vertex, (0.2, 0.1), 0.8)
    assert clamped and s == pytest.approx(vertex)
    s, clamped = pyr.clamp_correction(vertex, (-0.2, 0.05), 0.8)
    assert not clamped and s == pytest.approx((0.5, 0.05))
    s, clamped = pyr.clamp_correction((0.0, 0.0), (0.0, 1.0), 0.8)
    assert clamped and s == pytest.approx((0.0, 0.7))  # up to the vertex along t


@pytest.mark.parametrize("facets", [4, 6])
def test_project_ratio_is_the_closest_point_of_the_pyramid(facets: int) -> None:
    pyr = FrictionPyramid(None, facets, 0.1)
    mu = 0.8
    mu_in = pyr.inner_coefficient(mu)
    rng = np.random.default_rng(5)
    # the section's boundary, densely sampled
    verts = np.array(pyr._vertices(mu))
    u = np.linspace(0.0, 1.0, 2001)[:, None]
    boundary = np.vstack([verts[k] + u * (verts[(k + 1) % facets] - verts[k])
                          for k in range(facets)])  # fmt: skip
    for _ in range(200):
        s = rng.uniform(-1.5, 1.5, 2)
        p, outside = pyr.project_ratio(s, mu)
        inside = max(c * s[0] + si * s[1] for c, si in pyr._facets_2d) <= mu_in
        assert outside == (not inside)
        if inside:
            assert p == (s[0], s[1])
            continue
        assert max(c * p[0] + si * p[1] for c, si in pyr._facets_2d) <= mu_in + 1e-12
        best = np.min(np.linalg.norm(boundary - s, axis=1))
        assert np.hypot(s[0] - p[0], s[1] - p[1]) <= best + 1e-9
    # at the vertex (0.7, 0): an outward correction keeps the vertex, a sideways one slides
    # along the facet (a shortening would cancel it)
    s, clamped = pyr.project_correction((0.7, 0.0), (0.2, 0.0), mu)
    assert clamped and s == pytest.approx((0.7, 0.0))
    if facets == 4:
        s, clamped = pyr.project_correction((0.7, 0.0), (-0.2, -0.25), mu)
        assert clamped and s[1] < 0.0 and s[0] < 0.7
        assert s[0] - s[1] == pytest.approx(0.7)  # on the facet from (0.7, 0) to (0, -0.7)


def test_pivot_anchor_rolls_with_the_contact_and_measures_slip() -> None:
    pivot = PivotTask(owners()[1], 1.0, 400.0, 40.0, anchor_reset=0.004)
    anchor = np.array([0.1, 0.0, 0.0])
    p = anchor.copy()
    dt = 0.003
    assert not pivot.update_anchor(anchor, p, np.zeros(3), dt)  # first call: remembered
    # rolling: the contact point moves over the object, the material point is at rest
    for _ in range(10):
        p = p + np.array([0.0005, 0.0, 0.0])
        assert not pivot.update_anchor(anchor, p, np.zeros(3), dt)
    np.testing.assert_allclose(anchor, p, atol=1e-13)  # no slip (1e-12 of 0.1 m)
    # sliding: the material point moves with the contact point, the anchor stays
    v = np.array([0.0, 0.1, 0.0])  # 0.1 m/s
    start = anchor.copy()
    for _ in range(10):
        p = p + v * dt
        assert not pivot.update_anchor(anchor, p, v, dt)
    np.testing.assert_allclose(anchor, start, atol=1e-13)
    np.testing.assert_allclose(p - anchor, 10 * v * dt, atol=1e-13)  # the slip, 3 mm
    # beyond anchor_reset the slip is not dragged back: the anchor jumps to the contact
    p = p + v * dt * 4
    assert pivot.update_anchor(anchor, p, v, 4 * dt)
    np.testing.assert_allclose(anchor, p)
    # without a velocity the anchor stays fixed in {W}
    pivot.reset()
    a2 = np.zeros(3)
    pivot.update_anchor(a2, np.zeros(3))
    pivot.update_anchor(a2, np.array([0.001, 0.0, 0.0]))
    np.testing.assert_allclose(a2, 0.0)


def test_pivot_without_position_gain_ignores_the_anchor(finger: SyntheticFinger) -> None:
    tick = finger.tick()
    chain, contact = owners()
    pivot = PivotTask(contact, 1.0, 0.0, 40.0)
    data = apply_tick(formulation_of([pivot, FrictionPyramid(contact), TorqueBounds(chain)]), tick)
    A, b = pivot.evaluate(V)
    data.anchor[:] += 0.01
    A2, b2 = pivot.evaluate(V)
    np.testing.assert_array_equal(A, A2)
    np.testing.assert_array_equal(b, b2)
    kin = tick.kinematics
    np.testing.assert_allclose(b, -40.0 * (kin.J_v @ kin.v) - kin.dJv_v)


def test_rotation_orientation_servo(finger: SyntheticFinger) -> None:
    from qpfinger.control.qp.rotation_task import orientation_error
    from qpfinger.geometry import axis_angle_to_matrix

    rng = np.random.default_rng(8)
    for _ in range(20):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        angle = rng.uniform(0.0, 3.0)
        R = axis_angle_to_matrix(rng.normal(size=3), rng.uniform(0.0, 3.0))
        R_ref = axis_angle_to_matrix(axis, angle) @ R
        np.testing.assert_allclose(orientation_error(R_ref, R), axis * angle, atol=1e-9)
    assert orientation_error(np.eye(3), np.eye(3)) == (0.0, 0.0, 0.0)
    tick = finger.tick()
    chain, contact = owners()
    plain = RotationTask(contact, 1.0, 20.0, 9.0)
    servo = RotationTask(contact, 1.0, 20.0, 9.0, k_orientation=10.0)
    data = apply_tick(formulation_of([plain, FrictionPyramid(contact), TorqueBounds(chain)]), tick)
    kin = tick.kinematics
    data.orientation[:] = axis_angle_to_matrix(np.array([0.0, 1.0, 0.0]), 0.1) @ kin.R_WE
    _, b0 = plain.evaluate(V)
    _, b1 = servo.evaluate(V)
    np.testing.assert_allclose(b1 - b0, 10.0 * np.array([0.0, 0.1, 0.0]), atol=1e-12)


def test_pyramid_rejects_bad_parameters() -> None:
    with pytest.raises(ConfigError, match="facets"):
        FrictionPyramid(None, 2)
    with pytest.raises(ConfigError, match="margin"):
        FrictionPyramid(None, 4, -0.1)
    for bad in (-0.1, math.nan, math.inf):
        with pytest.raises(ConfigError, match="headroom"):
            FrictionPyramid(None, 4, 0.1, headroom=bad)


# -- joint limits and torque bounds ---------------------------------------------------------


def test_joint_limit_bounds_keep_the_joints_inside_over_the_horizon(
    finger: SyntheticFinger,
) -> None:
    jl = JointLimits(None, horizon=0.02, max_acceleration=1e6)
    lim = finger.limits
    rng = np.random.default_rng(5)
    dt = jl.horizon
    for _ in range(200):
        q = rng.uniform(lim.q_min, lim.q_max)
        v = rng.uniform(-0.5, 0.5, 4) * lim.v_max
        lo, hi = map(np.asarray, jl.acceleration_bounds(q, v, lim))
        # when position and velocity intervals overlap, both limits hold after dt
        for a in (lo, hi, 0.5 * (lo + hi)):
            q_next = q + v * dt + 0.5 * a * dt * dt
            v_next = v + a * dt
            ok = lo <= hi
            assert np.all(q_next[ok] >= lim.q_min[ok] - 1e-9)
            assert np.all(q_next[ok] <= lim.q_max[ok] + 1e-9)
            assert np.all(np.abs(v_next[ok]) <= lim.v_max[ok] + 1e-9)
    # beyond the upper limit and still going up: the bounds ask to come back down
    q = lim.q_max + 0.01
    lo_list, hi_list = jl.acceleration_bounds(q, np.full(4, 0.5), lim)
    assert np.all(np.asarray(hi_list) < 0.0)
    assert np.all(np.asarray(lo_list) <= np.asarray(hi_list))
    # crossing intervals (too fast to stop within v_max): the position interval wins
    q = lim.q_max - 1e-4
    v = np.full(4, 6.9)
    lo, hi = map(np.asarray, jl.acceleration_bounds(q, v, lim))
    assert np.all(lo <= hi)
    pred = q + v * dt
    np.testing.assert_allclose(hi, 2 * (lim.q_max - pred) / dt**2)
    # the cap keeps them finite
    capped = JointLimits(None, horizon=0.001, max_acceleration=100.0)
    lo_list, hi_list = capped.acceleration_bounds(lim.q_max + 1.0, np.zeros(4), lim)
    assert max(map(abs, lo_list)) <= 100.0 and max(map(abs, hi_list)) <= 100.0


def test_torque_bounds(finger: SyntheticFinger) -> None:
    chain, contact = owners()
    bounds = TorqueBounds(chain, 0.9)
    apply_tick(formulation_of([FrictionPyramid(contact), bounds]), finger.tick())
    lo, hi = bounds.evaluate(V)
    np.testing.assert_allclose(hi, 0.9 * finger.limits.tau_max)
    np.testing.assert_allclose(lo, -0.9 * finger.limits.tau_max)
    with pytest.raises(ConfigError):
        TorqueBounds(owners()[0], 1.5)


def test_regularization_cost() -> None:
    reg = Regularization(V, 1e-3, 1e-4, 1e-2)
    P, q = reg.cost(V)  # the regularisation reads no tick data
    expected = np.diag([1e-3] * 4 + [1e-4] * 3 + [1e-2] * 4) * 2.0
    np.testing.assert_allclose(P, expected)
    assert not q.any()
    with pytest.raises(ConfigError):
        Regularization(V, -1.0, 0.0, 0.0)


def test_force_direction_feedback_is_closed_on_the_measured_direction(
    finger: SyntheticFinger,
) -> None:
    chain, contact = owners()
    pyramid = FrictionPyramid(contact, 4, 0.1)
    task = ForceDirectionTask(contact, 1.0, kp=0.5, ki=2.0, max_correction=0.5)
    data = apply_tick(formulation_of([task, pyramid, TorqueBounds(chain)]),
                      finger.tick(desired_tilt=0.3))  # fmt: skip
    n, o, t = data.normal, data.tangents[:, 0], data.tangents[:, 1]
    target = tilted(n, 0.3, 0.0)
    target = math.cos(0.3) * n + math.sin(0.3) * o  # tangential part along o
    s_d = math.tan(0.3)
    # measured = target: no correction, the ratio is the feed-forward
    assert not task.update_target(target, target, 0.01, pyramid)
    np.testing.assert_allclose(data.ratio, [s_d, 0.0], atol=1e-12)
    # no measurement: feed-forward only
    task.reset()
    task.update_target(target, None, 0.01, pyramid)
    np.testing.assert_allclose(data.ratio, [s_d, 0.0], atol=1e-12)
    # measured less tilted than desired (e.g. the model overestimates the tangential force):
    # the correction asks for MORE tangential force, and the integral grows with new samples
    task.reset()
    measured = math.cos(0.2) * n + math.sin(0.2) * o
    error = s_d - math.tan(0.2)
    task.update_target(target, measured, 0.0, pyramid)  # no new sample: P only
    np.testing.assert_allclose(data.ratio, [s_d + 0.5 * error, 0.0], atol=1e-12)
    ratios = []
    for _ in range(5):
        task.update_target(target, measured, 0.01, pyramid)
        ratios.append(data.ratio[0])
    assert np.all(np.diff(ratios) > 0.0)
    np.testing.assert_allclose(ratios[-1], s_d + 0.5 * error + 2.0 * 5 * 0.01 * error, atol=1e-12)
    assert abs(data.ratio[1]) < 1e-12
    # an error along t is corrected along t
    task.reset()
    side = tilted(n, 0.3, 0.0)
    side = math.cos(0.3) * n + math.sin(0.3) * (math.cos(0.2) * o - math.sin(0.2) * t)
    task.update_target(target, side, 0.01, pyramid)
    assert data.ratio[1] > 0.0
    # anti-windup: a target on the margin's boundary (a vertex of the pyramid) with a
    # measurement that keeps asking for more: the integral's share g (the estimated
    # disturbance) grows into the margin but saturates, within max_correction and within the
    # pyramid of (friction + margin / 2); the ratio asked of the model's force never leaves
    # the pyramid of the friction estimate itself
    task.reset()
    edge = math.cos(math.atan(0.7)) * n + math.sin(math.atan(0.7)) * o
    cap_in = data.friction * pyramid.cos_half
    offsets = []
    for _ in range(200):
        assert task.update_target(edge, n, 0.01, pyramid)
        offsets.append(data.ratio_offset.copy())
        rows = pyramid.facet_normals(data.tangents) @ (n + data.tangents @ data.ratio)
        assert rows.max() <= cap_in + 1e-9
        g_rows = pyramid.facet_normals(data.tangents) @ (data.tangents @ data.ratio_offset)
        assert np.linalg.norm(data.ratio_offset) <= task.max_correction + 1e-12
        assert g_rows.max() <= cap_in + 0.5 * pyramid.inner_coefficient(data.friction) + 1e-9
    assert np.linalg.norm(offsets[10]) > 0.0  # it does grow ...
    np.testing.assert_allclose(offsets[-1], offsets[-2], atol=1e-12)  # ... and saturates
    np.testing.assert_allclose(data.ratio, [data.friction, 0.0], atol=1e-9)  # mu's vertex


@pytest.mark.parametrize("headroom", [0.0, 0.3])
def test_headroom_bounds_how_far_the_model_force_follows_the_disturbance(
    finger: SyntheticFinger, headroom: float
) -> None:
    """A measurement that keeps asking for more tangential force at a target on the margin's
    boundary: the disturbance g saturates, the ratio asked of the MODEL's force goes beyond the
    friction estimate by at most the headroom (exactly the estimate without one), and that
    ratio always satisfies the pyramid the QP gets (the shifted facets, capped alike), so the
    task never asks for a force the constraint forbids."""
    chain, contact = owners()
    pyramid = FrictionPyramid(contact, 4, 0.1, headroom=headroom)
    task = ForceDirectionTask(contact, 1.0, kp=0.3, ki=3.0, max_correction=0.5)
    data = apply_tick(formulation_of([task, pyramid, TorqueBounds(chain)]),
                      finger.tick(desired_tilt=0.3))  # fmt: skip
    n, o = data.normal, data.tangents[:, 0]
    edge = math.cos(math.atan(0.7)) * n + math.sin(math.atan(0.7)) * o
    cap_in = (data.friction + headroom) * pyramid.cos_half
    for _ in range(300):
        task.update_target(edge, n, 0.01, pyramid)
        lam = n + data.tangents @ data.ratio
        rows = pyramid.facet_normals(data.tangents) @ lam
        assert rows.max() <= cap_in + 1e-9  # the model's force within mu + headroom
        A, b = pyramid.evaluate(V)
        x = np.zeros(V.size)
        x[LAM] = lam
        assert (A @ x - b).max() <= 1e-9  # ... and feasible for the QP's pyramid
    if headroom == 0.0:
        np.testing.assert_allclose(data.ratio, [data.friction, 0.0], atol=1e-9)
    else:  # it used the headroom, and no more
        assert data.friction + 0.5 * headroom < data.ratio[0] <= data.friction + headroom + 1e-9
    assert pyramid.describe()["headroom"] == headroom


def test_force_direction_integral_is_not_frozen_at_a_vertex(finger: SyntheticFinger) -> None:
    """At a clamped target (a vertex of the pyramid) a measurement that is off sideways and
    too tangential asks for a correction with a sideways part: the integral's share is never
    frozen, so it keeps moving the ratio inward and sideways with every new sample, inside
    the pyramid of the friction estimate; when the error changes sign the ratio follows at
    once."""
    chain, contact = owners()
    pyramid = FrictionPyramid(contact, 4, 0.1)
    task = ForceDirectionTask(contact, 1.0, kp=0.3, ki=3.0, max_correction=0.5)
    data = apply_tick(formulation_of([task, pyramid, TorqueBounds(chain)]),
                      finger.tick(desired_tilt=0.3))  # fmt: skip
    n, o, t = data.normal, data.tangents[:, 0], data.tangents[:, 1]
    cap_in = data.friction * pyramid.cos_half  # the pyramid of the friction estimate
    edge = math.cos(math.atan(0.7)) * n + math.sin(math.atan(0.7)) * o  # a vertex
    # measured: more tangential than the target and off along t
    s_m = np.array([0.9, 0.25])
    measured = n + s_m[0] * o + s_m[1] * t
    measured /= np.linalg.norm(measured)
    ratios = []
    for _ in range(40):
        task.update_target(edge, measured, 1.0 / 150.0, pyramid)
        ratios.append(data.ratio.copy())
        rows = pyramid.facet_normals(data.tangents) @ (n + data.tangents @ data.ratio)
        assert rows.max() <= cap_in + 1e-9  # always inside the pyramid
    ratios = np.array(ratios)
    assert np.all(np.diff(ratios[:, 0]) < 0.0)  # ever less tangential along o ...
    assert np.all(np.diff(ratios[:, 1]) < 0.0)  # ... and turning away from the side error
    assert np.linalg.norm(task.integral) > 0.0
    # the error flips (now not tangential enough): the ratio moves back out at once
    before = data.ratio.copy()
    task.update_target(edge, n, 1.0 / 150.0, pyramid)
    assert data.ratio[0] > before[0]


def _expected_rows(data, tasks, constraints):  # type: ignore[no-untyped-def]
    """Every shipped block's rows written out in numpy, independently of the kernels."""
    kin, lim = data.kinematics, data.chain.limits
    n, T, s = data.normal, data.tangents, data.ratio
    pivot, rotation = tasks[0], tasks[1]
    _, pyramid, nbounds, tbounds, jl = constraints
    A_c = np.zeros((3 + 3 + 1 + 2 + 11, 11))
    b_c = np.zeros(A_c.shape[0])
    A_c[0:3, QDD] = kin.J_v
    b_c[0:3] = -pivot.kd * kin.J_v @ kin.v - kin.dJv_v - pivot.kp * (kin.p_point - data.anchor)
    A_c[3:6, QDD] = kin.J_w
    axis, angle = matrix_to_axis_angle(data.orientation @ kin.R_WE.T)
    b_c[3:6] = (
        rotation.k_theta * data.theta * data.axis
        - rotation.k_omega * kin.J_w @ kin.v
        - kin.dJw_v
        + rotation.k_orientation * angle * axis
    )
    A_c[6, LAM] = n
    b_c[6] = data.normal_force
    A_c[7:9, LAM] = T.T - np.outer(s, n)
    A_c[9:, :] = np.eye(11)
    w = np.concatenate([t.row_weights() for t in tasks])
    P = 2.0 * A_c.T @ (w[:, None] * A_c)
    q = -2.0 * A_c.T @ (w * b_c)
    A = np.hstack([kin.M, kin.J_v.T, -np.eye(4)])
    b = -kin.h
    mu_in = max(data.friction - pyramid.margin, 0.0) * math.cos(math.pi / pyramid.facets)
    phi = (2.0 * np.arange(pyramid.facets) + 1.0) * math.pi / pyramid.facets
    G = np.zeros((pyramid.facets + 2, 11))
    G[: pyramid.facets, LAM] = (np.outer(np.cos(phi), T[:, 0]) + np.outer(np.sin(phi), T[:, 1])
                                - mu_in * n)  # fmt: skip
    G[pyramid.facets, LAM] = n
    G[pyramid.facets + 1, LAM] = -n
    f_min = max(nbounds.min_fraction * data.normal_force, nbounds.min_force)
    f_max = max(nbounds.max_fraction * data.normal_force, f_min)
    h = np.zeros(G.shape[0])
    h[pyramid.facets :] = (f_max, -f_min)
    dt = jl.horizon
    pos = (
        2.0 * (lim.q_min - kin.q - kin.v * dt) / dt**2,
        2.0 * (lim.q_max - kin.q - kin.v * dt) / dt**2,
    )
    vel = ((-lim.v_max - kin.v) / dt, (lim.v_max - kin.v) / dt)
    lo, hi = np.maximum(pos[0], vel[0]), np.minimum(pos[1], vel[1])
    disjoint = lo > hi
    lo, hi = np.where(disjoint, pos[0], lo), np.where(disjoint, pos[1], hi)
    a = jl.max_acceleration
    lb = np.full(11, -np.inf)
    ub = np.full(11, np.inf)
    lb[QDD], ub[QDD] = np.clip(lo, -a, a), np.clip(hi, -a, a)
    lb[TAU], ub[TAU] = -tbounds.fraction * lim.tau_max, tbounds.fraction * lim.tau_max
    return {"P": P, "q": q, "A": A, "b": b, "G": G, "h": h, "lb": lb, "ub": ub}


def test_compiled_assembly_matches_the_formulas_in_numpy(
    finger: SyntheticFinger, thumb: SyntheticFinger
) -> None:
    """The compiled blocks against each block's maths written in numpy, over many ticks
    (position gain on the pivot, orientation servo, friction below the margin, joints near
    their limits, outside-the-cone targets)."""
    chain, contact = owners()
    tasks = [
        PivotTask(contact, 1e5, 400.0, 40.0),
        RotationTask(contact, 1.0, 20.0, 9.0, k_orientation=10.0),
        NormalForceTask(contact, 1e3),
        ForceDirectionTask(contact, 1e3),
        Regularization(V, 1e-3, 1e-4, 1e-3),
    ]
    constraints = [
        DynamicsConstraint(chain),
        FrictionPyramid(contact, 5, 0.1),
        NormalForceBounds(contact, 0.5, 2.0, 0.05),
        TorqueBounds(chain, 0.8),
        JointLimits(chain, 0.02),
    ]
    formulation = formulation_of(tasks + constraints)
    rng = np.random.default_rng(5)
    for k, tick in enumerate(finger.trajectory(40) + thumb.trajectory(40)):
        data = apply_tick(formulation, tick, rng=rng)
        data.theta = float(rng.uniform(0.0, 1.0))
        data.axis[:] = tilted(data.normal, 1.5, float(rng.uniform(0, 6)))
        data.orientation[:] = tick.kinematics.R_WE @ _rotation_about(rng.normal(size=3), 0.2)
        data.ratio[:] = rng.normal(scale=0.3, size=2)
        if k % 4 == 0:
            data.friction = 0.05  # below the pyramid's margin: mu_in = 0
        problem = formulation.assemble()
        for name, value in _expected_rows(data, tasks, constraints).items():
            got = getattr(problem, name)
            scale = max(1.0, float(np.abs(value[np.isfinite(value)]).max()))
            np.testing.assert_allclose(got, value, rtol=0, atol=1e-12 * scale, err_msg=name)


def _rotation_about(axis: np.ndarray, angle: float) -> np.ndarray:
    from qpfinger.geometry import axis_angle_to_matrix

    return axis_angle_to_matrix(axis / np.linalg.norm(axis), angle)


def test_a_python_block_assembles_with_the_compiled_ones(finger: SyntheticFinger) -> None:
    """A task written in Python (no kernel) next to the shipped blocks: its rows are in the
    cost exactly as its own ``cost`` says, and the shipped blocks are unchanged by it."""
    from qpfinger.control.qp.base import Task

    class ForceReference(Task):
        name = "force_reference"
        scope = "contact"

        def __init__(self, contact: FingertipContact) -> None:
            super().__init__(3, 10.0)
            self.contact = contact

        def variables(self) -> tuple[str, ...]:
            return (self.contact.force,)

        def compute(self) -> None:
            J, r = self.out
            J[:] = np.eye(3)
            r[:] = self.contact.normal_force * self.contact.normal

    tick = finger.tick()
    tasks, constraints = all_blocks()
    plain_f = formulation_of(tasks + constraints)
    apply_tick(plain_f, tick)
    plain = plain_f.assemble()
    mixed_tasks, mixed_constraints = all_blocks()
    extra = ForceReference(mixed_constraints[1].contact)
    mixed_f = formulation_of([*mixed_tasks[:2], extra, *mixed_tasks[2:], *mixed_constraints])
    apply_tick(mixed_f, tick)
    mixed = mixed_f.assemble()
    P_extra, q_extra = extra.cost(V)
    assert np.abs(P_extra).max() > 0.0
    np.testing.assert_allclose(mixed.P, plain.P + P_extra, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(mixed.q, plain.q + q_extra, rtol=1e-12, atol=1e-9)
    for name in ("A", "b", "G", "h", "lb", "ub"):
        np.testing.assert_array_equal(getattr(mixed, name), getattr(plain, name))


def test_arrays_of_the_wrong_shape_are_rejected_before_the_kernels(finger: SyntheticFinger) -> None:
    """The compiled blocks do not check bounds: a tick whose arrays do not fit the chain
    raises a clear InputError (the chain keeps nothing of it) instead of reading or writing
    past them."""
    from dataclasses import replace

    from qpfinger.exceptions import InputError

    tasks, constraints = all_blocks()
    formulation = formulation_of(tasks + constraints)
    chain = formulation.chains[0]
    good = finger.tick()
    apply_tick(formulation, good)
    kin, limits = good.kinematics, good.limits
    bad_kinematics = [
        ("h", np.zeros(3)), ("J_v", np.zeros((3, 3))), ("M", np.zeros((4, 5))),
        ("dJw_v", np.zeros(2)), ("R_WE", np.eye(2)), ("q", np.zeros(5)),
        ("v", np.zeros(4, dtype=np.float32)), ("M", np.zeros((4, 4, 1))),
    ]  # fmt: skip
    for field, value in bad_kinematics:
        with pytest.raises(InputError, match="shapes"):
            chain.update(replace(kin, **{field: value}), limits)
        assert chain.kinematics is kin  # nothing of the bad tick was kept
    with pytest.raises(InputError, match="shapes"):
        chain.update(kin, replace(limits, tau_max=np.zeros(3)))
    # and a good tick still assembles
    chain.update(kin, limits)
    assert np.isfinite(formulation.assemble().P).all()
