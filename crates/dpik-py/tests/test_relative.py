"""Relative tasks and closed chains (ALGORITHM.md §9) from Python: the DP
tick against a numpy oracle of the rows H (J_a − J_b) at a's tool point, and
the errors of the cases dpik refuses."""

import numpy as np
import pytest

import dpik
from conftest import random_q


def relative_rows(robot, q, task):
    """W^½ H (J_a(p) − J_b(p)), p a's tool point: J_b from b's link with the
    tool that puts the same world point (and axes) on b."""
    a = robot.forward_kinematics(q, task.link) @ task.tool
    b = robot.forward_kinematics(q, task.relative_to)
    on_b = np.linalg.inv(b) @ a
    J = robot.jacobian(q, task.link, task.tool) - robot.jacobian(q, task.relative_to, on_b)
    return np.sqrt(task.weight)[:, None] * (task.selection @ J)


def test_talos_grippers_relative_to_each_other_match_numpy(robots):
    from test_kinematics import solve_stacked

    robot = robots["talos"]
    rng = np.random.default_rng(4)
    tool = np.eye(4)
    tool[:3, 3] = [0.0, 0.0, -0.1]
    tasks = [
        dpik.Task.relative("gripper_left_base_link", "gripper_right_base_link", tool=tool, weight=3.0),
        dpik.Task("left_sole_link"),
        dpik.Task("right_sole_link"),
        dpik.Task.relative("left_sole_link", "base_link", kind="position"),
    ]
    assert tasks[0].relative_to == "gripper_right_base_link"
    assert "relative_to" in repr(tasks[0])
    for _ in range(3):
        q = random_q(robot, rng)
        targets = [rng.normal(size=t.rows) for t in tasks]
        rows, rhs = [], []
        for t, theta in zip(tasks, targets):
            if t.relative_to is None:
                J = robot.jacobian(q, t.link, t.tool)
                rows.append(np.sqrt(t.weight)[:, None] * (t.selection @ J))
            else:
                rows.append(relative_rows(robot, q, t))
            rhs.append(np.sqrt(t.weight) * theta)
        want, want_cost = solve_stacked(np.vstack(rows), np.concatenate(rhs), 1e-4)
        qdot, cost = dpik.solve_velocity(robot, q, tasks, targets, damping=1e-4, return_cost=True)
        assert np.linalg.norm(qdot - want) <= 1e-8 * max(1.0, np.linalg.norm(want))
        assert abs(cost - want_cost) <= 1e-8 * max(1e-12, want_cost)
        ref, ref_cost = dpik.solve_velocity_reference(robot, q, tasks, targets, damping=1e-4, return_cost=True)
        assert np.linalg.norm(qdot - ref) <= 1e-9 * max(1.0, np.linalg.norm(ref))


def test_relative_tasks_sharing_a_path_are_refused(robots):
    robot = robots["talos"]
    q = robot.neutral()
    tasks = [
        dpik.Task.rigid("gripper_left_base_link", "gripper_right_base_link"),
        dpik.Task.relative("arm_left_7_link", "base_link"),
    ]
    assert tasks[0].rigid_hold
    with pytest.raises(dpik.InvalidInputError, match="share PCU"):
        dpik.solve_velocity(robot, q, tasks, [np.zeros(6), np.zeros(6)])
    same = [dpik.Task.relative("gripper_left_base_link", "gripper_left_base_link")]
    with pytest.raises(dpik.InvalidInputError, match="same body"):
        dpik.solve_velocity(robot, q, same, [np.zeros(6)])
    with pytest.raises(dpik.InvalidInputError, match="share PCU"):
        dpik.Runtime(robot, tasks, transport="inproc")


def test_the_runtime_solves_relative_tasks_bit_for_bit(robots):
    robot = robots["talos"]
    q = robot.neutral() + 0.1
    tasks = [
        dpik.Task.relative("gripper_left_base_link", "gripper_right_base_link"),
        dpik.Task("left_sole_link"),
    ]
    targets = [np.array([0.1, -0.2, 0.05, 0.3, 0.0, -0.1]), np.zeros(6)]
    want = dpik.solve_velocity(robot, q, tasks, targets)
    for transport, placement in [("inproc", "pcu"), ("iceoryx2", "threads:2")]:
        with dpik.Runtime(robot, tasks, transport=transport, placement=placement) as rt:
            rt.set_positions(q)
            got = rt.step_velocity(targets)
            stats = rt.stats()
        assert np.array_equal(got, want), (transport, placement)
        # Both arms carry the coupled messages (2 KB each).
        assert stats["coupled_messages_per_tick"] > 20, stats
        assert stats["coupled_bytes"] > 2000, stats
