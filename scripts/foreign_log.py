"""Rewrite a wipmj log as another robot stack would log it, and write the mapping file that reads it.

Another writer (the plain `mcap` library), other topics and another schema: ROS 2-style JSON
messages, `sensor_msgs/Imu`-like on /imu/data (header.stamp {sec, nanosec}, orientation x, y, z, w,
angular_velocity in deg/s, linear_acceleration in g), `sensor_msgs/JointState`-like on
/joint_states (wheel angles in degrees, rates in rpm, the right wheel's sign flipped as a mirrored
motor mount reads it) and the wheel commands in mN m on /wheel_cmd. `wipmj identify FOREIGN.mcap
--mapping MAP.toml` must fit what `wipmj identify WIPMJ.mcap` fits (tests/test_identify.py).

    python scripts/foreign_log.py excite.mcap foreign.mcap foreign.toml [--every N]
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from mcap.writer import Writer

from wipmj.logs import mcaplog

MAPPING = """\
# wipmj identify --mapping for logs written by scripts/foreign_log.py
[gyro]
topic = "/imu/data"
fields = ["angular_velocity.x", "angular_velocity.y", "angular_velocity.z"]
unit = "deg/s"

[quat]
topic = "/imu/data"
fields = ["orientation.w", "orientation.x", "orientation.y", "orientation.z"]

[accel]
topic = "/imu/data"
fields = ["linear_acceleration.x", "linear_acceleration.y", "linear_acceleration.z"]
unit = "g"

[enc_pos]
topic = "/joint_states"
fields = ["position[0]", "position[1]"]
unit = "deg"
sign = [1, -1]

[enc_vel]
topic = "/joint_states"
fields = ["velocity[0]", "velocity[1]"]
unit = "rpm"
sign = [1, -1]

[torque]
topic = "/wheel_cmd"
fields = ["left", "right"]
unit = "mN m"
"""

DEG, RPM, G = 180 / math.pi, 60 / (2 * math.pi), 9.80665


EPOCH_NS = 1_765_000_000 * 10**9  # wall-clock stamps, as a robot's (December 2025)


def _stamp(ns: int) -> dict:
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}


def write_foreign(src: str | Path, out: str | Path, mapping: str | Path, every: int = 1, imu_from: int = 0) -> int:
    """Write out (MCAP) and mapping (TOML) from the wipmj log src, every `every`-th sample; the count.
    imu_from: the IMU's first message is that of sample imu_from (a node that comes up late)."""
    log = mcaplog.read_log(src, {"/sensors", "/control"})
    sensors, control = log.messages["/sensors"], log.messages["/control"]
    n = 0
    with open(out, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="foreign_log.py")
        obj = json.dumps({"type": "object"}).encode()
        ids = {}
        for topic, name in (("/imu/data", "sensor_msgs/Imu"), ("/joint_states", "sensor_msgs/JointState"),
                            ("/wheel_cmd", "WheelCommand")):  # fmt: skip
            schema = w.register_schema(name=name, encoding="jsonschema", data=obj)
            ids[topic] = w.register_channel(topic=topic, message_encoding="json", schema_id=schema)
        for k in range(0, min(len(sensors), len(control)), every):
            s, c = sensors[k], control[k]
            ns = EPOCH_NS + round(s["t"] * 1e9)
            qw, qx, qy, qz = s["quat"]
            gx, gy, gz = s["gyro"]
            ax, ay, az = s["accel"]
            msgs = {
                "/imu/data": {
                    "header": {"stamp": _stamp(ns), "frame_id": "imu_link"},
                    "orientation": {"x": qx, "y": qy, "z": qz, "w": qw},
                    "angular_velocity": {"x": gx * DEG, "y": gy * DEG, "z": gz * DEG},
                    "linear_acceleration": {"x": ax / G, "y": ay / G, "z": az / G},
                },
                "/joint_states": {
                    "header": {"stamp": _stamp(ns)},
                    "name": ["wheel_l_joint", "wheel_r_joint"],
                    "position": [s["enc_pos"][0] * DEG, -s["enc_pos"][1] * DEG],
                    "velocity": [s["enc_vel"][0] * RPM, -s["enc_vel"][1] * RPM],
                },
                "/wheel_cmd": {"header": {"stamp": _stamp(ns)}, "left": c["tau_l"] * 1e3, "right": c["tau_r"] * 1e3},
            }
            for topic, msg in msgs.items():
                if topic == "/imu/data" and k < imu_from:
                    continue
                w.add_message(ids[topic], log_time=ns, publish_time=ns, data=json.dumps(msg).encode())
            n += 1
        w.finish()
    Path(mapping).write_text(MAPPING)
    return n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("src", help="a wipmj MCAP log")
    ap.add_argument("out", help="the foreign MCAP to write")
    ap.add_argument("mapping", help="the mapping TOML to write")
    ap.add_argument("--every", type=int, default=1, help="keep every N-th sample (default 1)")
    a = ap.parse_args()
    n = write_foreign(a.src, a.out, a.mapping, a.every)
    print(f"{n} samples to {a.out}; mapping {a.mapping}")


if __name__ == "__main__":
    main()
