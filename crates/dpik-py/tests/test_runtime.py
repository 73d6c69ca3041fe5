"""The actor runtime from Python: bit-for-bit equal to solve_velocity, closed
loop on Panda and Talos, stats, closing."""

import numpy as np
import pytest

import dpik
from conftest import EFFECTORS, random_q, talos_arms_bent


@pytest.mark.parametrize(
    "placement,transport",
    [("threads:auto", "iceoryx2"), ("threads:auto", "inproc"), ("threads:1", "iceoryx2"),
     ("threads:3", "iceoryx2"), ("pcu", "iceoryx2"), ("pcu", "inproc"),
     ("processes:2", "iceoryx2")],
)
@pytest.mark.parametrize("name", ["panda", "talos"])
def test_step_velocity_equals_solve_velocity_exactly(name, placement, transport, robots):
    robot = robots[name]
    rng = np.random.default_rng(10)
    tasks = [dpik.Task(link) for link in EFFECTORS[name]]
    mu = rng.uniform(1e-4, 1e-2, robot.dof)
    with dpik.Runtime(robot, tasks, damping=mu, transport=transport, placement=placement,
                      deadline=5.0) as rt:
        for _ in range(3):
            q = random_q(robot, rng)
            targets = [rng.normal(size=t.rows) for t in tasks]
            rt.set_positions(q)
            got = rt.step_velocity(targets)
            want, cost = dpik.solve_velocity(robot, q, tasks, targets, damping=mu, return_cost=True)
            assert np.array_equal(got, want)
            assert rt.cost == cost
            assert np.array_equal(rt.velocities, want)
            assert np.array_equal(rt.positions, q)  # no integration
        stats = rt.stats()
    assert stats["ticks"] == 3
    assert stats["up_bytes"] == dpik.UP_MESSAGE_BYTES == 264
    assert stats["down_bytes"] == dpik.DOWN_MESSAGE_BYTES == 176
    assert stats["latency_p50_us"] > 0 and stats["latency_max_us"] >= stats["latency_p99_us"]
    assert stats["placement"] == placement and stats["transport"] == transport
    edges = stats["edges_in_memory"] + stats["edges_transported"]
    if placement == "pcu":
        assert stats["edges_in_memory"] == 0 and stats["workers"] == edges + 1
    if placement == "threads:1":
        assert stats["edges_transported"] == 0 and stats["workers"] == 1
    assert stats["missed_periods"] == 0  # dt = 0: no period to miss
    assert rt.closed


def target_from(robot, q, link, dz, dyaw):
    """The pose of ``link`` at ``q`` moved by dz (m) up and turned by dyaw (rad)."""
    pose = robot.forward_kinematics(q, link)
    c, s = np.cos(dyaw), np.sin(dyaw)
    pose[:3, :3] = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ pose[:3, :3]
    pose[2, 3] += dz
    return pose


def test_reach_converges_on_panda(robots):
    robot = robots["panda"]
    q0 = robot.neutral() + 0.2
    tasks = [dpik.Task("panda_hand_tcp")]
    goal = target_from(robot, q0, "panda_hand_tcp", -0.1, 0.3)
    with dpik.Runtime(robot, tasks, damping=1e-6, deadline=5.0) as rt:
        rt.set_positions(q0)
        r = rt.reach([goal], dt=0.001, gain=100.0, max_ticks=5000, tol=1e-5, tol_orientation=1e-5)
        assert r["converged"], r
        assert r["position_error"] <= 1e-5 and r["orientation_error"] <= 1e-5
        q = rt.positions
    np.testing.assert_allclose(robot.forward_kinematics(q, "panda_hand_tcp"), goal, atol=5e-5)


def test_reach_converges_on_both_talos_hands_at_once(robots):
    robot = robots["talos"]
    q0 = talos_arms_bent(robot)
    hands = ["gripper_left_base_link", "gripper_right_base_link"]
    tasks = [dpik.Task(link) for link in hands]
    goals = [target_from(robot, q0, hands[0], 0.05, 0.2), target_from(robot, q0, hands[1], -0.05, -0.2)]
    with dpik.Runtime(robot, tasks, damping=1e-6, transport="inproc", deadline=5.0) as rt:
        rt.set_positions(q0)
        r = rt.reach(goals, dt=0.001, gain=100.0, max_ticks=5000, tol=1e-5, tol_orientation=1e-5)
        assert r["converged"], r
        q = rt.positions
    for link, goal in zip(hands, goals):
        np.testing.assert_allclose(robot.forward_kinematics(q, link), goal, atol=5e-5)


