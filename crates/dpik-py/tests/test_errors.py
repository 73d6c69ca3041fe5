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
                dpik.TransportError, dpik.ClosedError, dpik.WrongThreadError, dpik.InternalError]:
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
        (lambda: dpik.Runtime(ROBOT, [TASK], cpus=[-1]), r"cpus: expected CPU numbers >= 0, got -1"),
        (lambda: dpik.Runtime(ROBOT, [TASK], cpus=[999]), r"CPU 999 is not one this process may run on"),
        (lambda: solve(q=Q + 1j), r"q: expected real numbers, got complex ones"),
        (lambda: solve(damping="a"), r"damping"),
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
    # Nested deeper than any robot: an error, not a crash of the interpreter.
    for deep in ["<robot name='x'>" + "<a>" * 20000 + "</a>" * 20000 + "</robot>",
                 "<robot name='x'><link name='l'>" + "<a>" * 20000]:
        with pytest.raises(dpik.UrdfError, match="nested more than 256 deep"):
            dpik.Robot.from_urdf_string(deep)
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
    reprs = []
    with dpik.Runtime(ROBOT, [TASK]) as rt:
        def other():
            reprs.append(repr(rt))
            for call in [lambda: rt.step_velocity([np.zeros(6)]), lambda: rt.positions, lambda: rt.dof,
                         lambda: rt.close()]:
                try:
                    call()
                except Exception as e:
                    errors.append(e)

        t = threading.Thread(target=other)
        t.start()
        t.join()
        assert rt.step_velocity([np.zeros(6)]).shape == (15,)
    assert len(errors) == 4, errors
    for e in errors:
        assert isinstance(e, dpik.WrongThreadError), repr(e)
        assert "belongs to the thread that made it" in str(e)
    assert reprs == ["Runtime(dof=15, tasks=1, of another thread)"]


def test_a_rust_panic_arrives_as_an_internal_error_not_a_base_exception():
    from dpik import _dpik

    with pytest.raises(dpik.InternalError, match="dpik panicked, a bug in dpik .*: boom 42"):
        _dpik._panic("boom 42")
    try:
        _dpik._panic("caught by except Exception")
    except Exception as e:  # a PanicException would pass through this
        assert isinstance(e, dpik.DpikError)


def test_every_entry_point_is_guarded_against_panics():
    import pathlib
    import re

    src = pathlib.Path(__file__).resolve().parent.parent / "src"
    if not src.is_dir():
        pytest.skip("the crate's sources are not beside its tests")
    unguarded = []
    for path in sorted(src.glob("*.rs")):
        lines = path.read_text().splitlines()
        for i, line in enumerate(lines):
            if re.fullmatch(r"#\[(pymethods|pyfunction)\]", line.strip()):
                if i == 0 or lines[i - 1].strip() not in ("#[guarded]", "#[dpik_py_macros::guarded]"):
                    unguarded.append(f"{path.name}:{i + 1}")
    assert unguarded == [], "entry points without #[guarded] above them: " + ", ".join(unguarded)


def _sigint_in(seconds):
    import os
    import signal
    import threading

    timer = threading.Timer(seconds, lambda: os.kill(os.getpid(), signal.SIGINT))
    timer.start()
    return timer


def test_ctrl_c_while_connect_waits_for_its_base_raises_keyboard_interrupt_then():
    import time

    files = _own_files()
    timer = _sigint_in(0.5)
    t0 = time.monotonic()
    with pytest.raises(KeyboardInterrupt):
        dpik.Runtime.connect("no_such_base", [dpik.Task("x")], within=120.0)
    elapsed = time.monotonic() - t0
    timer.join()
    # Not a speed claim: without the interrupt the wait would last its 120 s
    # and end in an error; half of it tells the two apart on any machine.
    assert elapsed < 60.0, elapsed
    assert _own_files() == files


def test_ctrl_c_while_a_runtime_starts_raises_keyboard_interrupt_and_leaves_nothing():
    links = "".join(f'<link name="l{i}"/>' for i in range(121))
    joints = "".join(
        f'<joint name="j{i}" type="revolute"><parent link="l{i}"/><child link="l{i + 1}"/>'
        f'<origin xyz="0 0 0.1"/><axis xyz="{i % 2} {1 - i % 2} 0"/>'
        f'<limit lower="-3" upper="3" velocity="2" effort="1"/></joint>'
        for i in range(120)
    )
    robot = dpik.Robot.from_urdf_string(f'<robot name="long">{links}{joints}</robot>')
    files, threads = _own_files(), _threads()
    timer = _sigint_in(0.05)
    with pytest.raises(KeyboardInterrupt):
        with dpik.Runtime(robot, [dpik.Task("l120")], placement="pcu") as rt:
            # A start faster than the signal: it comes at the next call.
            while True:
                rt.step_velocity([np.zeros(6)])
    timer.join()
    assert _own_files() == files
    assert _threads() == threads


