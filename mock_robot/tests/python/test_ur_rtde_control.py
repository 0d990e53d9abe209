"""ur_rtde's RTDEControlInterface, unmodified, against mock-ur3.

RTDEControlInterface uploads ur_rtde's own control script (a URScript program with threads,
functions and register handshakes) through the realtime interface (30003) and drives it
through RTDE registers; the mock's interpreter runs that script as a controller does. The
mock is started by the fixture of test_ur_rtde.py: UR's default ports on a loopback address
of its own.
"""

import math
import time

import dashboard_client
import rtde_control
import rtde_receive

from test_ur_rtde import RESOLUTION_DEG, control, mock, wait_for  # noqa: F401  (fixture)

# ur3e datasheet repeatability (mm), and what the 0.01° joint grid moves the tip at most
# (half a step on each of six joints on a lever below 0.6 m).
REPEATABILITY_MM = 0.03
GRID_TIP_MM = 6 * math.radians(RESOLUTION_DEG / 2) * 600.0


def on_grid(q_deg):
    return all(abs(v / RESOLUTION_DEG - round(v / RESOLUTION_DEG)) < 1e-6 for v in q_deg)


def truth(host, ports):
    return control(host, ports["control"], {"cmd": "truth"})


def at_rest(host, ports):
    t = truth(host, ports)
    return t if t["program_state"] == "PLAYING" else None


