"""Closed-loop control from Python: tracking trajectories, reaching targets
out of reach, limits, and the MCAP logs of the dpik program read back with the
mcap package."""

import os
import pathlib
import signal
import subprocess
import time

import numpy as np
import pytest

import dpik
from conftest import REPO, talos_arms_bent, urdf

BINARY = REPO / "target" / "release" / "dpik"


def bent_panda(robot):
    q = robot.neutral()
    q[3], q[5] = -1.5, 1.5
    return q


def test_panda_tracks_a_circle_to_a_millimetre(robots):
    robot = robots["panda"]
    q0 = bent_panda(robot)
    T = robot.forward_kinematics(q0, "panda_hand_tcp")
    circle = dpik.Trajectory.circle(T[:3, 3] - [0.1, 0, 0], 0.1, 0.5, axis=[0, 0, 1], start=[1, 0, 0], orientation=T)
    pose0, twist0 = circle.sample(0.0)
    np.testing.assert_allclose(pose0, T, atol=1e-12)
    assert circle.duration == float("inf")
    with dpik.Runtime(robot, [dpik.Task("panda_hand_tcp")], damping=1e-4, transport="inproc", deadline=5.0) as rt:
        rt.set_positions(q0)
        r = rt.track([circle], duration=4.0, gain=50.0, max_speed=0.5, max_rate=1.0)
    assert r["ticks"] == 4000
    assert r["tasks"][0]["max_position_error"] < 1e-3, r


def test_waypoints_and_lines_are_followed(robots):
    robot = robots["panda"]
    q0 = bent_panda(robot)
    T = robot.forward_kinematics(q0, "panda_hand_tcp")
    up = T.copy()
    up[2, 3] += 0.05
    side = up.copy()
    side[1, 3] += 0.05
    way = dpik.Trajectory.waypoints([0.0, 0.5, 1.0], [T, up, side])
    assert way.duration == 1.0
    np.testing.assert_allclose(way.sample(0.5)[0], up, atol=1e-12)
    line = dpik.Trajectory.line(T, up, 1.0)
    for traj in [way, line]:
        with dpik.Runtime(robot, [dpik.Task("panda_hand_tcp")], transport="inproc", deadline=5.0) as rt:
            rt.set_positions(q0)
            r = rt.track([traj], duration=1.5, gain=50.0, settle=0.0)
            end = robot.forward_kinematics(rt.positions, "panda_hand_tcp")
        assert r["tasks"][0]["max_position_error"] < 1e-3, r
        np.testing.assert_allclose(end[:3, 3], traj.sample(10.0)[0][:3, 3], atol=1e-4)


def test_an_unreachable_target_is_reported_and_limits_hold(robots):
    robot = robots["panda"]
    goal = np.eye(4)
    goal[:3, 3] = [0.0, 0.0, 2.0]
    task = dpik.Task("panda_hand_tcp", kind="position")
    with dpik.Runtime(robot, [task], damping=1e-4, transport="inproc", deadline=5.0) as rt:
        rt.set_positions(bent_panda(robot))
        r = rt.reach([goal], max_ticks=20000, max_speed=0.5, max_rate=1.0, tol=1e-5)
        q = rt.positions
        assert r["speed"] == np.abs(rt.velocities).max()
    assert not r["converged"] and r["unreachable"], r
    # Damped enough, the stretched arm rests at its best pose.
    assert r["speed"] < 0.1, r
    assert r["tasks"][0]["link"] == "panda_hand_tcp" and not r["tasks"][0]["reached"]
    finite = robot.lower_limits < robot.upper_limits
    assert np.all(q[finite] >= robot.lower_limits[finite]) and np.all(q[finite] <= robot.upper_limits[finite])


