"""ur_rtde (the Python package ur-rtde) against mock-ur3.

ur_rtde uses UR's fixed ports (30004 …), so each test run starts its own mock on the default
ports of a random loopback address 127.x.y.z. The mock binary is $HP_MOCK_UR3, or
target/debug/mock-ur3 under the repository root.
"""

import json
import math
import os
import random
import socket
import subprocess
import threading
import time
from pathlib import Path

import pytest
import rtde_receive

REPO = Path(__file__).resolve().parents[3]
MOCK = os.environ.get("HP_MOCK_UR3", str(REPO / "target" / "debug" / "mock-ur3"))
DEADLINE_S = 15.0
RESOLUTION_DEG = 0.01


def _read_ready_line(proc, timeout_s):
    """The mock's one JSON ready line, or an error with its stderr."""
    result = {}

    def read():
        result["line"] = proc.stdout.readline()

    t = threading.Thread(target=read, daemon=True)
    t.start()
    t.join(timeout_s)
    line = result.get("line", "")
    if not line:
        proc.kill()
        raise RuntimeError("mock-ur3 did not print its ready line: " + proc.stderr.read())
    return json.loads(line)


@pytest.fixture(scope="module")
def mock():
    if not Path(MOCK).exists():
        pytest.fail(f"mock-ur3 binary not found at {MOCK} (build it or set HP_MOCK_UR3)")
    for _ in range(5):
        host = "127.%d.%d.%d" % (random.randint(1, 254), random.randint(0, 254), random.randint(2, 254))
        proc = subprocess.Popen(
            [MOCK, "--model", "ur3e", "--listen", host, "--ports", "default", "--seed", "7"],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            ports = _read_ready_line(proc, DEADLINE_S)
            break
        except RuntimeError:
            continue  # the address was taken: try another
    else:
        pytest.fail("could not start mock-ur3 on a free loopback address")
    assert ports["rtde"] == 30004
    yield host, ports
    proc.terminate()
    try:
        assert proc.wait(timeout=10) == 0, "mock-ur3 did not stop cleanly on SIGTERM"
    finally:
        if proc.poll() is None:
            proc.kill()


def control(host, port, request):
    with socket.create_connection((host, port), timeout=DEADLINE_S) as s:
        s.sendall((json.dumps(request) + "\n").encode())
        buf = b""
        while not buf.endswith(b"\n"):
            chunk = s.recv(65536)
            if not chunk:
                break
            buf += chunk
    reply = json.loads(buf)
    assert reply["ok"], reply
    return reply


def wait_for(what, predicate, timeout_s=DEADLINE_S, interval_s=0.02):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        value = predicate()
        if value:
            return value
        time.sleep(interval_s)
    raise AssertionError(f"timed out waiting for {what}")


def test_receive_interface_streams_at_500_hz(mock):
    host, _ = mock
    r = rtde_receive.RTDEReceiveInterface(host, 500.0)
    try:
        assert r.isConnected()
        t0 = r.getTimestamp()
        assert t0 > 40.0
        wait_for("one second of controller time", lambda: r.getTimestamp() - t0 >= 1.0)
        assert r.getRobotMode() == 7
        assert r.getSafetyMode() == 1
        assert len(r.getActualQ()) == 6
    finally:
        r.disconnect()


def test_actual_q_equals_the_truth_after_a_movej(mock):
    host, ports = mock
    r = rtde_receive.RTDEReceiveInterface(host, 500.0)
    try:
        goal_deg = [-40.123, -128.4567, -50.0049, -92.3, 88.76, 140.0]
        q = ", ".join(repr(math.radians(v)) for v in goal_deg)
        program = f"def pytest_move():\n  movej([{q}], a=3.0, v=1.5)\nend\n"
        # The movej goes in as URScript text on the primary interface, as hpreach sends it.
        with socket.create_connection((host, ports["primary"]), timeout=DEADLINE_S) as s:
            s.sendall(program.encode())
            expected_deg = [round(v / RESOLUTION_DEG) * RESOLUTION_DEG for v in goal_deg]

            def arrived():
                t = control(host, ports["control"], {"cmd": "truth"})
                done = all(abs(a - b) < 1e-9 for a, b in zip(t["q_deg"], expected_deg))
                return t if done and t["program_state"] == "STOPPED" else None

            truth = wait_for("the move to end on the grid", arrived)
        truth_q = [math.radians(v) for v in truth["q_deg"]]
        actual = wait_for(
            "ur_rtde to see the final position",
            lambda: (lambda a: a if all(abs(x - y) < 1e-12 for x, y in zip(a, truth_q)) else None)(r.getActualQ()),
        )
        assert max(abs(x - y) for x, y in zip(actual, truth_q)) < 1e-12
        assert max(abs(x - y) for x, y in zip(r.getTargetQ(), truth_q)) < 1e-12
        assert all(abs(v) < 1e-12 for v in r.getActualQd())
    finally:
        r.disconnect()
