"""Starts N vehicle_stub.py processes as a PX4 multi-vehicle SITL would, and stops them together.

Vehicle i (0-based) is MAVLink system i+1 and sends to 127.0.0.1:(--base-port + i), the offboard
API port of PX4 instance i. Start positions come from a square lattice (--spacing metres, rows
north, columns east) or from --positions "x,y;x,y;...". Per-vehicle flags of vehicle_stub.py go
in --fault SYSID:NAME=VALUE, e.g. --fault 2:stall-after=3 --fault 3:reject=400; --log-dir DIR
gives each its log as DIR/vehicle-SYSID.jsonl. SIGTERM or SIGINT passes SIGTERM on to every stub
and waits for them (each writes its log summary); it exits when all stubs have exited.
"""

import argparse
import math
import signal
import subprocess
import sys
import time
from pathlib import Path

STUB = Path(__file__).resolve().parent / "vehicle_stub.py"
FAULTS = {"stall-after", "leave-offboard-after", "reject", "max-accel", "offboard-loss-timeout",
          "rate-hz"}
STOP_GRACE = 5.0


def parse_args(argv=None):
    """The command line (see the module docstring)."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--count", type=int, required=True)
    p.add_argument("--base-port", type=int, default=14540)
    p.add_argument("--spacing", type=float, default=5.0)
    p.add_argument("--positions", help='"x,y;x,y;..." in NED metres, one per vehicle')
    p.add_argument("--log-dir", type=Path)
    p.add_argument("--fault", action="append", default=[], help="SYSID:NAME=VALUE")
    return p.parse_args(argv)


def lattice(count, spacing):
    """Start positions on a square grid, row by row."""
    side = math.ceil(math.sqrt(count))
    return [((i // side) * spacing, (i % side) * spacing) for i in range(count)]


def parse_positions(text, count):
    positions = [tuple(float(v) for v in pair.split(",")) for pair in text.split(";")]
    if len(positions) != count or any(len(p) != 2 for p in positions):
        raise SystemExit(f"--positions needs {count} x,y pairs")
    return positions


def parse_faults(specs, count):
    """{sysid: [flag, value, ...]} from SYSID:NAME=VALUE specs."""
    flags = {}
    for spec in specs:
        sysid, _, setting = spec.partition(":")
        name, _, value = setting.partition("=")
        if not sysid.isdigit() or not 1 <= int(sysid) <= count:
            raise SystemExit(f"bad --fault {spec!r}: SYSID must be 1..{count}")
        if name not in FAULTS or not value:
            raise SystemExit(f"bad --fault {spec!r}: want SYSID:NAME=VALUE, NAME one of "
                             f"{sorted(FAULTS)}")
        flags.setdefault(int(sysid), []).extend([f"--{name}", value])
    return flags


def stub_command(args, sysid, position, extra):
    cmd = [sys.executable, str(STUB), "--sysid", str(sysid),
           "--port", str(args.base_port + sysid - 1), "--x", str(position[0]),
           "--y", str(position[1]), *extra]
    if args.log_dir:
        cmd += ["--log", str(args.log_dir / f"vehicle-{sysid}.jsonl")]
    return cmd


def stop_all(procs):
    for proc in procs:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
    deadline = time.monotonic() + STOP_GRACE
    for proc in procs:
        try:
            proc.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def main(argv=None):
    args = parse_args(argv)
    positions = (parse_positions(args.positions, args.count) if args.positions
                 else lattice(args.count, args.spacing))
    faults = parse_faults(args.fault, args.count)
    if args.log_dir:
        args.log_dir.mkdir(parents=True, exist_ok=True)
    stopping = []
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stopping.append(True))
    procs = [subprocess.Popen(stub_command(args, i + 1, positions[i], faults.get(i + 1, [])))
             for i in range(args.count)]
    while not stopping and any(p.poll() is None for p in procs):
        time.sleep(0.1)
    stop_all(procs)


if __name__ == "__main__":
    main()