def test_limits_set_from_python_are_the_ticks_exact_bounds(robots):
    """A tighter speed limit and an acceleration limit on one joint (a copy
    of the robot: the original keeps its own), and the hand driven hard:
    every tick keeps both, the joint sits at its speed limit, and the
    report counts the joint-ticks held there."""
    robot = robots["panda"]
    slow = robot.with_limits("panda_joint1", velocity=0.3, acceleration=20.0)
    assert slow.velocity_limits[0] == 0.3 and slow.acceleration_limits[0] == 20.0
    assert robot.velocity_limits[0] == 2.175 and np.isinf(robot.acceleration_limits[0])
    goal = robot.forward_kinematics(robot.neutral(), "panda_hand_tcp")
    goal[1, 3] += 0.4
    with dpik.Runtime(slow, [dpik.Task("panda_hand_tcp")], damping=1e-4, transport="inproc", deadline=5.0) as rt:
        rt.set_positions(slow.neutral())
        last = np.zeros(slow.dof)
        held = 0
        for _ in range(300):
            # One tick at a time: the hand's pose reached at gain 200.
            r = rt.reach([goal], dt=0.001, gain=200.0, max_ticks=1, tol=1e-9)
            qdot = rt.velocities
            assert abs(qdot[0]) <= 0.3 + 1e-12
            assert abs(qdot[0] - last[0]) <= 20.0 * 0.001 * (1 + 1e-9)
            held += r["held"]
            last = qdot
    assert held > 0
    with pytest.raises(dpik.InvalidInputError, match="panda_joint1.*acceleration limit -1"):
        robot.with_limits("panda_joint1", acceleration=-1.0)
    with pytest.raises(dpik.UnknownNameError, match="nope"):
        robot.with_limits("nope", velocity=1.0)


def test_a_tick_out_of_sweeps_moves_at_its_last_feasible_point_and_is_counted(robots):
    """Pressed against its limits (a target out of reach), the arm's ticks
    need several sweeps; allowed one, each that runs out is counted, and
    no joint passes its speed limit either way. Zero sweeps are refused."""
    robot = robots["panda"]
    goal = robot.forward_kinematics(robot.neutral(), "panda_hand_tcp")
    goal[:3, 3] = [0.0, 0.0, 2.0]
    runs = {}
    for most in (16, 1):
        with dpik.Runtime(robot, [dpik.Task("panda_hand_tcp")], transport="inproc", deadline=5.0) as rt:
            rt.set_max_sweeps(most)
            rt.set_positions(robot.neutral())
            r = rt.reach([goal], max_ticks=600, tol=1e-9)
            assert np.all(np.abs(rt.velocities) <= robot.velocity_limits * (1 + 1e-12))
            runs[most] = r["sweeps"]
            with pytest.raises(dpik.DpikError, match="max sweeps is 0"):
                rt.set_max_sweeps(0)
    assert runs[16]["max"] > 1 and runs[16]["exhausted"] == 0
    assert runs[1]["max"] == 1 and runs[1]["mean"] == 1.0 and runs[1]["exhausted"] > 0


def test_reach_reports_each_task(robots):
    robot = robots["talos"]
    q0 = talos_arms_bent(robot)
    hands = ["gripper_left_base_link", "gripper_right_base_link"]
    goals = []
    for h in hands:
        g = robot.forward_kinematics(q0, h)
        g[2, 3] += 0.03
        goals.append(g)
    with dpik.Runtime(robot, [dpik.Task(h) for h in hands], transport="inproc", deadline=5.0) as rt:
        rt.set_positions(q0)
        r = rt.reach(goals, tol=1e-5)
    assert r["converged"] and not r["unreachable"]
    assert [t["link"] for t in r["tasks"]] == hands
    assert all(t["reached"] and t["ticks"] is not None for t in r["tasks"])


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: dpik.Trajectory.circle([0, 0, 0], -0.1, 1.0), "radius must be > 0"),
        (lambda: dpik.Trajectory.circle([0, 0, 0], 0.1, 1.0, axis=[0, 0, 0]), "axis has zero length"),
        (lambda: dpik.Trajectory.circle([0, 0, 0], 0.1, 0.0), "circle frequency must be nonzero"),
        (lambda: dpik.Trajectory.circle([0, 0], 0.1, 1.0), r"center: expected shape \(3,\)"),
        (lambda: dpik.Trajectory.waypoints([0.0, 0.0], [np.eye(4), np.eye(4)]), "times must increase"),
        (lambda: dpik.Trajectory.waypoints([0.0], [np.eye(4), np.eye(4)]), "expected one per time"),
        (lambda: dpik.Trajectory.line(np.eye(4), np.eye(3), 1.0), r"end: expected shape \(4, 4\)"),
    ],
)
def test_bad_trajectories(call, match):
    with pytest.raises(dpik.InvalidInputError, match=match):
        call()


