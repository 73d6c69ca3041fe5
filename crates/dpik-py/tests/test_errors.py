"""Bad inputs: each a clear exception naming the argument, never a crash."""

import numpy as np
import pytest

import dpik

ROBOT = dpik.Robot.default()
TASK = dpik.Task("left_hand")
Q = ROBOT.neutral()


def solve(q=Q, tasks=(TASK,), targets=(np.zeros(6),), **kw):
    return dpik.solve_velocity(ROBOT, q, list(tasks), list(targets), **kw)


def test_the_hierarchy():
    for cls in [dpik.UrdfError, dpik.UnknownNameError, dpik.InvalidInputError, dpik.FaultError,
                dpik.TransportError, dpik.ClosedError]:
        assert issubclass(cls, dpik.DpikError)
    assert issubclass(dpik.InvalidInputError, ValueError)
    assert issubclass(dpik.UnknownNameError, LookupError)


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: solve(q=Q[:3]), r"q: expected shape \(15,\), got \(3,\)"),
        (lambda: solve(q=np.zeros((15, 1))), r"q: expected shape \(15,\), got \(15, 1\)"),
        (lambda: solve(q=["a"] * 15), r"q: not an array of numbers"),
        (lambda: solve(targets=[np.zeros(3)]), r"targets\[0\]: expected shape \(6,\), got \(3,\)"),
        (lambda: solve(targets=[]), r"targets: expected one array per task \(1\), got 0"),
        (lambda: solve(targets=[np.zeros(6)] * 3), r"targets: expected one array per task \(1\), got 3"),
        (
            lambda: dpik.solve_velocity(ROBOT, Q, [TASK], (np.zeros(6) for _ in range(3))),
            r"targets: expected one array per task \(1\), got 3",
        ),
        (lambda: solve(tasks=[3]), r"tasks\[0\]: expected a dpik.Task, got int"),
        (lambda: solve(damping=np.ones(4)), r"damping: expected shape \(15,\), got \(4,\)"),
        (lambda: solve(damping=-1.0), r"joint 'trunk_yaw': damping is -1"),
        (lambda: solve(q=np.full(15, np.nan)), r"joint 'trunk_yaw': position contains a non-finite"),
        (lambda: solve(targets=[np.full(6, np.inf)]), r"task 0 on link 'left_hand'"),
        (lambda: dpik.Task("left_hand", kind="speed"), r"unknown task kind 'speed'"),
        (lambda: dpik.Task("left_hand", selection=np.zeros((7, 6))), r"selection: expected 1 to 6 rows"),
        (lambda: dpik.Task("left_hand", selection=np.zeros((2, 5))), r"selection: expected shape \(m, 6\)"),
        (lambda: dpik.Task("left_hand", weight=-2.0), r"weight"),
        (lambda: dpik.Task("left_hand", kind="position", weight=[1, 2]), r"weight: expected shape \(3,\)"),
        (lambda: dpik.Task("left_hand", tool=np.eye(3)), r"tool: expected shape \(4, 4\)"),
        (lambda: dpik.Task("left_hand", tool=2 * np.eye(4)), r"tool: .*not a rotation|last row"),
        (lambda: ROBOT.jacobian(Q, "left_hand", tool=np.full((4, 4), np.nan)), r"tool: has a non-finite"),
        (lambda: dpik.Runtime(ROBOT, [TASK], transport="udp"), r"unknown transport 'udp'"),
        (lambda: dpik.Runtime(ROBOT, [TASK], placement="threads:0"), r"placement 'threads:0'"),
        (lambda: dpik.Runtime(ROBOT, [TASK], placement="hosts"), r"unknown placement 'hosts'"),
        (lambda: dpik.Runtime(ROBOT, [TASK], deadline=0.0), r"deadline"),
        (lambda: dpik.Runtime(ROBOT, [TASK], deadline=1e300), r"deadline"),
        (lambda: dpik.Runtime(ROBOT, [TASK], deadline=1e9), r"deadline"),
        (lambda: dpik.Runtime(ROBOT, [TASK], live="localhost"), r"HOST:PORT"),
    ],
)
def test_invalid_input(call, match):
    with pytest.raises(dpik.InvalidInputError, match=match):
        call()


