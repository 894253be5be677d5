"""OpenSim after tracking: virtual markers of the tracked body, the generic model scaled to the
subject, and OpenSim's inverse kinematics (the extra ``twistcap[opensim]``).

The default model, marker set and setup files are Pose2Sim's (``data/opensim/``, BSD-3): its
simplified full-body model (40 coordinates, no muscles) with the marker set it places for
MediaPipe's BlazePose keypoints. The steps, all OpenSim's own tools:

1. ``markers.trc``: the virtual markers (:mod:`twistcap.export.virtual_markers`), OpenSim's axes.
2. Scaling (``ScaleTool``): segment scale factors from the distances between marker pairs over
   the whole run (Pose2Sim's measurement set), then the markers placed on the scaled model at the
   run's stillest frame (``MarkerPlacer``, every marker free to move): the model's markers
   then sit where the tracked body's points are, rather than where Pose2Sim's keypoints would.
3. Inverse kinematics (``InverseKinematicsTool``, Pose2Sim's marker weights) over the run.

Files, in ``opensim/``: ``markers.trc``, ``markerset.xml`` (the marker set as used),
``model_scaled.osim``, ``ik.mot`` (OpenSim's coordinates, degrees), ``ik_marker_errors.sto``
(per frame: total squared error, RMS and largest marker error, metres) and
``ik_coordinates.png``.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import sys
from collections.abc import Iterator
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from twistcap.body.model import BodyModel
from twistcap.body.pose import Pose
from twistcap.export.trc import write_trc
from twistcap.export.virtual_markers import check_names, virtual_markers

Array = NDArray[np.float64]

DATA = Path(str(resources.files("twistcap") / "data" / "opensim"))
MODEL = DATA / "Model_Pose2Sim_simple.osim"
MARKER_SET = DATA / "Markers_BlazePose.xml"
SCALING_SETUP = DATA / "Scaling_Setup_Pose2Sim_Blazepose.xml"
IK_SETUP = DATA / "IK_Setup_Pose2Sim_Blazepose.xml"
PLOTTED = ("hip_flexion", "knee_angle", "ankle_angle", "arm_flex", "elbow_flex")


class OpenSimError(RuntimeError):
    """OpenSim is missing, or refused a file; the message names it."""


def _opensim() -> Any:
    try:
        import opensim
    except ImportError:
        raise OpenSimError(
            "the OpenSim step needs OpenSim's Python package: pip install 'twistcap[opensim]'"
        ) from None
    opensim.Logger.setLevelString("off")
    return opensim


def marker_names(marker_set: Path) -> list[str]:
    """The markers a marker set file names (``OpenSimError`` naming the file if none)."""
    try:
        names = re.findall(r'<Marker\s+name="([^"]+)"', marker_set.read_text())
    except OSError as e:
        raise OpenSimError(f"{marker_set}: cannot read the marker set ({e})") from None
    if not names:
        raise OpenSimError(f"{marker_set}: no <Marker name=...> in it")
    return names


def load_model(osim: Any, path: Path) -> Any:
    """``opensim.Model(path)``, its failure as an ``OpenSimError`` naming the file."""
    try:
        model = osim.Model(str(path))
        model.initSystem()
    except Exception as e:  # OpenSim raises RuntimeError with its own message
        raise OpenSimError(f"{path}: OpenSim cannot load this model ({e})") from None
    return model


@contextlib.contextmanager
def _quiet_stdout() -> Iterator[None]:
    """The process's standard output (OpenSim's C++ writes to it) sent to /dev/null."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


def _stillest(positions: Array) -> int:
    """The frame where the markers move least (central differences; 0 for one frame)."""
    if positions.shape[0] < 3:
        return 0
    speed = np.linalg.norm(positions[2:] - positions[:-2], axis=2).sum(axis=1)
    return int(np.argmin(speed)) + 1


def _range(osim: Any, t0: float, t1: float) -> Any:
    arr = osim.ArrayDouble()
    arr.append(t0)
    arr.append(t1)
    return arr


def _setup(out: Path, setup: Path) -> str:
    """A copy of ``setup`` in ``out``: OpenSim's tools take every path in a setup as relative to
    the setup file's folder, so the files it names are given by their names in ``out``."""
    shutil.copy(setup, out / setup.name)
    return str(out / setup.name)


def _scale(osim: Any, out: Path, model_file: Path, times: Array, still: int,
           mass_kg: float) -> None:  # fmt: skip
    tool = osim.ScaleTool(_setup(out, SCALING_SETUP))
    tool.setSubjectMass(mass_kg)
    maker = tool.getGenericModelMaker()
    maker.setModelFileName(str(model_file.resolve()))
    maker.setMarkerSetFileName("markerset.xml")
    scaler = tool.getModelScaler()
    scaler.setMarkerFileName("markers.trc")
    scaler.setTimeRange(_range(osim, float(times[0]), float(times[-1])))
    scaler.setOutputModelFileName("model_scaled.osim")
    scaler.setOutputScaleFileName("")
    placer = tool.getMarkerPlacer()
    placer.setApply(True)
    placer.setMarkerFileName("markers.trc")
    # two frames around the stillest (OpenSim averages over a range; one instant is refused)
    k = min(still, times.size - 2)
    placer.setTimeRange(_range(osim, float(times[k]), float(times[k + 1])))
    placer.setOutputModelFileName("model_scaled.osim")
    placer.setOutputMotionFileName("")
    placer.setOutputMarkerFileName("")
    if not tool.run():
        raise OpenSimError(f"OpenSim's scaling failed on {out / 'markers.trc'}")


