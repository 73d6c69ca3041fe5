"""Module files and module processes from Python: a robot split into
modules and assembled again is the same robot; module processes started
with ``python -m dpik modules run`` are found by ``Runtime.connect`` and
tick as ``solve_velocity``."""

import socket
import subprocess
import sys
import time

import numpy as np
import pytest

import dpik
from conftest import random_q, urdf


def test_a_split_robot_is_the_same_robot(tmp_path, robots):
    names = dpik.split_modules(urdf("panda"), tmp_path / "panda")
    panda = robots["panda"]
    assert names[0] == "panda_link0" and len(names) == panda.dof + 1
    assembled = dpik.Robot.from_modules(tmp_path / "panda")
    assert assembled.joint_names == panda.joint_names
    rng = np.random.default_rng(5)
    tasks = [dpik.Task("panda_hand_tcp")]
    q = random_q(panda, rng)
    targets = [rng.normal(size=6)]
    assert np.array_equal(dpik.solve_velocity(assembled, q, tasks, targets),
                          dpik.solve_velocity(panda, q, tasks, targets))


def test_a_bad_plug_raises_urdf_error_naming_module_and_connector(tmp_path):
    dpik.split_modules(urdf("panda"), tmp_path / "p")
    plugs = tmp_path / "p" / "plugs.toml"
    plugs.write_text(plugs.read_text().replace('"panda_joint2:c0"', '"panda_joint2:c5"'))
    with pytest.raises(dpik.UrdfError, match="module 'panda_joint3'.*has no connector 'c5'"):
        dpik.Robot.from_modules(tmp_path / "p")


def split_panda(folder):
    """Panda split into module files in ``folder``: a free Zenoh endpoint for
    its base, each module's plug, and the command that runs a module."""
    dpik.split_modules(urdf("panda"), folder)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        endpoint = f"tcp/127.0.0.1:{s.getsockname()[1]}"
    plugs = {}
    for line in (folder / "plugs.toml").read_text().splitlines():
        if " = " in line and not line.startswith("base"):
            k, v = line.split(" = ")
            plugs[k.strip().strip('"')] = v.strip().strip('"')
    return endpoint, plugs, [sys.executable, "-m", "dpik", "modules", "run"]


def test_module_processes_are_found_and_tick_as_solve_velocity(tmp_path, robots):
    endpoint, plugs, run = split_panda(tmp_path / "m")
    procs = [subprocess.Popen(run + [str(tmp_path / "m" / "panda_link0.module.urdf"),
                                     "--zenoh-listen", endpoint])]
    procs += [subprocess.Popen(run + [str(tmp_path / "m" / f"{m}.module.urdf"), "--plug", p,
                                      "--zenoh-connect", endpoint]) for m, p in plugs.items()]
    try:
        tasks = [dpik.Task("panda_hand_tcp")]
        until = time.monotonic() + 30
        while True:
            rt = dpik.Runtime.connect("panda_link0", tasks, zenoh_connect=[endpoint], deadline=5.0)
            if rt.dof == 9 or time.monotonic() > until:
                break
            rt.close()
        with rt:
            assert rt.robot.joint_names == robots["panda"].joint_names
            rng = np.random.default_rng(8)
            for _ in range(3):
                q = random_q(rt.robot, rng)
                targets = [rng.normal(size=6)]
                rt.set_positions(q)
                assert np.array_equal(rt.step_velocity(targets),
                                      dpik.solve_velocity(rt.robot, q, tasks, targets))
            stats = rt.stats()
        assert stats["placement"] == "modules:panda_link0" and stats["workers"] == 10
    finally:
        for p in procs:
            p.kill()
            p.wait()


def test_connect_names_the_modules_alive_when_the_base_is_not_there():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        endpoint = f"tcp/127.0.0.1:{s.getsockname()[1]}"
    with pytest.raises(dpik.UrdfError, match="module 'ghost': no such module is running"):
        dpik.Runtime.connect("ghost", [], zenoh_connect=[endpoint], within=0.5)


def test_a_connected_runtime_follows_modules_that_join_and_are_lost(tmp_path):
    """Panda's first three modules, then the rest of the arm plugged in
    while the robot runs (it joins at a tick boundary), then its
    panda_joint4 killed: with ``on_loss="continue"`` it and the modules
    below it leave, and the task on panda_link3 still converges."""
    endpoint, plugs, run = split_panda(tmp_path / "m")

    def start(m):
        file = str(tmp_path / "m" / f"{m}.module.urdf")
        if m == "panda_link0":
            return subprocess.Popen(run + [file, "--zenoh-listen", endpoint])
        return subprocess.Popen(run + [file, "--plug", plugs[m], "--zenoh-connect", endpoint])

    first = ["panda_link0", "panda_joint1", "panda_joint2", "panda_joint3"]
    procs = {m: start(m) for m in first}
    try:
        tasks = [dpik.Task("panda_link3", kind="position")]
        until = time.monotonic() + 30
        while True:
            rt = dpik.Runtime.connect("panda_link0", tasks, zenoh_connect=[endpoint],
                                      deadline=0.5, on_loss="continue")
            if rt.dof == 3 or time.monotonic() > until:
                break
            rt.close()
        with rt:
            assert rt.dof == 3 and rt.events() == []

            def until_event():
                deadline = time.monotonic() + 30
                while time.monotonic() < deadline:
                    try:
                        rt.step_velocity([np.zeros(3)])
                    except dpik.FaultError:
                        pass
                    events = rt.events()
                    if events:
                        return events
                raise AssertionError("no event within 30 s")

            for m in plugs:
                if m not in procs:
                    procs[m] = start(m)
            [joined] = until_event()
            assert joined["kind"] == "joined" and len(joined["modules"]) == 6, joined
            assert rt.dof == 9 and "panda_hand_tcp" in rt.robot.link_names
            procs["panda_joint4"].kill()
            procs["panda_joint4"].wait()
            [left] = until_event()
            assert left["kind"] == "left" and not left["asked"], left
            assert "panda_joint4" in left["modules"] and len(left["modules"]) == 6
            assert rt.dof == 3
            goal = rt.robot.forward_kinematics(np.full(3, 0.2), "panda_link3")
            r = rt.reach([goal], tol=1e-4)
            assert r["converged"] and not r["tasks"][0]["lost"], r
    finally:
        for p in procs.values():
            p.kill()
            p.wait()