def rot(axis, angle):
    c, s = math.cos(angle), math.sin(angle)
    if axis == "x":
        return [[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1]]
    return [[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]


def trans(x, y, z):
    return [[1, 0, 0, x], [0, 1, 0, y], [0, 0, 1, z], [0, 0, 0, 1]]


def mul(a, b):
    return [[sum(a[i][k] * b[k][j] for k in range(4)) for j in range(4)] for i in range(4)]


def tcp_position(dh, q, tcp_z):
    """UR forward kinematics from the mock's reported (true) DH table, independent of the
    mock's own code: Tz(d) Rz(q + theta) Tx(a) Rx(alpha) per joint, then the TCP offset."""
    theta, a, d, alpha = dh[0:6], dh[6:12], dh[12:18], dh[18:24]
    t = trans(0, 0, 0)
    for i in range(6):
        t = mul(t, mul(mul(trans(0, 0, d[i]), rot("z", q[i] + theta[i])), mul(trans(a[i], 0, 0), rot("x", alpha[i]))))
    t = mul(t, trans(0, 0, tcp_z))
    return [t[0][3], t[1][3], t[2][3]]


def dist(a, b):
    return math.sqrt(sum((x - y) ** 2 for x, y in zip(a, b)))


def test_control_interface_drives_the_mock(mock):
    host, ports = mock
    c = rtde_control.RTDEControlInterface(host)
    r = rtde_receive.RTDEReceiveInterface(host)
    try:
        assert c.isConnected()
        assert c.isProgramRunning(), "ur_rtde's control script does not run on the mock"

        # moveJ: the truth ends on the target, snapped to the joint grid.
        goal_deg = [-40.123, -100.4567, -80.0049, -92.3, 88.76, 140.0]
        assert c.moveJ([math.radians(v) for v in goal_deg], 1.05, 1.4)
        expected = [round(v / RESOLUTION_DEG) * RESOLUTION_DEG for v in goal_deg]
        t = truth(host, ports)
        assert max(abs(a - b) for a, b in zip(t["q_deg"], expected)) < 1e-9, t["q_deg"]

        # moveL with the needle as TCP: the true needle tip ends at the pose.
        needle_m = control(host, ports["control"], {"cmd": "world"})["world"]["tool"]["needle_length_mm"] * 1e-3
        assert c.setTcp([0, 0, needle_m, 0, 0, 0])
        start = r.getActualTCPPose()
        goal = list(start)
        goal[0] += 0.03
        goal[2] += 0.04
        assert c.moveL(goal, 0.25, 1.2)
        t = truth(host, ports)
        assert on_grid(t["q_deg"]), t["q_deg"]
        tip_error_mm = dist([v * 1e-3 for v in t["tip_mm"]], goal[:3]) * 1e3
        assert tip_error_mm < REPEATABILITY_MM + GRID_TIP_MM, tip_error_mm

        # A moveL path with a blend radius (ur_rtde re-sends its script with the moves in it):
        # the tool rounds the waypoint and ends on the last pose.
        a = list(goal)
        a[1] -= 0.03
        b = list(a)
        b[2] -= 0.03
        assert c.moveL([a + [0.25, 1.2, 0.01], b + [0.25, 1.2, 0.0]])
        t = truth(host, ports)
        assert on_grid(t["q_deg"]), t["q_deg"]
        tip_error_mm = dist([v * 1e-3 for v in t["tip_mm"]], b[:3]) * 1e3
        assert tip_error_mm < REPEATABILITY_MM + GRID_TIP_MM, tip_error_mm
        assert c.isProgramRunning()

        # getInverseKinematics: a solution of the true kinematics, next to the current joints.
        dh = control(host, ports["control"], {"cmd": "dh"})["true"]
        q_now = r.getActualQ()
        target = list(r.getActualTCPPose())
        target[1] -= 0.02
        q_ik = c.getInverseKinematics(target)
        assert len(q_ik) == 6
        assert dist(tcp_position(dh, q_ik, needle_m), target[:3]) < 1e-6
        assert max(abs(a - b) for a, b in zip(q_ik, q_now)) < 0.2, "not the solution nearest the arm"

        # servoJ at the controller rate for 2 s, paced by initPeriod / waitPeriod.
        q0 = r.getActualQ()
        last = list(q0)
        for i in range(1000):
            t_start = c.initPeriod()
            last = list(q0)
            last[0] = q0[0] + 0.1 * math.sin(2 * math.pi * 0.5 * i * 0.002)
            last[5] = q0[5] - 0.05 * (i * 0.002)
            assert c.servoJ(last, 0.5, 0.5, 0.002, 0.1, 300)
            c.waitPeriod(t_start)
        moved = r.getActualQ()
        assert abs(moved[5] - q0[5]) > 0.05, "servoJ did not move the arm"
        c.servoStop(4.0)
        wait_for("the arm to rest after servoStop", lambda: max(abs(v) for v in r.getActualQd()) == 0.0)
        t = truth(host, ports)
        assert on_grid(t["q_deg"]), t["q_deg"]
        assert max(abs(math.radians(a) - b) for a, b in zip(t["q_deg"], last)) < 0.05

        # speedJ then speedStop: the base turns at the commanded speed, then stops on the grid.
        before = r.getActualQ()
        assert c.speedJ([0.2, 0, 0, 0, 0, 0], 1.0)
        wait_for("speedJ to reach its speed", lambda: abs(r.getActualQd()[0] - 0.2) < 1e-9)
        c.speedStop(2.0)
        wait_for("the arm to rest after speedStop", lambda: max(abs(v) for v in r.getActualQd()) == 0.0)
        after = r.getActualQ()
        assert after[0] - before[0] > 0.02
        assert max(abs(a - b) for a, b in zip(after[1:], before[1:])) < 1e-9
        assert on_grid(truth(host, ports)["q_deg"])

        # stopJ: an asynchronous moveJ stopped on the way ends short of its goal, on the grid.
        far = list(r.getActualQ())
        far[0] -= 1.0
        assert c.moveJ(far, 0.5, 1.0, True)
        wait_for("the async move to start", lambda: abs(r.getActualQd()[0]) > 0.1)
        c.stopJ(2.0)
        wait_for("the arm to rest after stopJ", lambda: max(abs(v) for v in r.getActualQd()) == 0.0)
        stopped = r.getActualQ()
        assert stopped[0] > far[0] + 0.1, "stopJ did not stop the move"
        assert on_grid(truth(host, ports)["q_deg"])
        assert c.isProgramRunning()
    finally:
        c.disconnect()
        r.disconnect()


def test_protective_stop_kills_the_script_and_reupload_brings_it_back(mock):
    host, ports = mock
    c = rtde_control.RTDEControlInterface(host)
    r = rtde_receive.RTDEReceiveInterface(host)
    try:
        assert c.isProgramRunning()
        control(host, ports["control"], {"cmd": "protective_stop"})
        wait_for("the protective stop", lambda: r.isProtectiveStopped())
        # As on a controller: the program dies with the stop.
        wait_for("the script to stop", lambda: not c.isProgramRunning())
        assert truth(host, ports)["program_state"] == "STOPPED"
        q = r.getActualQ()
        target = list(q)
        target[0] += 0.1
        assert not c.moveJ(target), "a move was accepted during a protective stop"
        assert max(abs(a - b) for a, b in zip(r.getActualQ(), q)) < 1e-12

        # The documented way back: unlock on ur_rtde's dashboard client, then upload the
        # script again.
        db = dashboard_client.DashboardClient(host)
        db.connect()
        db.unlockProtectiveStop()
        db.disconnect()
        wait_for("the unlock", lambda: not r.isProtectiveStopped())
        assert c.reuploadScript()
        wait_for("the script to run again", lambda: c.isProgramRunning())
        assert c.moveJ(target)
        t = truth(host, ports)
        assert abs(math.radians(t["q_deg"][0]) - target[0]) < math.radians(RESOLUTION_DEG)
    finally:
        c.disconnect()
        r.disconnect()


def test_the_watchdog_stops_the_script_when_kicks_stop(mock):
    host, ports = mock
    c = rtde_control.RTDEControlInterface(host)
    try:
        assert c.setWatchdog(10.0)
        for _ in range(25):
            c.kickWatchdog()
            time.sleep(0.02)
        assert c.isProgramRunning(), "the script stopped although the watchdog was kicked"
        # No kick for longer than 1 / 10 Hz: the controller stops the program.
        wait_for("the watchdog to stop the script", lambda: not c.isProgramRunning())
        assert truth(host, ports)["program_state"] == "STOPPED"
        assert c.reuploadScript()
        wait_for("the script to run again", lambda: c.isProgramRunning())
    finally:
        c.disconnect()


def test_the_upper_register_range_drives_the_same_script(mock):
    host, ports = mock
    flags = rtde_control.RTDEControlInterface.FLAG_UPPER_RANGE_REGISTERS | rtde_control.RTDEControlInterface.FLAG_UPLOAD_SCRIPT
    c = rtde_control.RTDEControlInterface(host, 500.0, flags)
    try:
        assert c.isProgramRunning()
        q = [math.radians(v) for v in truth(host, ports)["q_deg"]]
        q[0] += 0.1
        assert c.moveJ(q)
        t = truth(host, ports)
        assert abs(math.radians(t["q_deg"][0]) - q[0]) < math.radians(RESOLUTION_DEG)
    finally:
        c.stopScript()
        c.disconnect()
