"""Regenerate the example data (deterministic): .venv/bin/python examples/make_data.py

* ``data/measurements.csv``: the paper's 288 calibration poses, measured once
  on the simulated Puma 560 (``invcal simulate --seed 7``);
* ``data/targets.csv``: 24 other desired poses, drawn uniformly within the
  span of the calibration grid (so the networks interpolate), with
  a ``point_id`` and no joint values (the Puma's nominal inverse kinematics
  supplies them).
"""

from pathlib import Path

import numpy as np

from invcal.cli import main
from invcal.fileio import atomic_write_text
from invcal.measure.area import CalibrationArea
from invcal.model.rotations import quaternion_from_matrix

HERE = Path(__file__).parent / "data"

if __name__ == "__main__":
    for name in ("measurements.csv", "measurements.json"):  # simulate writes only new files
        (HERE / name).unlink(missing_ok=True)
    if main(["simulate", "--out", str(HERE / "measurements.csv"), "--seed", "7"]) != 0:
        raise SystemExit(1)
    area = CalibrationArea()
    T = area.poses_from_offsets(area.random_offsets(np.random.default_rng(8), 24, within="grid"))
    quat = quaternion_from_matrix(T[:, :3, :3])
    lines = ["point_id,x_mm,y_mm,z_mm,qw,qx,qy,qz"]
    for k in range(len(T)):
        values = [*T[k, :3, 3], *quat[k]]
        lines.append(f"t{k + 1:02d}," + ",".join(repr(float(v)) for v in values))
    atomic_write_text(HERE / "targets.csv", "\n".join(lines) + "\n")
    print(f"wrote {HERE / 'targets.csv'}")