def _own_files():
    import os
    import pathlib
    import tempfile

    pid = os.getpid()
    folder = pathlib.Path(tempfile.gettempdir()) / "dpik-iceoryx2"
    ours = [p for p in folder.glob(f"{pid}-*")] if folder.exists() else []
    return len(ours) + len([p for p in pathlib.Path("/dev/shm").glob(f"dpik_{pid}_*")])


def _threads():
    """The PCU worker threads of this process (named dpik-worker-N): other
    libraries' pools (Zenoh's tokio threads, which linger after a session
    closes) come and go on their own."""
    import pathlib

    names = []
    for comm in pathlib.Path("/proc/self/task").glob("*/comm"):
        try:
            names.append(comm.read_text().strip())
        except OSError:  # the thread ended meanwhile
            pass
    return sum(1 for n in names if n.startswith("dpik-worker"))


def test_a_runtime_dropped_on_another_thread_shuts_down_and_leaves_no_file():
    import gc
    import threading

    files, threads = _own_files(), _threads()
    holder = [dpik.Runtime(ROBOT, [TASK], placement="pcu")]
    holder[0].step_velocity([np.zeros(6)])
    assert _own_files() > files and _threads() > threads

    def drop():
        holder.clear()
        gc.collect()

    t = threading.Thread(target=drop)
    t.start()
    t.join()
    assert _own_files() == files
    assert _threads() == threads


def test_a_numpy_scalar_damping_is_uniform():
    a = solve(damping=np.float32(0.01))
    assert np.array_equal(a, solve(damping=float(np.float32(0.01))))
    assert np.array_equal(solve(damping=np.array(0.5)), solve(damping=0.5))


def test_a_negative_tick_budget_or_settle_time_is_refused():
    with dpik.Runtime(ROBOT, [TASK], transport="inproc") as rt:
        for settle in [float("nan"), -1.0]:
            with pytest.raises(dpik.InvalidInputError, match="settle: expected seconds >= 0"):
                rt.track([None], duration=0.1, settle=settle)
        with pytest.raises(dpik.InvalidInputError, match="max_ticks: expected a count >= 0, got -1"):
            rt.reach([np.eye(4)], max_ticks=-1)


def test_a_faulted_runtime_says_so_until_recovered():
    with dpik.Runtime(ROBOT, [TASK], transport="inproc") as rt:
        rt.set_positions(Q)
        rt._inject("left_wrist_pitch", "non_finite")
        with pytest.raises(dpik.FaultError, match="raised a fault"):
            rt.step_velocity([np.zeros(6)])
        for call in [lambda: rt.step_velocity([np.zeros(6)]), lambda: rt.set_positions(Q),
                     lambda: rt.set_locked("left_elbow", True)]:
            with pytest.raises(dpik.FaultError, match=r"faulted at tick .* until recover\(\)"):
                call()
        # A call wrong in itself says so, faulted or not.
        with pytest.raises(dpik.UnknownNameError):
            rt.set_locked("ghost", True)
        with pytest.raises(dpik.InvalidInputError):
            rt.set_positions(Q[:2])
        rt.recover()
        assert np.all(rt.velocities == 0.0)
        expected = solve(targets=[np.full(6, 0.1)])
        assert np.allclose(rt.step_velocity([np.full(6, 0.1)]), expected, atol=1e-9)


def test_a_mimic_of_no_joint_is_reported():
    xml = """<robot name="m"><link name="a"/><link name="b"/><link name="c"/>
    <joint name="j1" type="continuous"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/></joint>
    <joint name="j2" type="continuous"><parent link="b"/><child link="c"/><axis xyz="0 0 1"/>
    <mimic joint="ghost"/></joint></robot>"""
    robot = dpik.Robot.from_urdf_string(xml)
    assert robot.mimic_joints == ["j2"]
    assert robot.broken_mimics == [("j2", "ghost")]


@pytest.mark.parametrize(
    "call",
    [
        lambda: solve(targets=[np.full(6, 1e200)]),
        lambda: dpik.solve_velocity_reference(ROBOT, Q, [TASK], [np.full(6, 1e200)]),
        lambda: dpik.solve_velocity_reference(ROBOT, np.full(15, 1e200), [TASK], [np.zeros(6)]),
        lambda: dpik.Task("left_hand", weight=1e308),
        lambda: dpik.Task("left_hand", selection=np.full((1, 6), 1e200)),
        lambda: solve(damping=1e300),
    ],
)
def test_numbers_too_large_for_a_tick_are_refused(call):
    with pytest.raises(dpik.InvalidInputError, match=r"beyond the ±1e12 dpik accepts"):
        call()