def test_unknown_names_list_the_known_ones():
    with pytest.raises(dpik.UnknownNameError, match=r"unknown link 'hand'; the links are: base_link"):
        solve(tasks=[dpik.Task("hand")])
    with pytest.raises(dpik.UnknownNameError, match="unknown link 'nope'"):
        ROBOT.forward_kinematics(Q, "nope")
    with pytest.raises(dpik.UnknownNameError, match="unknown link 'nope'"):
        dpik.Runtime(ROBOT, [dpik.Task("nope")], transport="inproc")
    with dpik.Runtime(ROBOT, [TASK], transport="inproc") as rt:
        with pytest.raises(dpik.UnknownNameError, match="unknown joint 'elbow'"):
            rt.set_locked("elbow", True)


def test_bad_urdfs(tmp_path):
    with pytest.raises(dpik.UrdfError, match="cannot read URDF file"):
        dpik.Robot.from_urdf(tmp_path / "missing.urdf")
    with pytest.raises(dpik.UrdfError, match="malformed XML"):
        dpik.Robot.from_urdf_string("<robot name='x'><link name='a'></robot>")
    bad = tmp_path / "bad.urdf"
    bad.write_text(
        "<robot name='r'><link name='a'/><link name='b'/>"
        "<joint name='j' type='revolute'><parent link='a'/><child link='c'/>"
        "<axis xyz='0 0 1'/><limit lower='-1' upper='1' effort='1' velocity='1'/></joint></robot>"
    )
    with pytest.raises(dpik.UrdfError, match=r"bad.urdf:1: joint 'j' refers to unknown child link 'c'"):
        dpik.Robot.from_urdf(str(bad))


def test_a_closed_runtime_refuses_everything_but_close():
    rt = dpik.Runtime(ROBOT, [TASK], transport="inproc")
    rt.set_positions(Q)
    rt.close()
    assert rt.closed
    rt.close()  # twice is fine
    for call in [lambda: rt.set_positions(Q), lambda: rt.step_velocity([np.zeros(6)]), lambda: rt.positions,
                 lambda: rt.stats(), lambda: rt.stop(), lambda: rt.reach([np.eye(4)])]:
        with pytest.raises(dpik.ClosedError, match="the runtime is closed"):
            call()


def test_runtime_argument_errors():
    with dpik.Runtime(ROBOT, [TASK], transport="inproc") as rt:
        with pytest.raises(dpik.InvalidInputError, match=r"q: expected shape \(15,\)"):
            rt.set_positions(np.zeros(2))
        with pytest.raises(dpik.InvalidInputError, match=r"poses: expected one per task \(1\), got 2"):
            rt.reach([np.eye(4), np.eye(4)])
        with pytest.raises(dpik.InvalidInputError, match=r"poses\[0\]: expected shape \(4, 4\)"):
            rt.reach([np.eye(3)])
        with pytest.raises(dpik.InvalidInputError, match="dt: expected seconds > 0"):
            rt.reach([np.eye(4)], dt=-1.0)
        with pytest.raises(dpik.InvalidInputError, match="gain"):
            rt.reach([np.eye(4)], gain=float("nan"))
        # The runtime still works after refusing.
        assert rt.step_velocity([np.zeros(6)]).shape == (15,)


def test_a_runtime_used_from_another_thread_raises_instead_of_crashing():
    import threading

    errors = []
    with dpik.Runtime(ROBOT, [TASK], transport="inproc") as rt:
        def other():
            try:
                rt.step_velocity([np.zeros(6)])
            except BaseException as e:  # pyo3 raises a RuntimeError-like panic exception
                errors.append(e)

        t = threading.Thread(target=other)
        t.start()
        t.join()
        assert rt.step_velocity([np.zeros(6)]).shape == (15,)
    assert len(errors) == 1 and "thread" in str(errors[0]).lower()
