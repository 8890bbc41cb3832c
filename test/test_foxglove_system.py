"""``fly --foxglove``: a real WebSocket client speaking the Foxglove protocol watches a running flight.

The client is written here from the protocol (serverInfo / advertise JSON, ``subscribe``, binary
messageData frames), on the ``websocket-client`` package, so the test does not trust the server
library to check itself. What it receives is decoded with rclpy and compared with what the flight
recorded: the run folder's states and the bag's own bytes.
"""

from __future__ import annotations

import csv
import json
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from formation_core import scenario as S

#: the subprotocol foxglove-sdk 0.30.3 accepts (ws-protocol's spec names it foxglove.websocket.v1;
#: the SDK's server answers HTTP 400 to that name and speaks the same messages as foxglove.sdk.v1)
SUBPROTOCOL = "foxglove.sdk.v1"
OP_MESSAGE_DATA, OP_TIME = 0x01, 0x02
WATCH = ("/formation/markers", "/uav1/odom", "/uav1/fdi/failure")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class FoxgloveClient(threading.Thread):
    """Connects (retrying while ``alive()``), subscribes to ``topics`` as they are advertised, and keeps
    every messageData frame as (topic, log time ns, payload) until the server closes the connection."""

    def __init__(self, port: int, topics, alive):
        super().__init__(daemon=True)
        self.port, self.topics, self.alive = port, set(topics), alive
        self.server_info: dict = {}
        self.channels: dict[int, dict] = {}   # channel id -> its advertisement
        self.by_sub: dict[int, str] = {}      # subscription id -> topic
        self.frames: list[tuple[str, int, bytes]] = []
        self.times: list[int] = []
        self.error: Exception | None = None
        self.resubscribed = 0  # subscriptions made again after an "Unknown channel ID" status

    def run(self) -> None:
        import websocket

        try:
            deadline = time.monotonic() + 120
            while True:
                try:
                    ws = websocket.create_connection(f"ws://127.0.0.1:{self.port}", subprotocols=[SUBPROTOCOL],
                                                     timeout=30)
                    break
                except (ConnectionRefusedError, websocket.WebSocketException):
                    if not self.alive() or time.monotonic() > deadline:
                        raise
                    time.sleep(0.1)
            assert ws.getsubprotocol() == SUBPROTOCOL
            while True:
                try:
                    opcode, data = ws.recv_data()
                except (websocket.WebSocketConnectionClosedException, ConnectionError):
                    return  # the bridge stopped with the flight
                if opcode == websocket.ABNF.OPCODE_TEXT:
                    self._on_json(ws, json.loads(data))
                elif opcode == websocket.ABNF.OPCODE_BINARY and data[0] == OP_MESSAGE_DATA:
                    sub, log_time = struct.unpack_from("<IQ", data, 1)
                    self.frames.append((self.by_sub[sub], log_time, bytes(data[13:])))
                elif opcode == websocket.ABNF.OPCODE_BINARY and data[0] == OP_TIME:
                    self.times.append(struct.unpack_from("<Q", data, 1)[0])
                elif opcode == websocket.ABNF.OPCODE_CLOSE:
                    return
        except Exception as exc:  # reported by the test
            self.error = exc

    def _on_json(self, ws, msg: dict) -> None:
        if msg["op"] == "serverInfo":
            self.server_info = msg
        elif msg["op"] == "advertise":
            for ch in msg["channels"]:
                self.channels[ch["id"]] = ch
                if ch["topic"] in self.topics:
                    self._subscribe(ws, ch["id"])
        elif msg["op"] == "status" and msg.get("level") == 2 and "Unknown channel ID" in msg.get("message", ""):
            # foxglove-sdk can advertise a new channel to a client a moment before it accepts subscriptions to
            # it (seen once in CI, a subscription made the instant of the advertisement): subscribe again
            channel = int(msg["message"].rsplit(":", 1)[1])
            if channel in self.channels and self.resubscribed < 20:
                self.resubscribed += 1
                time.sleep(0.05)
                self._subscribe(ws, channel)

    def _subscribe(self, ws, channel: int) -> None:
        """One channel a message: the server reports an unknown one by its id."""
        sub = len(self.by_sub) + 1
        self.by_sub[sub] = self.channels[channel]["topic"]
        ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": sub, "channelId": channel}]}))

    def received(self, topic: str) -> list[tuple[int, bytes]]:
        return [(t, p) for top, t, p in self.frames if top == topic]

    def channel(self, topic: str) -> dict:
        return next(c for c in self.channels.values() if c["topic"] == topic)


