#!/usr/bin/env python3
"""Write ``examples/ues-beijing.csv``: a deterministic synthetic UE snapshot (not GeoLife data).

300 UEs around Tsinghua / Haidian (the paper's Table I area): four Gaussian
hotspots of different size and spread plus a thin uniform background, all
inside the ``fleet_configs/sim-3.yaml`` geofence. Re-running gives the same file.

    python examples/make_ues.py            # writes examples/ues-beijing.csv
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from gcs.geo import LocalFrame

CENTRE = (39.9845, 116.3160)
#: (east_m, north_m, sigma_m, count)
HOTSPOTS = [
    (-250.0, 150.0, 60.0, 110),
    (300.0, 250.0, 90.0, 70),
    (150.0, -300.0, 50.0, 60),
    (-400.0, -250.0, 120.0, 30),
]
BACKGROUND = 30
HALF_SIDE_M = 700.0


def make(seed: int = 2019) -> np.ndarray:
    rng = np.random.default_rng(seed)
    parts = [rng.normal((x, y), s, size=(n, 2)) for x, y, s, n in HOTSPOTS]
    parts.append(rng.uniform(-HALF_SIDE_M, HALF_SIDE_M, size=(BACKGROUND, 2)))
    xy = np.clip(np.vstack(parts), -HALF_SIDE_M, HALF_SIDE_M)
    return LocalFrame(*CENTRE).points_latlon(xy)


def main() -> None:
    out = Path(__file__).resolve().parent / "ues-beijing.csv"
    latlon = make()
    with out.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["id", "lat", "lon"])
        for k, (lat, lon) in enumerate(latlon):
            w.writerow([f"ue{k:03d}", f"{lat:.7f}", f"{lon:.7f}"])
    print(f"wrote {len(latlon)} UEs to {out}")


if __name__ == "__main__":
    main()