def test_stop_commands_zero_velocity(robots):
    robot = robots["panda"]
    with dpik.Runtime(robot, [dpik.Task("panda_hand_tcp")], transport="inproc") as rt:
        rt.set_positions(robot.neutral())
        assert np.any(rt.step_velocity([np.ones(6)]) != 0)
        rt.stop()
        assert np.all(rt.velocities == 0)


def test_several_runtimes_at_once_do_not_see_each_other(robots):
    robot = robots["ur5"]
    rng = np.random.default_rng(11)
    tasks = [dpik.Task("tool0")]
    with dpik.Runtime(robot, tasks, deadline=5.0) as a, dpik.Runtime(robot, tasks, deadline=5.0) as b:
        qa, qb = random_q(robot, rng), random_q(robot, rng)
        a.set_positions(qa)
        b.set_positions(qb)
        ta, tb = [rng.normal(size=6)], [rng.normal(size=6)]
        assert np.array_equal(a.step_velocity(ta), dpik.solve_velocity(robot, qa, tasks, ta))
        assert np.array_equal(b.step_velocity(tb), dpik.solve_velocity(robot, qb, tasks, tb))


@pytest.mark.parametrize("mixed", [False, True], ids=["zenoh", "thread-process-zenoh"])
def test_a_placement_file_runs_the_parts_where_it_says(robots, tmp_path, mixed):
    """``python -m dpik worker --zenoh-listen`` processes on loopback and a
    placement file naming them (and, mixed, a thread and a worker process of
    this host beside one): every tick equals solve_velocity's."""
    import socket
    import subprocess
    import sys

    def endpoint():
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            return f"tcp/127.0.0.1:{s.getsockname()[1]}"

    ends = [endpoint()] if mixed else [endpoint(), endpoint()]
    workers = [subprocess.Popen([sys.executable, "-m", "dpik", "worker", "--zenoh-listen", e]) for e in ends]
    try:
        plan = tmp_path / "hosts.toml"
        if mixed:
            plan.write_text('[[worker]]\nthread = true\n\n'
                            '[[worker]]\nfrom = "panda_joint2"\nprocess = true\n\n'
                            f'[[worker]]\nfrom = "panda_joint5"\nzenoh = "{ends[0]}"\n')
        else:
            plan.write_text(f'[[worker]]\nzenoh = "{ends[0]}"\n\n'
                            f'[[worker]]\nfrom = "panda_joint4"\nzenoh = "{ends[1]}"\n')
        robot = robots["panda"]
        rng = np.random.default_rng(3)
        tasks = [dpik.Task("panda_hand_tcp")]
        with dpik.Runtime(robot, tasks, placement=str(plan), deadline=5.0) as rt:
            for _ in range(3):
                q = random_q(robot, rng)
                targets = [rng.normal(size=6)]
                rt.set_positions(q)
                assert np.array_equal(rt.step_velocity(targets), dpik.solve_velocity(robot, q, tasks, targets))
            stats = rt.stats()
        if mixed:
            assert stats["transport"] == "iceoryx2" and stats["workers"] == 3
            assert stats["edges_transported"] == 2 and stats["edges_over_zenoh"] == 1
        else:
            assert stats["transport"] == "zenoh" and stats["workers"] == 2
            assert stats["edges_transported"] == 1 and stats["edges_over_zenoh"] == 1
    finally:
        for w in workers:
            w.kill()
            w.wait()


def test_python_m_dpik_worker_says_what_is_wrong():
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "dpik", "worker"], stdin=subprocess.DEVNULL,
                       capture_output=True, text=True)
    assert r.returncode == 1 and "does not decode (0 bytes)" in r.stderr
    r = subprocess.run([sys.executable, "-m", "dpik", "worker", "--zenoh-connect", "tcp/127.0.0.1:1"],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "--zenoh-connect needs --zenoh-listen" in r.stderr
