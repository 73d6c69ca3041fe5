"""Forward kinematics, Jacobians, q̇ and cost against an independent numpy
oracle and against Pinocchio, on Panda, UR5 and Talos (example-robot-data)."""

import numpy as np
import pytest

import dpik
from conftest import EFFECTORS, URDFS, random_q


def numpy_oracle(robot, q, tasks, targets, mu):
    """min Σ‖θ̄ − H J q̇‖²_W + Σ μ q̇² from robot.jacobian, by lstsq of the
    augmented system [W^½ H J; √M] q̇ ≈ [W^½ θ̄; 0]."""
    rows, rhs = [], []
    for task, theta in zip(tasks, targets):
        J = robot.jacobian(q, task.link, task.tool)
        w = np.sqrt(task.weight)[:, None]
        rows.append(w * (task.selection @ J))
        rhs.append(np.sqrt(task.weight) * theta)
    return solve_stacked(np.vstack(rows), np.concatenate(rhs), mu)


def solve_stacked(A, b, mu):
    mu = np.broadcast_to(mu, (A.shape[1],))
    aug = np.vstack([A, np.diag(np.sqrt(mu))])
    qdot = np.linalg.lstsq(aug, np.concatenate([b, np.zeros(A.shape[1])]), rcond=None)[0]
    cost = np.sum((b - A @ qdot) ** 2) + np.sum(mu * qdot**2)
    return qdot, cost


def targets_for(tasks, rng):
    return [rng.normal(size=t.rows) for t in tasks]


@pytest.mark.parametrize("name", list(URDFS))
def test_forward_kinematics_matches_pinocchio(name, robots, pinocchio_models):
    robot, pin = robots[name], pinocchio_models[name]
    rng = np.random.default_rng(1)
    for _ in range(5):
        q = random_q(robot, rng)
        for link in EFFECTORS[name]:
            np.testing.assert_allclose(robot.forward_kinematics(q, link), pin.pose(q, link), atol=1e-12)


@pytest.mark.parametrize("name", list(URDFS))
def test_jacobian_matches_pinocchio(name, robots, pinocchio_models):
    robot, pin = robots[name], pinocchio_models[name]
    rng = np.random.default_rng(2)
    for _ in range(5):
        q = random_q(robot, rng)
        for link in EFFECTORS[name]:
            np.testing.assert_allclose(robot.jacobian(q, link), pin.jacobian(q, link), atol=1e-12)


@pytest.mark.parametrize("name", list(URDFS))
def test_jacobian_matches_finite_differences_of_forward_kinematics(name, robots):
    robot = robots[name]
    rng = np.random.default_rng(3)
    q = random_q(robot, rng)
    link = EFFECTORS[name][0]
    J = robot.jacobian(q, link)
    h = 1e-6
    for j in range(robot.dof):
        dq = np.zeros(robot.dof)
        dq[j] = h
        a, b = robot.forward_kinematics(q + dq, link), robot.forward_kinematics(q - dq, link)
        v = (a[:3, 3] - b[:3, 3]) / (2 * h)
        dR = (a[:3, :3] - b[:3, :3]) / (2 * h) @ robot.forward_kinematics(q, link)[:3, :3].T
        w = np.array([dR[2, 1], dR[0, 2], dR[1, 0]])
        np.testing.assert_allclose(J[:, j], np.concatenate([w, v]), atol=1e-7)


@pytest.mark.parametrize("name", list(URDFS))
def test_qdot_and_cost_match_numpy_oracle_and_pinocchio(name, robots, pinocchio_models):
    robot, pin = robots[name], pinocchio_models[name]
    rng = np.random.default_rng(4)
    tasks = [dpik.Task(link) for link in EFFECTORS[name]]
    for mu in [1e-6, 1e-3, rng.uniform(1e-4, 1e-1, robot.dof)]:
        q = random_q(robot, rng)
        targets = targets_for(tasks, rng)
        qdot, cost = dpik.solve_velocity(robot, q, tasks, targets, damping=mu, return_cost=True)
        want, want_cost = numpy_oracle(robot, q, tasks, targets, mu)
        scale = np.linalg.norm(want)
        np.testing.assert_allclose(qdot, want, atol=1e-9 * scale)
        assert cost == pytest.approx(want_cost, rel=1e-9, abs=1e-12)
        # The same optimum from Pinocchio's Jacobians.
        A = np.vstack([pin.jacobian(q, t.link) for t in tasks])
        pin_qdot, pin_cost = solve_stacked(A, np.concatenate(targets), mu)
        np.testing.assert_allclose(qdot, pin_qdot, atol=1e-9 * scale)
        assert cost == pytest.approx(pin_cost, rel=1e-9, abs=1e-12)


