"""One PX4-like MAVLink 2 vehicle over UDP, the peer that rally's `sitl` tests fly against.

It plays what a PX4 SITL instance shows an offboard program: it sends from its own socket to
127.0.0.1:--port (PX4 instance i sends to 14540+i), as system --sysid, component 1; HEARTBEAT at
1 Hz with PX4's custom_mode encoding; LOCAL_POSITION_NED at --rate-hz and ODOMETRY at a fifth of
it; a COMMAND_ACK for every COMMAND_LONG; OFFBOARD only after a setpoint stream of at least 2 Hz
for a second, and out of OFFBOARD to Hold (AUTO.LOITER) when the stream stops for longer than
--offboard-loss-timeout (PX4's COM_OF_LOSS_T). Every SET_POSITION_TARGET_LOCAL_NED is checked
against the MAVLink spec and the type_mask combinations PX4 supports; one that fails is logged as
a violation and not obeyed. The motion is a point mass in NED. --log writes one JSON object per
line (flushed) for every message received, ACK sent, arming and mode change, violation and fault,
and a summary on exit (SIGTERM or SIGINT). Faults: --stall-after, --leave-offboard-after, --reject.
"""

import argparse
import json
import math
import os
import signal
import time

os.environ["MAVLINK20"] = "1"  # before pymavlink is imported: it picks the wire version then

from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mav  # noqa: E402

COMPONENT = 1
HEARTBEAT_PERIOD = 1.0
ODOMETRY_DIVIDER = 5
STREAM_MAX_GAP = 0.5  # PX4 wants > 2 Hz
STREAM_MIN_AGE = 1.0  # ... for more than a second before OFFBOARD
PREFLIGHT_DISARM = 10.0  # PX4's COM_DISARM_PRFLT: armed on the ground this long, it disarms
MAX_SPEED = 10.0  # m/s, per plane (horizontal, vertical)
LAND_SPEED = 1.0  # m/s down, as PX4's MPC_LAND_SPEED-like final descent
KP, KD, KV = 4.0, 4.0, 2.5  # position PD (critically damped), velocity P

# PX4's px4_custom_mode: main mode in bits 16-23, sub mode in bits 24-31 (px4_custom_mode.h).
MODES = {
    (3, 0): "POSCTL",
    (4, 3): "AUTO.LOITER",
    (4, 6): "AUTO.LAND",
    (6, 0): "OFFBOARD",
}
POSCTL, LOITER, LAND, OFFBOARD = (3, 0), (4, 3), (4, 6), (6, 0)

# type_mask bits 0-8 ignore x, y, z, vx, vy, vz, afx, afy, afz; 9 is FORCE_SET, 10 yaw, 11 yaw rate.
AXES = ("x", "y", "z", "vx", "vy", "vz", "afx", "afy", "afz")
POS, VEL, ACC = 0b000000111, 0b000111000, 0b111000000
XY_VEL, XY_ACC, Z_POS = 0b000011000, 0b011000000, 0b000000100
# The combinations of used fields PX4 documents for copters (docs flight_modes/offboard.md), plus
# xy-velocity or xy-acceleration with z position, which its position controller accepts per axis
# (every axis has a setpoint, x and y come in pairs) though the docs do not list them.
SUPPORTED = {
    POS: "position",
    VEL: "velocity",
    ACC: "acceleration",
    POS | VEL: "position+velocity",
    POS | VEL | ACC: "position+velocity+acceleration",
    XY_VEL | Z_POS: "xy-velocity+z-position",
    XY_ACC | Z_POS: "xy-acceleration+z-position",
}


