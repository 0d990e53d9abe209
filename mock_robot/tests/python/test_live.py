"""hpd's live view watched with an independent WebSocket client during a reach on the mock.

The bench starts its own isolated cell (`hpreach-sim bench reach --spawn`: mock-ur3 on auto
ports, hp-learner and hpd on their own iceoryx2 prefix and temp dirs, hpd in stereo mode
calibrated on mock renders) with hpd's live view on an ephemeral loopback port
(`--live-viewers 2`: it prints the address and waits for two viewers before the reach).
Two viewers connect: one speaks Foxglove's WebSocket protocol through the `websockets`
package (advertise, subscribe, message data, all by hand) and reads everything; the other
does the handshake and the subscription on a bare socket and then never reads a byte. The
reach must end as a reach does, with hpd's recorder counters showing nothing dropped.
Binaries are those under $HP_BIN_DIR, or target/debug under the repository root.
"""

import base64
import json
import os
import socket
import struct
import subprocess
import threading
from pathlib import Path

import pytest
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

REPO = Path(__file__).resolve().parents[3]
BIN = Path(os.environ.get("HP_BIN_DIR", str(REPO / "target" / "debug")))
TIMEOUT_S = 900
# The subprotocol of the Foxglove SDK's server (the Foxglove app offers it).
SUBPROTOCOL = "foxglove.sdk.v1"
TOPICS = ["/joint_states", "/camera/left/image"]


def _bin(name):
    p = BIN / name
    if not p.exists():
        pytest.fail(f"{name} not found at {p} (build the workspace's binaries or set HP_BIN_DIR)")
    return str(p)


def _protobuf_fields(data):
    """The top-level fields of a protobuf message: {number: [value, ...]}."""
    fields, i = {}, 0

    def varint():
        nonlocal i
        v, shift = 0, 0
        while True:
            b = data[i]
            i += 1
            v |= (b & 0x7F) << shift
            shift += 7
            if b < 0x80:
                return v

    while i < len(data):
        key = varint()
        number, wire = key >> 3, key & 7
        if wire == 0:
            value = varint()
        elif wire == 1:
            value = struct.unpack_from("<Q", data, i)[0]
            i += 8
        elif wire == 2:
            n = varint()
            value = data[i:i + n]
            i += n
        elif wire == 5:
            value = struct.unpack_from("<I", data, i)[0]
            i += 4
        else:
            raise ValueError(f"wire type {wire}")
        fields.setdefault(number, []).append(value)
    return fields


class Reader(threading.Thread):
    """A viewer that subscribes to TOPICS and keeps what it receives until stopped."""

    def __init__(self, url):
        super().__init__(daemon=True)
        self.ws = connect(url, subprotocols=[SUBPROTOCOL], max_size=None, open_timeout=30)
        self.stop = threading.Event()
        self.by_topic = {t: [] for t in TOPICS}
        self.advertised = {}
        self.error = None

    def run(self):
        try:
            subscribed = {}
            while not self.stop.is_set():
                try:
                    m = self.ws.recv(timeout=0.5)
                except TimeoutError:
                    continue
                except ConnectionClosed:
                    # The bench stops hpd when its reaches are done.
                    return
                if isinstance(m, str):
                    msg = json.loads(m)
                    if msg.get("op") == "advertise":
                        for c in msg["channels"]:
                            self.advertised[c["topic"]] = c
                        subs = []
                        for n, t in enumerate(TOPICS, start=1):
                            if t in self.advertised and n not in subscribed:
                                subscribed[n] = t
                                subs.append({"id": n, "channelId": self.advertised[t]["id"]})
                        if subs:
                            self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                    continue
                # Message data: op 1, subscription id (u32 LE), log time (u64 LE), payload.
                op, sub, log_time = struct.unpack_from("<BIQ", m, 0)
                if op == 1 and sub in subscribed:
                    self.by_topic[subscribed[sub]].append((log_time, m[13:]))
        except Exception as e:  # noqa: BLE001 - reported by the tests
            self.error = e
        finally:
            self.ws.close()