def read_mcap(path):
    """Every message of the log, decoded from the protobuf schema it carries
    (mcap-protobuf-support), per topic: (schema name, message)."""
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    per_topic = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None, "the log was finished"
        for schema, channel, message, body in reader.iter_decoded_messages():
            assert schema.encoding == "protobuf" and channel.message_encoding == "protobuf"
            if "timestamp" in body.DESCRIPTOR.fields_by_name:
                stamp = body.timestamp
                assert stamp.seconds * 10**9 + stamp.nanos == message.log_time, channel.topic
            per_topic.setdefault(channel.topic, []).append((schema.name, body))
    return per_topic


def check_every_tick(per_topic):
    ticks = [b.tick for _, b in per_topic["/tick"]]
    assert ticks == list(range(1, len(ticks) + 1))
    for topic, schema in [("/tf", "foxglove.FrameTransforms"), ("/joint_states", "foxglove.JointStates"),
                          ("/targets", "foxglove.PosesInFrame"), ("/tasks", "taskstates.TaskStates"),
                          ("/tick", "tick.Tick")]:
        assert len(per_topic[topic]) == len(ticks), topic
        assert per_topic[topic][0][0] == schema
    assert per_topic["/scene"][0][0] == "foxglove.SceneUpdate"
    assert "<robot" in per_topic["/robot_description"][0][1].data
    return len(ticks)


def test_the_programs_mcap_log_reads_back_with_the_mcap_package(tmp_path):
    log = tmp_path / "run.mcap"
    out = subprocess.run(
        [str(BINARY), "run", urdf("panda"), "--task", "panda_hand_tcp:position:0.4,0.2,0.5",
         "--track", "panda_hand_tcp:circle:0.1,0.5,0,1,0", "--ticks", "1500", "--transport", "inproc",
         "--mcap", str(log), "--quiet"],
        capture_output=True, text=True, timeout=300,
    )
    assert out.returncode == 0, out.stdout + out.stderr
    per_topic = read_mcap(log)
    n = check_every_tick(per_topic)
    assert n > 1500
    names = [j.name for j in per_topic["/joint_states"][0][1].joints]
    assert names[:2] == ["panda_joint1", "panda_joint2"]


def test_a_log_cut_by_ctrl_c_is_complete(tmp_path):
    log = tmp_path / "cut.mcap"
    child = subprocess.Popen(
        [str(BINARY), "run", urdf("panda"), "--task", "panda_hand_tcp:pose", "--track",
         "panda_hand_tcp:circle:0.05,0.5,0,1,0", "--ticks", "10000000", "--mcap", str(log), "--quiet"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )
    deadline = time.time() + 30
    while (not log.exists() or log.stat().st_size < 1_000_000) and time.time() < deadline:
        time.sleep(0.02)
    child.send_signal(signal.SIGINT)
    out, err = child.communicate(timeout=60)
    assert child.returncode == 130, (out, err)
    per_topic = read_mcap(log)
    assert check_every_tick(per_topic) > 50
    assert [b.name for _, b in per_topic["/events"]][-1] == "interrupted"
