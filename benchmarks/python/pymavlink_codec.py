"""pymavlink's HIL_SENSOR encode + decode per second, the peer of benches/codec.rs `hil_sensor_round_trip`.

One iteration builds HIL_SENSOR with the same field values as benchmarks/src/frames.rs (IMU, magnetometer,
barometer; id 0), packs it as MAVLink 2 (`msg.pack`, CRC included) and decodes the bytes back with the
parser a receiver uses (`MAVLink.parse_char`). Prints one JSON object: the median and spread over repeats.

Usage: python benchmarks/python/pymavlink_codec.py [--iterations N] [--repeats R]
"""

import argparse
import json
import os
import statistics
import sys
import time

os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402
import pymavlink  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--iterations", type=int, default=50_000)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()

    sender = mavlink2.MAVLink(None, srcSystem=1, srcComponent=51)
    receiver = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    fields = 0x1FFF  # accel, gyro, mag, baro, temperature bits

    def once(i: int) -> None:
        msg = sender.hil_sensor_encode(
            1_000_000 + i, 0.0123, -0.0456, -9.8066, 0.00123, -0.00234, 0.000345,
            0.2153, 0.0142, 0.4213, 955.34, 0.0, 489.5, 11.8, fields, 0)
        buf = msg.pack(sender)
        decoded = receiver.parse_char(buf)
        if decoded is None or decoded.get_msgId() != mavlink2.MAVLINK_MSG_ID_HIL_SENSOR:
            raise SystemExit("pymavlink did not decode the frame it encoded")

    for i in range(2000):  # warm-up
        once(i)
    rates = []
    for _ in range(args.repeats):
        start = time.perf_counter()
        for i in range(args.iterations):
            once(i)
        rates.append(args.iterations / (time.perf_counter() - start))
    print(json.dumps({
        "figure": "pymavlink_codec",
        "pymavlink": getattr(pymavlink, "__version__", "2.4.49"),
        "python": sys.version.split()[0],
        "frame_bytes": len(sender.hil_sensor_encode(
            1, 0.0123, -0.0456, -9.8066, 0.00123, -0.00234, 0.000345,
            0.2153, 0.0142, 0.4213, 955.34, 0.0, 489.5, 11.8, fields, 0).pack(sender)),
        "round_trips_per_s": {
            "median": statistics.median(rates), "min": min(rates), "max": max(rates), "n": len(rates),
        },
    }))


if __name__ == "__main__":
    main()
