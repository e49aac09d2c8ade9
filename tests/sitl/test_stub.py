"""Tests that vehicle_stub.py (and swarm.py) behave like the PX4 vehicle they stand in for.

pymavlink plays the offboard program: it listens with udpin on 127.0.0.1 (port 0: the kernel
picks a free one), the stub sends to that port, and replies go to the stub's address. Run with
the venv of tests/sitl-venv.sh: `$(bash tests/sitl-venv.sh | tail -1) -m pytest tests/sitl`.
"""

import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

os.environ["MAVLINK20"] = "1"

from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mav  # noqa: E402

HERE = Path(__file__).resolve().parent
STUB = HERE / "vehicle_stub.py"
SWARM = HERE / "swarm.py"
SYSID = 1
TAKEOFF_Z = -2.0
POS_MASK = 0b110111111000  # x, y, z used; yaw and yaw rate ignored
XY_ACC_Z_POS_MASK = 0b110100111011  # afx, afy and z used
SETPOINT_PERIOD = 0.1  # 10 Hz


class Gcs:
    """The offboard side: one udpin connection, a setpoint streamed at 10 Hz while it waits,
    and the last HEARTBEAT, LOCAL_POSITION_NED and ODOMETRY, and every COMMAND_ACK, it got."""

    def __init__(self, conn, sysid=SYSID):
        self.conn = conn
        self.sysid = sysid
        self.setpoint = None  # kwargs of set_position_target_local_ned_send, or None
        self.next_setpoint = 0.0
        self.last = {}
        self.acks = []
        self.received = []

    def stream(self, mask, x=0.0, y=0.0, z=0.0, afx=0.0, afy=0.0, afz=0.0, frame=1, target=None):
        self.setpoint = dict(coordinate_frame=frame, type_mask=mask, x=x, y=y, z=z, afx=afx,
                             afy=afy, afz=afz, target_system=target or self.sysid)

    def send_setpoint(self, coordinate_frame, type_mask, x, y, z, afx, afy, afz, target_system):
        self.conn.mav.set_position_target_local_ned_send(
            0, target_system, 1, coordinate_frame, type_mask, x, y, z, 0.0, 0.0, 0.0,
            afx, afy, afz, 0.0, 0.0)

    def pump(self, seconds):
        """Streams the setpoint and takes in messages for this long."""
        end = time.monotonic() + seconds
        while (now := time.monotonic()) < end:
            self.tick(now)
            msg = self.conn.recv_match(blocking=True, timeout=min(0.02, end - now))
            if msg is not None and msg.get_type() != "BAD_DATA":
                self.take(msg)

    def tick(self, now):
        if self.setpoint is not None and now >= self.next_setpoint:
            self.send_setpoint(**self.setpoint)
            self.next_setpoint = now + SETPOINT_PERIOD

    def take(self, msg):
        self.received.append((time.monotonic(), msg))
        self.last[msg.get_type()] = msg
        if msg.get_type() == "COMMAND_ACK":
            self.acks.append(msg)

    def wait_for(self, predicate, timeout):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if predicate():
                return True
            self.pump(0.02)
        return predicate()

    def command(self, command, *params, timeout=2.0):
        """Sends a COMMAND_LONG and returns the result of its ACK (None: none came)."""
        params = list(params) + [0.0] * (7 - len(params))
        self.acks.clear()
        self.conn.mav.command_long_send(self.sysid, 1, command, 0, *params)
        got = self.wait_for(lambda: any(a.command == command for a in self.acks), timeout)
        return next(a.result for a in self.acks if a.command == command) if got else None

    def heartbeat(self, timeout=2.5):
        self.last.pop("HEARTBEAT", None)
        assert self.wait_for(lambda: "HEARTBEAT" in self.last, timeout), "no HEARTBEAT"
        return self.last["HEARTBEAT"]

    def mode(self):
        custom = self.heartbeat().custom_mode
        return (custom >> 16) & 0xFF, (custom >> 24) & 0xFF

    def position(self):
        self.last.pop("LOCAL_POSITION_NED", None)
        assert self.wait_for(lambda: "LOCAL_POSITION_NED" in self.last, 1.0)
        return self.last["LOCAL_POSITION_NED"]

    def enter_offboard(self):
        """The handshake rally follows: stream a setpoint over the start, OFFBOARD, arm."""
        here = self.position()
        self.stream(POS_MASK, here.x, here.y, TAKEOFF_Z)
        self.pump(1.3)
        assert self.command(mav.MAV_CMD_DO_SET_MODE, 1, 6, 0) == mav.MAV_RESULT_ACCEPTED
        assert self.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED

    def take_off(self):
        """enter_offboard, then the climb to TAKEOFF_Z."""
        self.enter_offboard()
        assert self.wait_for(lambda: abs(self.position().z - TAKEOFF_Z) < 0.05, 6.0)


