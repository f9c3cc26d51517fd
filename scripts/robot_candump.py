"""Writes a robot dataset (drive-sim's layout) as the `candump -l` log of four ODrive axes on
can0: per sample and motor (nodes 0-3: module 0 drive, steer, module 1 drive, steer) bus
voltage/current (0x17), Iq (0x14) and encoder estimates (0x09), the steer positions through a
12:1 gear from 0.25 rev, node 2 mounted mirrored -- the layout of tests/tests/bridge.rs
`robot_frames`, for scripts/robot-bridge-cpu.sh. Plain Python (no numpy).
Usage: python3 scripts/robot_candump.py DATASET_DIR OUT.log"""
import json
import math
import struct
import sys


def main():
    data, out = sys.argv[1], sys.argv[2]
    manifest = json.load(open(f"{data}/manifest.json"))
    inputs = next(a for a in manifest["arrays"] if a["name"] == "inputs")
    names = [c["name"] for c in inputs["channels"]]
    runs, per, width = inputs["shape"]
    raw = open(f"{data}/{inputs['file']}", "rb").read()
    header = 10 + struct.unpack("<H", raw[8:10])[0]  # .npy v1: magic, version, header length
    values = struct.unpack(f"<{runs * per * width}f", raw[header:header + 4 * runs * per * width])
    col = {n: i for i, n in enumerate(names)}
    t_us = 100_000_000
    with open(out, "w") as f:
        for row in range(runs * per):
            x = values[row * width:(row + 1) * width]
            for node, prefix in enumerate(["drive0_", "steer0_", "drive1_", "steer1_"]):
                get = lambda name: x[col[prefix + name]]
                sign = -1.0 if node == 2 else 1.0
                pos = 0.25 + 12.0 * get("angle_rad") / (2 * math.pi) if node % 2 else 0.0
                for cmd, a, b in [
                    (0x17, get("dc_voltage_v"), get("dc_current_a")),
                    (0x14, 0.0, sign * get("motor_current_a")),
                    (0x09, pos, sign * get("speed_rpm") / 60.0),
                ]:
                    frame = struct.pack("<ff", a, b).hex().upper()
                    f.write(f"({t_us // 1_000_000}.{t_us % 1_000_000:06d}) can0 {node << 5 | cmd:03X}#{frame}\n")
            t_us += 1000


if __name__ == "__main__":
    main()