def parse_args(argv=None):
    """The command line (see the module docstring)."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sysid", type=int, required=True)
    p.add_argument("--port", type=int, required=True, help="UDP port of the offboard program")
    p.add_argument("--x", type=float, default=0.0, help="start north, m")
    p.add_argument("--y", type=float, default=0.0, help="start east, m")
    p.add_argument("--log", help="JSON-lines event log")
    p.add_argument("--rate-hz", type=float, default=50.0)
    p.add_argument("--offboard-loss-timeout", type=float, default=1.0)
    p.add_argument("--stall-after", type=float, help="go silent after S s of OFFBOARD flight")
    p.add_argument("--leave-offboard-after", type=float, help="switch to POSCTL after S s")
    p.add_argument("--reject", type=int, action="append", default=[], help="deny this command id")
    # PX4 limits a horizontal acceleration setpoint by the tilt it needs: g tan(MPC_TILTMAX_AIR),
    # 9.81 m/s^2 at its default 45 degrees.
    p.add_argument("--max-accel", type=float, default=9.80665)
    return p.parse_args(argv)


def finite_or_text(value):
    """A strictly JSON value: non-finite floats become "nan", "inf", "-inf", bytes hex."""
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, dict):
        return {k: finite_or_text(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite_or_text(v) for v in value]
    if isinstance(value, bytes):
        return value.hex()
    return value


class Log:
    """One JSON object per line, flushed, each with t (s since start) and the sysid."""

    def __init__(self, path, sysid, start):
        self.file = open(path, "a", encoding="utf-8") if path else None
        self.sysid = sysid
        self.start = start

    def event(self, name, **fields):
        if self.file is None:
            return
        record = {"t": round(time.monotonic() - self.start, 4), "sysid": self.sysid, "event": name}
        record.update({k: finite_or_text(v) for k, v in fields.items()})
        self.file.write(json.dumps(record) + "\n")
        self.file.flush()

    def close(self):
        if self.file is not None:
            self.file.close()


def setpoint_problems(msg, sysid, max_accel):
    """What makes this SET_POSITION_TARGET_LOCAL_NED unusable, as short sentences (none: usable)."""
    problems = []
    if msg.target_system != sysid:
        problems.append(f"target_system {msg.target_system} is not this vehicle ({sysid})")
    if msg.target_component not in (0, COMPONENT):
        problems.append(f"target_component {msg.target_component} is not 0 or {COMPONENT}")
    if msg.coordinate_frame != mav.MAV_FRAME_LOCAL_NED:
        problems.append(f"coordinate_frame {msg.coordinate_frame} is not MAV_FRAME_LOCAL_NED (1)")
    mask = msg.type_mask
    if mask & mav.POSITION_TARGET_TYPEMASK_FORCE_SET:
        problems.append("FORCE_SET: force setpoints are not supported")
    if mask >> 12:
        problems.append(f"type_mask bits above 11 set ({mask:#06x}): not a copter setpoint")
    used = ~mask & 0x1FF
    if used not in SUPPORTED:
        problems.append(f"type_mask {mask:#06x} uses {used_names(used)}: "
                        "not a supported combination")
    problems += non_finite(msg, used)
    accel = math.sqrt(sum(getattr(msg, a) ** 2 for a in used_axes(used & ACC)))
    if accel > max_accel + 1e-6:
        problems.append(f"acceleration norm {accel:.3f} > max {max_accel}")
    return problems


def used_axes(used):
    return [a for i, a in enumerate(AXES) if used >> i & 1]


def used_names(used):
    return "+".join(used_axes(used)) or "nothing"


def non_finite(msg, used):
    fields = used_axes(used)
    if not msg.type_mask & mav.POSITION_TARGET_TYPEMASK_YAW_IGNORE:
        fields.append("yaw")
    if not msg.type_mask & mav.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE:
        fields.append("yaw_rate")
    return [f"{f} is not finite" for f in fields if not math.isfinite(getattr(msg, f))]


def axis_accel(target, p, v):
    """Acceleration on one axis for a setpoint {pos, vel, acc} (None: not set): PX4's cascade,
    with velocity and acceleration as feed-forward where a position is set."""
    pos, vel, acc = target
    out = acc or 0.0
    if pos is not None:
        return out + KP * (pos - p) + KD * ((vel or 0.0) - v)
    if vel is not None:
        return out + KV * (vel - v)
    return out


def clamp(vec, limit):
    norm = math.hypot(*vec)
    return vec if norm <= limit else [c * limit / norm for c in vec]


class Vehicle:
    """The vehicle: its state, the MAVLink link, and the fault schedule."""

    def __init__(self, args):
        self.args = args
        self.start = time.monotonic()
        self.log = Log(args.log, args.sysid, self.start)
        self.link = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{args.port}", source_system=args.sysid,
            source_component=COMPONENT, dialect="common")
        self.pos = [args.x, args.y, 0.0]
        self.vel = [0.0, 0.0, 0.0]
        self.armed = False
        self.armed_at = None
        self.took_off = False
        self.mode = POSCTL
        self.hold = list(self.pos)
        self.target = None  # per axis (pos, vel, acc) from the last usable setpoint
        self.last_setpoint = None
        self.stream_since = None
        self.offboard_since = None
        self.stalled = False
        self.counts = {"setpoints": 0, "violations": 0, "states_sent": 0, "odometry_sent": 0,
                       "commands": 0}
        self.log.event("start", port=args.port, x=args.x, y=args.y, args=vars(args))

    # --- time and the loop

    def now(self):
        return time.monotonic() - self.start

    def run(self, stop):
        period = 1.0 / self.args.rate_hz
        last, next_beat, tick = self.now(), 0.0, 0
        while not stop():
            t = self.now()
            if not self.stalled:
                self.receive_all(t)
                self.check_faults(t)
                self.step(min(t - last, 0.1))
                if t >= next_beat:
                    self.send_heartbeat()
                    next_beat = t + HEARTBEAT_PERIOD
                self.send_state(t, tick % ODOMETRY_DIVIDER == 0)
            last, tick = t, tick + 1
            time.sleep(max(0.0, period - (self.now() - t)))
        self.log.event("summary", **self.counts, mode=MODES[self.mode], armed=self.armed,
                       position=self.pos, stalled=self.stalled)
        self.log.close()

    # --- receiving

    def receive_all(self, t):
        while (msg := self.link.recv_msg()) is not None:
            kind = msg.get_type()
            if kind == "BAD_DATA":
                continue
            fields = {k: v for k, v in msg.to_dict().items() if k != "mavpackettype"}
            self.log.event("rx", msg=kind, src_system=msg.get_srcSystem(),
                           src_component=msg.get_srcComponent(), fields=fields)
            if kind == "SET_POSITION_TARGET_LOCAL_NED":
                self.on_setpoint(msg, t)
            elif kind == "COMMAND_LONG":
                self.on_command(msg)

    def on_setpoint(self, msg, t):
        self.counts["setpoints"] += 1
        problems = setpoint_problems(msg, self.args.sysid, self.args.max_accel)
        if problems:
            self.counts["violations"] += 1
            self.log.event("violation", msg="SET_POSITION_TARGET_LOCAL_NED",
                           type_mask=msg.type_mask, problems=problems)
            return
        if self.last_setpoint is None or t - self.last_setpoint > STREAM_MAX_GAP:
            self.stream_since = t
        self.last_setpoint = t
        used = ~msg.type_mask & 0x1FF
        value = {a: (getattr(msg, a) if a in used_axes(used) else None) for a in AXES}
        self.target = [(value[p], value[v], value[a])
                       for p, v, a in zip(AXES[0:3], AXES[3:6], AXES[6:9])]

    def stream_ok(self, t):
        """PX4's offboard signal: setpoints, no gap over 0.5 s, for more than a second."""
        return (self.last_setpoint is not None and t - self.last_setpoint <= STREAM_MAX_GAP
                and t - self.stream_since >= STREAM_MIN_AGE)

    # --- commands

    def on_command(self, msg):
        if msg.target_system not in (0, self.args.sysid):
            return  # PX4 ignores commands for another system
        self.counts["commands"] += 1
        if msg.command in self.args.reject:
            result = mav.MAV_RESULT_DENIED
        elif msg.command == mav.MAV_CMD_DO_SET_MODE:
            result = self.cmd_set_mode(msg)
        elif msg.command == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            result = self.cmd_arm(msg)
        elif msg.command == mav.MAV_CMD_NAV_LAND:
            result = self.cmd_land()
        else:
            result = mav.MAV_RESULT_UNSUPPORTED
        self.link.mav.command_ack_send(msg.command, result, 0, 0, msg.get_srcSystem(),
                                       msg.get_srcComponent())
        self.log.event("ack", command=msg.command, result=result,
                       result_name=mav.enums["MAV_RESULT"][result].name)

    def cmd_set_mode(self, msg):
        if not int(msg.param1) & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return mav.MAV_RESULT_DENIED  # only PX4 custom modes are modelled
        mode = (int(msg.param2), int(msg.param3))
        if mode not in MODES:
            return mav.MAV_RESULT_DENIED
        if mode == OFFBOARD and not self.stream_ok(self.now()):
            return mav.MAV_RESULT_TEMPORARILY_REJECTED
        self.set_mode(mode, "DO_SET_MODE")
        return mav.MAV_RESULT_ACCEPTED

    def cmd_arm(self, msg):
        arm = msg.param1 >= 0.5
        if arm == self.armed:
            return mav.MAV_RESULT_ACCEPTED
        if arm and self.mode == OFFBOARD and not self.stream_ok(self.now()):
            return mav.MAV_RESULT_TEMPORARILY_REJECTED
        if not arm and self.airborne() and int(msg.param2) != 21196:  # PX4's force-disarm magic
            return mav.MAV_RESULT_TEMPORARILY_REJECTED
        self.set_armed(arm, "COMPONENT_ARM_DISARM")
        return mav.MAV_RESULT_ACCEPTED

    def cmd_land(self):
        if not self.armed:
            return mav.MAV_RESULT_TEMPORARILY_REJECTED
        self.set_mode(LAND, "NAV_LAND")
        return mav.MAV_RESULT_ACCEPTED

    # --- modes, arming, faults

    def set_mode(self, mode, why):
        if mode == self.mode:
            return
        self.log.event("mode", **{"from": MODES[self.mode]}, to=MODES[mode], why=why)
        self.mode = mode
        self.hold = list(self.pos)
        self.offboard_since = self.now() if mode == OFFBOARD else None

    def set_armed(self, armed, why):
        self.armed = armed
        self.armed_at = self.now() if armed else None
        self.took_off = False
        self.log.event("armed" if armed else "disarmed", why=why)

    def airborne(self):
        return self.pos[2] < -0.05

    def check_faults(self, t):
        if self.mode == OFFBOARD:
            in_offboard = t - self.offboard_since
            if t - self.last_setpoint > self.args.offboard_loss_timeout:
                self.set_mode(LOITER, "offboard_loss")
            elif self.args.stall_after is not None and in_offboard >= self.args.stall_after:
                self.stalled = True
                self.log.event("fault", kind="stall", after=self.args.stall_after)
            elif (self.args.leave_offboard_after is not None
                  and in_offboard >= self.args.leave_offboard_after):
                self.set_mode(POSCTL, "pilot_takeover")
        if self.armed and not self.took_off and t - self.armed_at > PREFLIGHT_DISARM:
            self.set_armed(False, "preflight_timeout")

    # --- motion

    def step(self, dt):
        if not self.armed:
            self.vel = [0.0, 0.0, 0.0]
            self.pos[2] = 0.0
            return
        acc = [axis_accel(target, p, v) for target, p, v in zip(self.targets(), self.pos, self.vel)]
        acc = clamp(acc[:2], self.args.max_accel) + clamp(acc[2:], self.args.max_accel)
        self.vel = [v + a * dt for v, a in zip(self.vel, acc)]
        self.vel = clamp(self.vel[:2], MAX_SPEED) + clamp(self.vel[2:], MAX_SPEED)
        self.pos = [p + v * dt for p, v in zip(self.pos, self.vel)]
        self.took_off = self.took_off or self.airborne()
        if self.pos[2] >= 0.0:
            self.touch_ground()

    def targets(self):
        """Per axis (pos, vel, acc) for the current mode."""
        if self.mode == OFFBOARD and self.target is not None:
            return self.target
        hold = [(self.hold[0], None, None), (self.hold[1], None, None), (self.hold[2], None, None)]
        if self.mode == LAND:
            hold[2] = (None, LAND_SPEED, None)
        return hold

    def touch_ground(self):
        self.pos[2] = 0.0
        self.vel[2] = min(self.vel[2], 0.0)
        if self.mode == LAND:
            self.vel = [0.0, 0.0, 0.0]
            self.set_armed(False, "landed")

    # --- sending

    def send_heartbeat(self):
        base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.armed:
            base |= mav.MAV_MODE_FLAG_SAFETY_ARMED
        status = mav.MAV_STATE_ACTIVE if self.armed else mav.MAV_STATE_STANDBY
        main, sub = self.mode
        self.link.mav.heartbeat_send(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4, base,
                                     (main << 16) | (sub << 24), status)

    def send_state(self, t, with_odometry):
        x, y, z = self.pos
        vx, vy, vz = self.vel
        self.link.mav.local_position_ned_send(int(t * 1000), x, y, z, vx, vy, vz)
        self.counts["states_sent"] += 1
        if with_odometry:
            unknown = [math.nan] + [0.0] * 20  # a NaN first element: covariance unknown
            self.link.mav.odometry_send(int(t * 1e6), mav.MAV_FRAME_LOCAL_NED,
                                        mav.MAV_FRAME_BODY_FRD, x, y, z, [1.0, 0.0, 0.0, 0.0],
                                        vx, vy, vz, 0.0, 0.0, 0.0, unknown, unknown, 0,
                                        mav.MAV_ESTIMATOR_TYPE_UNKNOWN, 100)
            self.counts["odometry_sent"] += 1


def main(argv=None):
    args = parse_args(argv)
    stopping = []
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stopping.append(True))
    Vehicle(args).run(lambda: bool(stopping))


if __name__ == "__main__":
    main()
