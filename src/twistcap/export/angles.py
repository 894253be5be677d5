"""The anatomical angles of a run as ``angles.csv`` and an OpenSim motion file ``angles.mot``.

``angles.csv``: ``frame, time_s`` (the input's clock: frame over the input's rate, as
``joints.trc``), then per angle its value and ``<name>_sigma`` (1-sigma, same
unit), then ``near_singularity`` (the Cardan joints whose middle angle is near +-90 degrees in
that frame, space-separated). Angles in degrees; the pelvis translations in metres in
twistcap's world (z up), as ``joints.csv``.

``angles.mot``: OpenSim's Storage text format (``inDegrees=yes``), one column per angle, named
as in the CSV; the pelvis translations in OpenSim's ground axes (y up, facing +x), as
``joints.trc``. The pelvis angles (Z-X-Y against the lab) follow OpenSim's ``pelvis_tilt``,
``pelvis_list`` and ``pelvis_rotation`` in sequence and sign; every column is twistcap's own
joint coordinate (``docs/angles.md``), with its zeros, not an OpenSim model's.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from twistcap.body.anatomy import Anatomy
from twistcap.export.trc import OPENSIM_FROM_OURS

Array = NDArray[np.float64]


def _cell(x: float) -> str:
    return f"{x:.6f}" if np.isfinite(x) else ""


def write_angles_csv(
    path: str | Path,
    anatomy: Anatomy,
    frames: NDArray[np.int64],
    times_s: Array,
    values: Array,
    sigma: Array,
    flags: NDArray[np.bool_],
) -> None:
    """``angles.csv`` from ``values`` and ``sigma`` ``(N, A)`` and the Cardan ``flags``
    ``(N, G)``."""
    header = ["frame", "time_s"]
    for n in anatomy.names:
        header += [n, f"{n}_sigma"]
    header.append("near_singularity")
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        for k in range(values.shape[0]):
            row = [int(frames[k]), f"{times_s[k]:.6f}"]
            for v, s in zip(values[k], sigma[k], strict=True):
                row += [_cell(v), _cell(s)]
            row.append(" ".join(g for g, on in zip(anatomy.cardan_groups, flags[k],
                                                   strict=True) if on))  # fmt: skip
            w.writerow(row)


def mot_text(names: tuple[str, ...], times_s: Array, values: Array, title: str) -> str:
    """OpenSim Storage text: ``values`` ``(N, A)`` (degrees; the first three columns the pelvis
    translations in twistcap's world, written in OpenSim's axes)."""
    out = values.copy()
    out[:, :3] = values[:, :3] @ OPENSIM_FROM_OURS.T
    lines = [title, "version=1", f"nRows={out.shape[0]}", f"nColumns={out.shape[1] + 1}",
             "inDegrees=yes", "endheader", "\t".join(("time", *names))]  # fmt: skip
    for t, row in zip(times_s, out, strict=True):
        lines.append("\t".join([f"{t:.6f}", *(f"{v:.6f}" for v in row)]))
    return "\n".join(lines) + "\n"


def write_mot(path: str | Path, anatomy: Anatomy, times_s: Array, values: Array) -> None:
    if not np.all(np.isfinite(values)):
        raise ValueError("the angles hold NaN or infinite values")
    Path(path).write_text(mot_text(anatomy.names, times_s, values, "angles"))