def listen(port=0):
    return mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255,
                                      source_component=mav.MAV_COMP_ID_ONBOARD_COMPUTER,
                                      dialect="common")


def read_log(path):
    """The stub's log; strict JSON (no NaN literals), as a Rust reader would parse it."""
    return [json.loads(line, parse_constant=pytest.fail) for line in
            Path(path).read_text().splitlines()]


def events(path, name):
    return [e for e in read_log(path) if e["event"] == name]


def stop(proc):
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=5) == 0


@pytest.fixture
def vehicle(tmp_path):
    """Starts a stub with extra flags against a fresh udpin; yields (Gcs, log path, process)."""
    started = []

    def start(*flags, x=0.0, y=0.0):
        conn = listen()
        log = tmp_path / f"vehicle-{len(started)}.jsonl"
        cmd = [sys.executable, str(STUB), "--sysid", str(SYSID), "--port",
               str(conn.port.getsockname()[1]), "--x", str(x), "--y", str(y), "--log", str(log),
               *map(str, flags)]
        proc = subprocess.Popen(cmd)
        started.append((proc, conn))
        gcs = Gcs(conn)
        gcs.heartbeat(timeout=10.0)
        return gcs, log, proc

    yield start
    for proc, conn in started:
        if proc.poll() is None:
            stop(proc)
        conn.close()


def test_heartbeat_and_state_are_px4s(vehicle):
    gcs, _, _ = vehicle(x=3.0, y=-2.0)
    hb = gcs.heartbeat()
    assert hb.get_srcSystem() == SYSID and hb.get_srcComponent() == 1
    assert hb.type == mav.MAV_TYPE_QUADROTOR and hb.autopilot == mav.MAV_AUTOPILOT_PX4
    assert hb.base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.system_status == mav.MAV_STATE_STANDBY
    assert hb.custom_mode == 3 << 16  # POSCTL: main mode 3 in bits 16-23, sub mode 0
    assert gcs.wait_for(lambda: "ODOMETRY" in gcs.last, 1.0)
    odom, pos = gcs.last["ODOMETRY"], gcs.position()
    assert odom.frame_id == mav.MAV_FRAME_LOCAL_NED
    assert (pos.x, pos.y, pos.z) == (3.0, -2.0, 0.0) == (odom.x, odom.y, odom.z)


def test_offboard_needs_a_second_of_setpoints(vehicle):
    gcs, _, _ = vehicle()
    refused = gcs.command(mav.MAV_CMD_DO_SET_MODE, 1, 6, 0)
    assert refused in (mav.MAV_RESULT_TEMPORARILY_REJECTED, mav.MAV_RESULT_DENIED)
    gcs.stream(POS_MASK, 0.0, 0.0, TAKEOFF_Z)
    gcs.pump(0.5)
    assert gcs.command(mav.MAV_CMD_DO_SET_MODE, 1, 6, 0) != mav.MAV_RESULT_ACCEPTED
    gcs.pump(0.8)
    assert gcs.command(mav.MAV_CMD_DO_SET_MODE, 1, 6, 0) == mav.MAV_RESULT_ACCEPTED
    assert gcs.mode() == (6, 0)


def test_arm_is_acked_and_shown(vehicle):
    gcs, log, _ = vehicle()
    assert gcs.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED
    hb = gcs.heartbeat()
    assert hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.system_status == mav.MAV_STATE_ACTIVE
    acks = events(log, "ack")
    assert [(a["command"], a["result"]) for a in acks] == [(400, 0)]


def test_xy_acceleration_moves_half_a_t_squared(vehicle):
    gcs, _, _ = vehicle()
    gcs.take_off()
    start = gcs.position()
    ax, ay, hold = 1.0, -0.5, 1.5
    gcs.stream(XY_ACC_Z_POS_MASK, z=TAKEOFF_Z, afx=ax, afy=ay)
    sent = time.monotonic()
    gcs.pump(hold)
    end = gcs.position()
    elapsed = time.monotonic() - sent
    dx, dy = end.x - start.x, end.y - start.y
    assert dx > 0 and dy < 0, "moved against the commanded direction"
    assert dx == pytest.approx(0.5 * ax * elapsed**2, rel=0.25)
    assert dy == pytest.approx(0.5 * ay * elapsed**2, rel=0.25)
    assert dx == pytest.approx(end.vx**2 / (2 * ax), rel=0.1)  # from rest, whatever the start
    assert end.z == pytest.approx(TAKEOFF_Z, abs=0.05)