def _stuck_viewer(host, port):
    """Connects, subscribes to every channel advertised, and never reads again."""
    s = socket.create_connection((host, port), timeout=30)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    key = base64.b64encode(os.urandom(16)).decode()
    s.sendall((f"GET / HTTP/1.1\r\nHost: {host}:{port}\r\nUpgrade: websocket\r\n"
               f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
               f"Sec-WebSocket-Version: 13\r\nSec-WebSocket-Protocol: {SUBPROTOCOL}\r\n\r\n").encode())
    buf = b""
    while b"\r\n\r\n" not in buf:
        buf += s.recv(1)
    assert buf.startswith(b"HTTP/1.1 101"), buf

    def exactly(n):
        out = b""
        while len(out) < n:
            chunk = s.recv(n - len(out))
            assert chunk, "the server closed the connection"
            out += chunk
        return out

    while True:
        b0, b1 = exactly(2)
        n = b1 & 0x7F
        if n == 126:
            n = struct.unpack(">H", exactly(2))[0]
        elif n == 127:
            n = struct.unpack(">Q", exactly(8))[0]
        payload = exactly(n)
        if b0 & 0x0F == 1 and json.loads(payload).get("op") == "advertise":
            channels = json.loads(payload)["channels"]
            break
    sub = json.dumps({"op": "subscribe", "subscriptions": [
        {"id": i, "channelId": c["id"]} for i, c in enumerate(channels, start=1)]}).encode()
    mask = os.urandom(4)
    header = bytes([0x81, 0xFE]) + struct.pack(">H", len(sub)) if len(sub) > 125 \
        else bytes([0x81, 0x80 | len(sub)])
    s.sendall(header + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(sub)))
    return s


@pytest.fixture(scope="module")
def watched(tmp_path_factory):
    """One reach on the mock watched live: (bench result, reader, bytes the stuck viewer
    had waiting unread at the end)."""
    root = tmp_path_factory.mktemp("live")
    model = root / "model.safetensors"
    subprocess.run(
        [_bin("hp-learner"), "pretrain", "--samples", "4000", "--iterations", "3",
         "--epochs", "2", "--heldout", "0", "--seed", "3", "--out", str(model)],
        check=True, capture_output=True, timeout=TIMEOUT_S,
    )
    bench = subprocess.Popen(
        [_bin("hpreach-sim"), "bench", "reach", "--spawn", "--model", str(model),
         "--targets", "1", "--seed", "2", "--live-viewers", "2", "--json"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    stderr = []
    try:
        url = None
        for line in bench.stderr:
            stderr.append(line)
            if line.startswith("live: ws://"):
                url = line.split(" ", 1)[1].strip()
                break
        assert url, "".join(stderr)
        host, port = url.removeprefix("ws://").rsplit(":", 1)
        assert host == "127.0.0.1", url
        stuck = _stuck_viewer(host, int(port))
        reader = Reader(url)
        reader.start()
        rest = threading.Thread(target=lambda: stderr.extend(bench.stderr), daemon=True)
        rest.start()
        out = bench.stdout.read()
        assert bench.wait(timeout=TIMEOUT_S) == 0, "".join(stderr)
        reader.stop.set()
        reader.join(timeout=30)
        stuck.setblocking(False)
        waiting = 0
        try:
            while chunk := stuck.recv(1 << 20):
                waiting += len(chunk)
        except BlockingIOError:
            pass
        stuck.close()
    finally:
        if bench.poll() is None:
            bench.kill()
            bench.wait()
    return json.loads(out), reader, waiting


def test_a_viewer_receives_joint_states_and_a_left_frame_during_the_reach(watched):
    result, reader, _ = watched
    assert reader.error is None, reader.error
    assert result["targets"] == 1
    assert reader.advertised["/joint_states"]["encoding"] == "json"
    assert reader.advertised["/camera/left/image"]["schemaName"] == "foxglove.RawImage"
    states = [json.loads(d) for _, d in reader.by_topic["/joint_states"]]
    assert len(states) > 50, len(states)
    for s in states:
        assert len(s["q_rad"]) == 6 and len(s["qd_rad_s"]) == 6
    seqs = [s["seq"] for s in states]
    assert seqs == sorted(set(seqs)), "joint states repeated or out of order"
    images = reader.by_topic["/camera/left/image"]
    assert images, "no left frame"
    for _, data in images:
        f = _protobuf_fields(data)
        width, height = f[2][0], f[3][0]
        assert f[4][0] == b"mono8", f[4]
        assert width > 0 and height > 0 and len(f[6][0]) == width * height


def test_a_viewer_that_never_reads_delays_nothing(watched):
    result, _, waiting = watched
    # The stuck viewer was sent more than it read (it read nothing after subscribing).
    assert waiting > 0
    # The reach ended as a reach does (a result, its true error read from the mock), and
    # hpd's recorder never fell behind: its queue and the RTDE tap dropped nothing.
    assert result["targets"] == 1 and result["failed_reaches"] == 0, result
    rec = result["recorder"]
    assert (rec["dropped"], rec["rtde_dropped"]) == (0, 0), rec
    assert rec["live_clients"] >= 1, rec
