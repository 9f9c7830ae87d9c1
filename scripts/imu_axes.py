"""Which way a camera's IMU is mounted, from a recording of that camera turning.

    .venv/bin/python scripts/imu_axes.py RECORDING [--focal-px F] [--window-s S] [--top N]

Ranks the 24 signed IMU-to-camera axis mappings by the contrast of the events turned back
by the gyro (``payload.imu_axes``) on the stretch where the camera turns fastest, and prints
the ``detection.imu_to_camera`` setting to use for that camera, and which camera axes the
recording settles (exit 3 when some are not: a roll alone cannot tell x from y). Record it
turning (by hand is enough) about all its axes in front of a static, textured scene.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from payload.events import concat_events
from payload.imu import concat_imu
from payload.imu_axes import estimate_axes
from payload.sources.registry import open_file


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("recording", help="an event file with IMU samples (AEDAT4, AEDAT2/3, ROS bag, payload log)")
    ap.add_argument("--focal-px", type=float, default=None,
                    help="focal length (px); default: the recording's camera model, else "
                         "the sensor width x 0.8 (a ~70 deg lens; the ranking is not "
                         "sensitive to it)")
    ap.add_argument("--window-s", type=float, default=0.3, help="events used (s)")
    ap.add_argument("--top", type=int, default=5, help="mappings printed")
    return ap.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    a = parse_args(argv)
    src = open_file(a.recording)
    batches = list(src)
    events = concat_events([b.events for b in batches])
    imu = concat_imu([b.imu for b in batches])
    cam = src.info.camera
    focal = a.focal_px or (cam.fx_px if cam is not None else 0.8 * src.sensor.width_px)
    try:
        est = estimate_axes(events, imu, src.sensor, focal, int(a.window_s * 1e6))
    except ValueError as exc:
        print(f"imu_axes: {a.recording}: {exc}", file=sys.stderr)
        return 2
    t0, t1 = est.window_us
    print(f"{a.recording}: {len(imu):,} IMU samples; events of [{t0}, {t1}) us, camera "
          f"turning at {est.rate_dps:.1f} deg/s; focal {focal:.0f} px")
    print(f"{'mapping':>10}  contrast (raw events {est.raw:.3f})")
    for spec, v in est.ranked[: a.top]:
        print(f"{spec:>10}  {v:.3f}")
    settled = est.settled_axes()
    for name, axis in zip("xyz", settled, strict=True):
        if axis is None:
            print(f"camera {name}: not settled by this recording (mappings within 10 % of the "
                  "best differ; turn the camera about the other axes too)")
        else:
            print(f"camera {name}: IMU {axis}")
    print(f"set: detection.imu_to_camera = \"{est.best}\"")
    return 0 if all(a is not None for a in settled) else 3


if __name__ == "__main__":
    sys.exit(main())