def test_malformed_setpoints_are_violations(vehicle):
    gcs, log, proc = vehicle()
    bad = [
        dict(frame=mav.MAV_FRAME_LOCAL_ENU),
        dict(x=math.nan),
        dict(mask=0b110111111100),  # x and y position only: z has no setpoint
        dict(target=7),
        dict(mask=XY_ACC_Z_POS_MASK, afx=12.0),  # past g tan 45 = 9.81
    ]
    for fields in bad:
        gcs.stream(**{"mask": POS_MASK, **fields})
        gcs.tick(math.inf)
    gcs.setpoint = None
    gcs.pump(0.3)
    stop(proc)
    problems = [e["problems"] for e in events(log, "violation")]
    assert len(problems) == len(bad)
    for want, got in zip(["coordinate_frame 4", "x is not finite", "not a supported combination",
                          "target_system 7", "acceleration norm 12.000"], problems):
        assert any(want in p for p in got), (want, got)
    summary = events(log, "summary")[-1]
    assert (summary["setpoints"], summary["violations"]) == (5, 5)


def test_setpoint_loss_drops_to_hold(vehicle):
    timeout = 0.5
    gcs, log, _ = vehicle("--offboard-loss-timeout", timeout)
    gcs.take_off()
    gcs.setpoint = None
    stopped = time.monotonic()
    assert gcs.wait_for(lambda: gcs.mode() == (4, 3), timeout + 2.0)
    assert time.monotonic() - stopped <= timeout + 1.5  # heartbeats come at 1 Hz
    change = events(log, "mode")[-1]
    assert (change["from"], change["to"], change["why"]) == ("OFFBOARD", "AUTO.LOITER",
                                                             "offboard_loss")
    last_setpoint = [e["t"] for e in events(log, "rx")
                     if e["msg"] == "SET_POSITION_TARGET_LOCAL_NED"][-1]
    assert change["t"] - last_setpoint == pytest.approx(timeout, abs=0.1)
    assert gcs.position().z == pytest.approx(TAKEOFF_Z, abs=0.1)  # holds where it was


def test_rejected_command_is_denied_and_unknown_unsupported(vehicle):
    gcs, _, _ = vehicle("--reject", 400)
    assert gcs.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_DENIED
    assert gcs.command(mav.MAV_CMD_DO_SET_SERVO, 1, 1500) == mav.MAV_RESULT_UNSUPPORTED
    assert not gcs.heartbeat().base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED


def test_stall_stops_everything(vehicle):
    gcs, log, _ = vehicle("--stall-after", 0.3)
    gcs.enter_offboard()
    gcs.pump(0.5)
    gcs.received.clear()
    assert gcs.command(mav.MAV_CMD_NAV_LAND, timeout=1.0) is None
    gcs.pump(1.5)
    assert gcs.received == []
    assert events(log, "fault")[0]["kind"] == "stall"


def test_pilot_takeover_leaves_offboard(vehicle):
    gcs, log, _ = vehicle("--leave-offboard-after", 0.5)
    gcs.enter_offboard()
    assert gcs.wait_for(lambda: gcs.mode() == (3, 0), 2.5)
    assert events(log, "mode")[-1]["why"] == "pilot_takeover"


def test_land_descends_and_disarms(vehicle):
    gcs, log, _ = vehicle()
    gcs.take_off()
    assert gcs.command(mav.MAV_CMD_NAV_LAND) == mav.MAV_RESULT_ACCEPTED
    gcs.setpoint = None
    gcs.pump(1.0)
    assert gcs.position().vz == pytest.approx(1.0, abs=0.2)
    assert gcs.wait_for(lambda: not gcs.heartbeat().base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED,
                        4.0)
    assert gcs.position().z == 0.0
    assert events(log, "disarmed")[-1]["why"] == "landed"


def consecutive_ports(count):
    """udpin connections on `count` consecutive free ports (swarm.py uses base + i)."""
    for base in range(21000, 60000, 97):
        try:
            probes = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(count)]
            for i, probe in enumerate(probes):
                probe.bind(("127.0.0.1", base + i))
        except OSError:
            continue
        finally:
            for probe in probes:
                probe.close()
        return base, [listen(base + i) for i in range(count)]
    raise RuntimeError("no free consecutive ports")


def test_swarm_starts_and_stops_every_vehicle(tmp_path):
    base, conns = consecutive_ports(3)
    proc = subprocess.Popen([sys.executable, str(SWARM), "--count", "3", "--base-port", str(base),
                             "--spacing", "4", "--log-dir", str(tmp_path),
                             "--fault", "2:reject=400"])
    try:
        gcss = [Gcs(conn, sysid=i + 1) for i, conn in enumerate(conns)]
        hbs = [g.heartbeat(timeout=10.0) for g in gcss]
        assert [hb.get_srcSystem() for hb in hbs] == [1, 2, 3]
        starts = {(g.position().x, g.position().y) for g in gcss}
        assert starts == {(0.0, 0.0), (0.0, 4.0), (4.0, 0.0)}
        results = [g.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) for g in gcss]
        assert results == [mav.MAV_RESULT_ACCEPTED, mav.MAV_RESULT_DENIED, mav.MAV_RESULT_ACCEPTED]
    finally:
        stop(proc)
        for conn in conns:
            conn.close()
    for sysid in (1, 2, 3):
        assert events(tmp_path / f"vehicle-{sysid}.jsonl", "summary"), sysid