def test_reference_solver_agrees(robots):
    robot = robots["talos"]
    rng = np.random.default_rng(5)
    tasks = [dpik.Task(link) for link in EFFECTORS["talos"]]
    q = random_q(robot, rng)
    targets = targets_for(tasks, rng)
    a, ca = dpik.solve_velocity(robot, q, tasks, targets, damping=1e-4, return_cost=True)
    b, cb = dpik.solve_velocity_reference(robot, q, tasks, targets, damping=1e-4, return_cost=True)
    np.testing.assert_allclose(a, b, atol=1e-9 * np.linalg.norm(b))
    assert ca == pytest.approx(cb, rel=1e-9)


def test_partial_tasks_tools_and_weights_match_numpy_oracle(robots):
    """Position, orientation and a rank-deficient selection, a tool frame,
    per-row weights, on two Talos hands at once."""
    robot = robots["talos"]
    rng = np.random.default_rng(6)
    tool = np.eye(4)
    tool[:3, 3] = [0.0, 0.02, -0.1]
    c, s = np.cos(0.3), np.sin(0.3)
    tool[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    H = np.array([[0, 0, 0, 1, 1, 0], [0, 0, 0, 2, 2, 0], [1, 0, 0, 0, 0, 1.0]])  # rank 2
    tasks = [
        dpik.Task("gripper_left_base_link", kind="position", tool=tool, weight=[1.0, 2.0, 0.5]),
        dpik.Task("gripper_right_base_link", kind="orientation", weight=3.0),
        dpik.Task("left_sole_link", selection=H),
        dpik.Task("torso_2_link", kind="pose", weight=0.1),
    ]
    assert [t.rows for t in tasks] == [3, 3, 3, 6]
    for _ in range(3):
        q = random_q(robot, rng)
        targets = targets_for(tasks, rng)
        qdot, cost = dpik.solve_velocity(robot, q, tasks, targets, damping=1e-5, return_cost=True)
        want, want_cost = numpy_oracle(robot, q, tasks, targets, 1e-5)
        np.testing.assert_allclose(qdot, want, atol=1e-9 * np.linalg.norm(want))
        assert cost == pytest.approx(want_cost, rel=1e-9)


def test_a_task_on_the_default_robot_behind_a_fixed_joint():
    robot = dpik.Robot.default()
    assert robot.dof == 15 and "left_hand" in robot.link_names
    kinds = [p["kind"] for p in robot.pcus()]
    assert kinds.count("root") == 1 and kinds.count("ynode") == 1 and kinds.count("joint") == 15
    tasks = [dpik.Task("left_hand"), dpik.Task("right_hand", kind="position")]
    q = robot.neutral()
    targets = [np.array([0, 0, 0.1, 0.05, 0, 0]), np.array([0, -0.05, 0.0])]
    qdot = dpik.solve_velocity(robot, q, tasks, targets)
    want, _ = numpy_oracle(robot, q, tasks, targets, dpik.DEFAULT_DAMPING)
    np.testing.assert_allclose(qdot, want, atol=1e-9 * np.linalg.norm(want))


def test_solve_velocity_with_a_period_keeps_the_limits_exactly(robots):
    """Panda's hand asked for more than its joints' speed limits allow: the
    velocity-only solve passes them; with ``dt`` every joint stays within
    its bounds over the period, some sit on them, and the cost is no lower
    than the unbounded optimum's. A period that is none is refused."""
    robot = robots["panda"]
    q = robot.neutral()
    q[3], q[5] = -1.5, 1.5
    task = dpik.Task("panda_hand_tcp")
    targets = [np.array([2.0, -1.0, 3.0, 4.0, -5.0, 6.0])]
    free, free_cost = dpik.solve_velocity(robot, q, [task], targets, damping=1e-4, return_cost=True)
    v = robot.velocity_limits
    assert np.any(np.abs(free) > v)
    dt = 0.001
    qdot, cost = dpik.solve_velocity(robot, q, [task], targets, damping=1e-4, return_cost=True, dt=dt)
    lo = np.maximum(-v, (robot.lower_limits - q) / dt)
    hi = np.minimum(v, (robot.upper_limits - q) / dt)
    assert np.all(qdot >= lo - 1e-12) and np.all(qdot <= hi + 1e-12)
    assert np.sum(np.isclose(np.abs(qdot), v, rtol=0, atol=1e-12)) >= 2
    assert cost >= free_cost
    for bad in [0.0, -1.0, float("nan")]:
        with pytest.raises(dpik.InvalidInputError, match="dt"):
            dpik.solve_velocity(robot, q, [task], targets, dt=bad)