def stamp_s(msg) -> float:
    return round(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9, 6)


def bag_raw(bag_dir: Path, topic: str):
    """(schema data, [raw CDR bytes]) of ``topic`` in the bag, read by the independent ``mcap`` reader."""
    from mcap.reader import make_reader

    with open(next(bag_dir.glob("*.mcap")), "rb") as fh:
        items = list(make_reader(fh).iter_messages(topics=[topic]))
    return items[0][0].data.decode(), [m.data for _s, _c, m in items]


@pytest.mark.system
@pytest.mark.slow
@pytest.mark.timeout(300)
def test_a_foxglove_client_watches_the_flight_and_the_flight_computes_the_same(tmp_path):
    from nav_msgs.msg import Odometry
    from rclpy.serialization import deserialize_message
    from test_fly_system import assert_same_as_the_in_process_run, start_fly
    from visualization_msgs.msg import MarkerArray

    from formation_msgs.msg import FailureReport
    from formation_ros.markers import COLOURS

    port = free_port()
    started = time.monotonic()
    fly, run_dir = start_fly(tmp_path, "--foxglove", str(port), "--fail", "2@1", "--duration", "8")
    client = FoxgloveClient(port, WATCH, lambda: fly.running)
    client.start()
    assert fly.wait(timeout_s=240) == 0, fly.log_tail(40)
    client.join(timeout=30)
    assert client.error is None, repr(client.error)
    flight_s = time.monotonic() - started

    logs = sorted(p.name for p in (run_dir / "logs").glob("*.log"))
    assert len(logs) == 15 and "foxglove_bridge.log" in logs  # the 14 of a flight, and the bridge
    for log in (run_dir / "logs").glob("*.log"):
        assert "Traceback" not in log.read_text(errors="replace"), log.name
    bridge_log = (run_dir / "logs" / "foxglove_bridge.log").read_text()
    for topic in WATCH:  # subscribed because the client watches them; the rest only advertised
        assert f"a client watches {topic}: subscribed" in bridge_log, bridge_log[-3000:]
    assert "a client watches /uav4/odom" not in bridge_log and "advertised /uav4/odom" in bridge_log

    # serverInfo, then channels carrying the ROS 2 encoding itself: CDR with the bag's ros2msg schema
    assert "time" in client.server_info["capabilities"]
    advertised = {c["topic"] for c in client.channels.values()}
    assert {"/formation/markers", "/formation/states", "/diagnostics", "/clock"} <= advertised
    assert {f"/uav{u}/{t}" for u in range(1, 7) for t in ("odom", "fdi/index", "fdi/failure")} <= advertised
    bag = run_dir / "bag"
    for topic, msgtype in (("/formation/markers", "visualization_msgs/msg/MarkerArray"),
                           ("/uav1/odom", "nav_msgs/msg/Odometry")):
        ch = client.channel(topic)
        assert (ch["encoding"], ch["schemaEncoding"], ch["schemaName"]) == ("cdr", "ros2msg", msgtype)
        assert ch["schema"] == bag_raw(bag, topic)[0]  # the same definition: one layout for live and bag

    states = {(round(float(r["t"]), 6), int(r["uav"])): (float(r["x"]), float(r["y"]))
              for r in csv.DictReader(open(run_dir / "states.csv"))}
    summary = json.loads((run_dir / "summary.json").read_text())
    isolated_at = summary["detections"][0]["time_s"]

    # the markers: every UAV's sphere where the flight had it at that stamp, coloured by what it was
    markers = client.received("/formation/markers")
    assert len(markers) >= 10, len(markers)  # 5 Hz of sim time over 8 s: 41 published
    colour = {k: tuple(round(c, 3) for c in v) for k, v in COLOURS.items()}
    for log_time, payload in markers:
        msg = deserialize_message(payload, MarkerArray)
        t = stamp_s(msg.markers[0])
        assert abs(log_time * 1e-9 - t) < 1.0  # the log time is the flight's sim time, not the wall clock
        (spheres,) = [m for m in msg.markers if m.ns == "uav"]  # one SPHERE_LIST: a point a UAV, in id order
        assert spheres.header.frame_id == "world" and len(spheres.points) == len(spheres.colors) == 6
        for u, p, c in zip([1, 2, 3, 4, 5, 6], spheres.points, spheres.colors):
            x, y = states[(t, u)]
            assert abs(p.x - x) < 1e-9 and abs(p.y - y) < 1e-9, (t, u)
            # grey once sim_world has the monitors' new adjacency: a step or two after the decision
            want = {"healthy"} if u != 2 or t < 1.0 else {"failed"} if t <= isolated_at else \
                {"isolated"} if t > isolated_at + 0.5 else {"failed", "isolated"}
            got = tuple(round(v, 3) for v in (c.r, c.g, c.b, c.a))
            assert got in {colour[w] for w in want}, (t, u, got)
    # the re-forming is on the picture too
    assert any(stamp_s(deserialize_message(p, MarkerArray).markers[0]) >= isolated_at for _t, p in markers)

    # the odometry: the very bytes the recorder wrote for the same sample, and the flight's state
    recorded = set(bag_raw(bag, "/uav1/odom")[1])
    odom = client.received("/uav1/odom")
    assert len(odom) >= 50, len(odom)  # 20 Hz over 8 s: 161 published
    for _log_time, payload in odom:
        assert payload in recorded
        msg = deserialize_message(payload, Odometry)
        x, y = states[(stamp_s(msg), 1)]
        assert (msg.pose.pose.position.x, msg.pose.pose.position.y) == pytest.approx((x, y), abs=1e-12)

    # the failure report of monitor 1, which receives from UAV 2 (only a UAV's judges decide about it): UAV 2
    # isolated when the flight's summary says
    reports = [deserialize_message(p, FailureReport) for _t, p in client.received("/uav1/fdi/failure")]
    assert [r.failed_id for r in reports] == [2], reports
    assert reports[0].isolation_time.sec + reports[0].isolation_time.nanosec * 1e-9 == pytest.approx(isolated_at)
    assert client.times and max(client.times) * 1e-9 == pytest.approx(8.0, abs=0.5)  # the server's time: sim time

    # the bridge stopped cleanly with the flight, and the flight computed what sim computes
    assert summary["shutdown"]["foxglove_bridge"]["exit_code"] == 0
    assert summary["resources"]["processes"] == 13 + 2
    sc = S.load("paper").with_overrides(failures=[S.Failure(2, 1.0, "stop")], duration_s=8.0)
    assert_same_as_the_in_process_run(run_dir, sc, tmp_path / "batch")
    print(f"flight with a Foxglove client: {flight_s:.1f} s")


def run_fly(tmp_path: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "formation_tools.cli", "fly", *args, "--duration", "2",
                           "--no-figures", "--out", str(tmp_path / "run")], capture_output=True, text=True, timeout=120)


@pytest.mark.system
def test_fly_foxglove_on_a_taken_port_fails_before_anything_starts(tmp_path):
    with socket.socket() as holder:  # another program listening on the port
        holder.bind(("127.0.0.1", 0))
        holder.listen()
        port = holder.getsockname()[1]
        done = run_fly(tmp_path, "--foxglove", str(port))
    assert done.returncode == 2, done.stderr
    assert f"error: --foxglove: port {port} on 127.0.0.1 is in use" in done.stderr
    assert "nothing was started" in done.stderr
    assert not (tmp_path / "run").exists()  # no run folder, no process, no domain claimed


@pytest.mark.system
@pytest.mark.parametrize("value", ["0", "65536", "http"])
def test_fly_foxglove_with_a_bad_port_number_names_it(tmp_path, value):
    done = run_fly(tmp_path, "--foxglove", value)
    assert done.returncode == 2
    assert f"argument --foxglove: got '{value}'; allowed: a TCP port number from 1 to 65535" in done.stderr
    assert not (tmp_path / "run").exists()
