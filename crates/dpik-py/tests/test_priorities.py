"""Strict priorities (ALGORITHM.md §10) from Python: `dpik.Task(priority=)`,
the DP tick against a numpy lexicographic least squares (successive
null-space projections by SVD), the per-level costs, and the runtime."""

import numpy as np
import pytest

import dpik
from conftest import random_q


def rows_of(robot, q, task, theta):
    """W^½ H J and W^½ θ̄ of an absolute task."""
    J = robot.jacobian(q, task.link, task.tool)
    w = np.sqrt(task.weight)
    return w[:, None] * (task.selection @ J), w * theta


def lexicographic(robot, q, tasks, targets, mu):
    """min level 1; among its minimizers, level 2; …; the lowest level with
    Σ μ q̇²: each level minimized over the null space left by the levels
    above (SVD, rank where σ² > 1e-12 of the level's ‖A‖²_F). Returns q̇
    and each level's cost."""
    n = robot.dof
    levels = max(t.priority for t in tasks)
    x, N = np.zeros(n), np.eye(n)
    costs = []
    for level in range(1, levels + 1):
        pairs = [rows_of(robot, q, t, th) for t, th in zip(tasks, targets) if t.priority == level]
        A = np.vstack([a for a, _ in pairs]) if pairs else np.zeros((0, n))
        b = np.concatenate([b for _, b in pairs]) if pairs else np.zeros(0)
        if level == levels:
            full = np.vstack([A, np.sqrt(mu) * np.eye(n)])
            rhs = np.concatenate([b, np.zeros(n)])
            z = np.linalg.lstsq(full @ N, rhs - full @ x, rcond=None)[0]
            x = x + N @ z
            costs.append(float(np.sum((full @ x - rhs) ** 2)))
            break
        AN = A @ N
        u, s, vt = np.linalg.svd(AN, full_matrices=True)
        rank = int(np.sum(s**2 > 1e-12 * np.sum(A**2)))
        z = vt[:rank].T @ ((u[:, :rank].T @ (b - A @ x)) / s[:rank])
        x = x + N @ z
        costs.append(float(np.sum((A @ x - b) ** 2)))
        N = N @ vt[rank:].T
    return x, np.array(costs)


def test_priority_is_a_task_attribute_and_bad_levels_are_refused():
    t = dpik.Task("tool0", kind="position", priority=2)
    assert t.priority == 2
    assert "priority=2" in repr(t)
    assert dpik.Task("tool0").priority == 1
    assert "priority" not in repr(dpik.Task("tool0"))
    assert dpik.Task.relative("a", "b", priority=3).priority == 3
    for bad in (0, 5, -1):
        with pytest.raises(dpik.InvalidInputError, match="priority"):
            dpik.Task("tool0", priority=bad)


@pytest.mark.parametrize("name", ["panda", "talos"])
def test_hierarchies_match_a_numpy_lexicographic_solve(robots, name):
    robot = robots[name]
    rng = np.random.default_rng(26)
    if name == "panda":
        tasks = [
            dpik.Task("panda_hand_tcp", kind="position", priority=1),
            dpik.Task("panda_hand_tcp", kind="orientation", priority=2),
            dpik.Task("panda_link4", kind="position", priority=3),
        ]
    else:
        tasks = [
            dpik.Task("left_sole_link", priority=1),
            dpik.Task("right_sole_link", priority=1),
            dpik.Task("gripper_left_base_link", priority=2),
            dpik.Task("gripper_right_base_link", priority=2),
            dpik.Task("head_2_link", kind="orientation", priority=3),
        ]
    for mu in (1e-4, 1e-6):
        q = random_q(robot, rng)
        targets = [rng.normal(size=t.rows) for t in tasks]
        want, want_costs = lexicographic(robot, q, tasks, targets, mu)
        qdot, costs = dpik.solve_velocity(robot, q, tasks, targets, damping=mu, return_cost="levels")
        assert costs.shape == (3,)
        scale = np.maximum(want_costs, 1.0)
        assert np.all(np.abs(costs - want_costs) <= 1e-8 * scale), (costs, want_costs)
        assert np.linalg.norm(qdot - want) <= 1e-7 * max(1.0, np.linalg.norm(want))
        # The reference solver, and the total.
        ref, ref_costs = dpik.solve_velocity_reference(
            robot, q, tasks, targets, damping=mu, return_cost="levels"
        )
        assert np.linalg.norm(qdot - ref) <= 1e-9 * max(1.0, np.linalg.norm(ref))
        assert np.all(np.abs(ref_costs - costs) <= 1e-9 * scale)
        _, total = dpik.solve_velocity(robot, q, tasks, targets, damping=mu, return_cost=True)
        assert total == pytest.approx(costs.sum(), rel=1e-12)


def test_a_level_one_task_is_held_while_level_two_does_what_it_can(robots):
    """Level 1 holds the panda's hand still; level 2 asks the elbow to move:
    the hand stays (to rounding), the elbow moves as far as the hand allows
    (its self-motion: one direction of the three)."""
    robot = robots["panda"]
    q = random_q(robot, np.random.default_rng(3))
    tasks = [dpik.Task("panda_hand_tcp", priority=1), dpik.Task("panda_link4", kind="position", priority=2)]
    targets = [np.zeros(6), np.array([0.0, 0.1, 0.0])]
    qdot, costs = dpik.solve_velocity(robot, q, tasks, targets, damping=1e-6, return_cost="levels")
    hand = robot.jacobian(q, "panda_hand_tcp") @ qdot
    assert np.linalg.norm(hand) < 1e-9
    assert costs[0] < 1e-18
    elbow = robot.jacobian(q, "panda_link4")[3:] @ qdot
    assert 0.0 < costs[1] < 0.1**2 and np.linalg.norm(elbow) > 1e-3


def test_the_runtime_honours_priorities(robots):
    robot = robots["panda"]
    tasks = [dpik.Task("panda_hand_tcp", priority=1), dpik.Task("panda_link4", kind="position", priority=2)]
    targets = [np.zeros(6), np.array([0.0, 0.1, 0.0])]
    want, want_costs = dpik.solve_velocity(robot, robot.neutral(), tasks, targets, return_cost="levels")
    with dpik.Runtime(robot, tasks) as rt:
        qdot = rt.step_velocity(targets)
        assert np.array_equal(qdot, want)
        assert np.array_equal(rt.level_costs, want_costs)
        assert rt.cost == pytest.approx(want_costs.sum(), rel=1e-15)


def test_return_cost_takes_false_true_or_levels(robots):
    robot = robots["panda"]
    t = [dpik.Task("panda_hand_tcp")]
    with pytest.raises(dpik.InvalidInputError, match="return_cost"):
        dpik.solve_velocity(robot, robot.neutral(), t, [np.zeros(6)], return_cost="total")
