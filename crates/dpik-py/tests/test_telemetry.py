"""What a Python control loop shows: `Runtime(mcap=...)` writes an MCAP log
that decodes with the mcap packages, and `Runtime(live=...)` serves the
Foxglove WebSocket protocol to a viewer, which receives every tick on /tf."""

import base64
import json
import threading

import numpy as np

import dpik
from test_control import bent_panda, check_every_tick, read_mcap


def test_a_runtime_logs_every_tick_of_its_loops(robots, tmp_path):
    robot = robots["panda"]
    log = tmp_path / "py.mcap"
    with dpik.Runtime(robot, [dpik.Task("panda_hand_tcp")], transport="inproc", deadline=5.0, mcap=log) as rt:
        rt.set_positions(bent_panda(robot))
        goal = robot.forward_kinematics(bent_panda(robot), "panda_hand_tcp")
        goal[2, 3] += 0.02
        r = rt.reach([goal])
        rt.step_velocity([np.zeros(6)])
        assert rt.live_port is None
    per_topic = read_mcap(log)
    assert check_every_tick(per_topic) == r["ticks"] + 1
    target = per_topic["/targets"][0][1].poses[0].position
    np.testing.assert_allclose([target.x, target.y, target.z], goal[:3, 3], atol=1e-12)


def frame_transforms(schema_b64):
    """The message class of foxglove.FrameTransforms from the schema the
    server advertises."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    files = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(schema_b64))
    pool = descriptor_pool.DescriptorPool()
    for f in files.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName("foxglove.FrameTransforms"))


def test_a_viewer_receives_every_tick_of_a_live_runtime(robots):
    from websockets.sync.client import connect

    robot = robots["panda"]
    got, ready, errors = [], threading.Event(), []

    def viewer(port):
        try:
            with connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"], open_timeout=10) as ws:
                tf = None
                while tf is None:
                    m = json.loads(ws.recv(timeout=10))
                    if m["op"] == "advertise":
                        tf = next((c for c in m["channels"] if c["topic"] == "/tf"), None)
                cls = frame_transforms(tf["schema"])
                ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 3, "channelId": tf["id"]}]}))
                ready.set()
                while len(got) < 200:
                    b = ws.recv(timeout=10)
                    if isinstance(b, bytes) and b[0] == 1:
                        assert int.from_bytes(b[1:5], "little") == 3
                        msg = cls.FromString(b[13:])
                        got.append((int.from_bytes(b[5:13], "little"), [t.child_frame_id for t in msg.transforms]))
        except Exception as e:  # reported by the test's thread
            errors.append(e)
            ready.set()

    with dpik.Runtime(robot, [dpik.Task("panda_hand_tcp")], transport="inproc", deadline=5.0,
                      live="127.0.0.1:0") as rt:
        port = rt.live_port
        assert port
        client = threading.Thread(target=viewer, args=(port,))
        client.start()
        # The loop holds the hand still at 1 kHz (paced) until the viewer has its messages.
        rt.set_positions(bent_panda(robot))
        hold = robot.forward_kinematics(bent_panda(robot), "panda_hand_tcp")
        assert ready.wait(20)
        while client.is_alive():
            rt.track([hold], duration=0.1)
        client.join()
    assert not errors, errors
    links = sorted(robot.link_names)
    links.remove(robot.root_link)
    times = [t for t, _ in got]
    assert all(sorted(frames) == links for _, frames in got)
    assert all(b - a == 1_000_000 for a, b in zip(times, times[1:])), "one message per tick, 1 ms apart"
