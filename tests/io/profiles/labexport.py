"""Write a FlightLog as a lab would export it (tests of :mod:`quadlog.io.profiles.columns`).

Renamed columns, a z-up world (x north, y west, z up: ``nwu``), an FLU body, scalar-last
quaternions, vectors as JSON lists in one cell (CSV) or Arrow lists (Parquet), world-frame
angular rates, no IMU, and thrust as a normalised setpoint over a varying "hover throttle"
column whose product is the log's normalised thrust. The transformations are done here by
matrices (``R_lab = W^T R B``), another route than the reader's quaternion products.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from numpy.typing import NDArray

from quadlog.conventions import body_matrix, world_matrix
from quadlog.core.rotations import quat_to_rot, rot_to_quat
from quadlog.model.flightlog import FlightLog
from tests.paths import REPO

WORLD = "nwu"
BODY = "flu"

SHIPPED_MAP = REPO / "datasets" / "maps" / "lab-mocap-zup.toml"
"""The example map: its column names are this module's."""


def lab_columns(log: FlightLog) -> dict[str, NDArray[np.float64]]:
    """The export's columns: (n,) or (n, k) arrays by their lab names."""
    w = world_matrix(WORLD)  # lab world -> NED
    b = body_matrix(BODY)  # lab body -> FRD
    r = quat_to_rot(log.q)  # FRD -> NED
    r_lab = np.einsum("ji,njk,kl->nil", w, r, b)  # lab body -> lab world: W^T R B
    q_lab = rot_to_quat(r_lab)  # scalar first
    omega_world = np.einsum("nij,nj->ni", r, log.vec("omega"))
    t = log.t
    gain = 0.4 + 0.05 * np.sin(0.3 * t)  # a varying scale: the reader must multiply per sample
    return {
        "time": t,
        "pos": log.p @ w,  # W^T p (W is a signed permutation: exact)
        "vel": log.v @ w,
        "quat": q_lab[:, [1, 2, 3, 0]],  # x, y, z, w
        "rates_world": omega_world @ w,
        "thr_sp": (log["thrust_normalized"] if "thrust_normalized" in log else log["thrust"])
        / gain,
        "thr_gain": gain,
        "mode": np.ones_like(t),  # a column nobody maps
    }


def write_lab_csv(log: FlightLog, path: Path) -> None:
    cols = lab_columns(log)
    names = list(cols)
    with path.open("w", newline="") as fh:
        out = csv.writer(fh)
        out.writerow(names)
        for i in range(len(log)):
            row = []
            for n in names:
                x = cols[n][i]
                row.append(json.dumps([float(v) for v in x]) if np.ndim(x) else repr(float(x)))
            out.writerow(row)


def write_lab_parquet(log: FlightLog, path: Path) -> None:
    cols = lab_columns(log)
    arrays = []
    for n, a in cols.items():
        if a.ndim == 1:
            arrays.append(pa.array(a))
        elif n == "quat":  # a fixed-size list, the others variable-size lists
            arrays.append(pa.FixedSizeListArray.from_arrays(pa.array(a.ravel()), a.shape[1]))
        else:
            arrays.append(pa.array([list(row) for row in a], type=pa.list_(pa.float64())))
    pq.write_table(pa.Table.from_arrays(arrays, names=list(cols)), str(path))


def write_map(path: Path, log: FlightLog, **replace: str) -> None:
    """The shipped map with the log's mass, its thrust units, and ``old=new`` line edits."""
    text = SHIPPED_MAP.read_text().replace("mass = 2.5", f"mass = {log.meta.mass!r}")
    if "thrust_normalized" not in log:
        text = text.replace('thrust = "normalized"', 'thrust = "newton"')
    for old, new in replace.items():
        assert old in text, old
        text = text.replace(old, new)
    path.write_text(text)