def _inverse_kinematics(osim: Any, out: Path, times: Array) -> None:
    tool = osim.InverseKinematicsTool(_setup(out, IK_SETUP))
    tool.set_model_file(str(out / "model_scaled.osim"))  # this one is taken as it is
    tool.setName("ik")
    tool.setMarkerDataFileName("markers.trc")
    tool.setStartTime(float(times[0]))
    tool.setEndTime(float(times[-1]))
    tool.setResultsDir(".")
    tool.setOutputMotionFileName("ik.mot")
    tool.set_report_errors(True)
    if not tool.run():
        raise OpenSimError(f"OpenSim's inverse kinematics failed on {out / 'markers.trc'}")


def read_sto(path: Path) -> tuple[list[str], Array]:
    """The column labels and ``(N, C)`` values of an OpenSim ``.sto``/``.mot`` text file."""
    lines = path.read_text().splitlines()
    end = next(i for i, line in enumerate(lines) if line.strip().lower() == "endheader")
    labels = lines[end + 1].split("\t")
    rows = [[float(x) for x in line.split("\t")] for line in lines[end + 2 :] if line.strip()]
    return labels, np.array(rows).reshape(len(rows), len(labels))


def check_files(model_file: Path = MODEL, marker_set: Path = MARKER_SET) -> None:
    """Before a run: OpenSim is installed and loads ``model_file``, and every marker of
    ``marker_set`` is a virtual marker's (each failure an error naming the file or listing the
    markers)."""
    load_model(_opensim(), model_file)
    check_names(marker_names(marker_set))


def run_opensim(out: Path, model: BodyModel, poses: list[Pose], frames: NDArray[np.int64],
                fps: float, *, mass_kg: float, model_file: Path = MODEL,
                marker_set: Path = MARKER_SET) -> dict[str, Any]:  # fmt: skip
    """The three steps into ``out`` (created) for ``model`` at ``poses`` (the input's
    ``frames``, ``fps`` frames a second); returns the marker errors per frame (metres),
    ``{"rms_m": (N,), "max_m": (N,)}``."""
    osim = _opensim()
    load_model(osim, model_file)  # a model OpenSim cannot read is named before any work
    markers = virtual_markers(model, marker_names(marker_set))
    out = out.resolve()  # OpenSim's tools change into their setup's folder while they run
    out.mkdir(parents=True, exist_ok=True)
    positions = markers.positions(model, poses)
    write_trc(out / "markers.trc", list(markers.names), positions, fps, frames)
    # every marker free to move when it is placed on the scaled model
    text = marker_set.read_text().replace("<fixed>true</fixed>", "<fixed>false</fixed>")
    (out / "markerset.xml").write_text(text)
    times = read_trc_times(out / "markers.trc")
    with _quiet_stdout():  # the scale tool prints the model's inventory
        _scale(osim, out, model_file, times, _stillest(positions), mass_kg)
        _inverse_kinematics(osim, out, times)
    shutil.move(out / "ik_ik_marker_errors.sto", out / "ik_marker_errors.sto")
    for setup in (SCALING_SETUP, IK_SETUP):
        (out / setup.name).unlink()
    labels, errors = read_sto(out / "ik_marker_errors.sto")
    plot_coordinates(out / "ik.mot", out / "ik_coordinates.png")
    return {"rms_m": errors[:, labels.index("marker_error_RMS")],
            "max_m": errors[:, labels.index("marker_error_max")]}  # fmt: skip


def plot_coordinates(mot: Path, png: Path) -> None:
    """The main coordinates of an IK motion over time, both sides on one axis."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels, values = read_sto(mot)
    t = values[:, labels.index("time")]
    fig, axes = plt.subplots(1, len(PLOTTED), figsize=(14, 2.8), sharex=True)
    for ax, name in zip(axes, PLOTTED, strict=True):
        for side, colour in (("l", "tab:blue"), ("r", "tab:red")):
            column = f"{name}_{side}"
            if column in labels:
                ax.plot(t, values[:, labels.index(column)], color=colour, lw=1.0,
                        label="left" if side == "l" else "right")  # fmt: skip
        ax.set_title(f"{name} [deg]", fontsize=9)
        ax.set_xlabel("time [s]")
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle("OpenSim inverse kinematics", fontsize=10)
    fig.tight_layout()
    fig.savefig(png, dpi=100)
    plt.close(fig)


def read_trc_times(trc: Path) -> Array:
    """The ``Time`` column of a TRC file written by :func:`write_trc`."""
    lines = trc.read_text().splitlines()[5:]
    return np.array([float(line.split("\t")[1]) for line in lines if line.strip()])
