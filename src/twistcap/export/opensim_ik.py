"""OpenSim after tracking: virtual markers of the tracked body, the generic model scaled to the
subject, and OpenSim's inverse kinematics (the extra ``twistcap[opensim]``).

The default model, marker set and setup files are Pose2Sim's (``data/opensim/``, BSD-3): its
simplified full-body model (40 coordinates, no muscles) with the marker set it places for
MediaPipe's BlazePose keypoints. The steps, all OpenSim's own tools:

1. ``markers.trc``: the virtual markers (:mod:`twistcap.export.virtual_markers`), OpenSim's axes.
2. Scaling (``ScaleTool``): segment scale factors from the distances between marker pairs over
   the whole run (Pose2Sim's measurement set).
3. A first inverse kinematics (``InverseKinematicsTool``, Pose2Sim's marker weights) with the
   model's own markers, its first frame started from twistcap's angles.
4. The markers placed (``MarkerPlacer``, every marker free to move) at the frame that first pass
   fits best, the model held in the pose it found there: the model's markers then sit where the
   tracked body's points are, rather than where Pose2Sim's keypoints would.
5. The inverse kinematics again with the placed markers, from the first pass's first frame:
   the result.

Files, in ``opensim/``: ``markers.trc``, ``markerset.xml`` (the marker set as used),
``model_scaled.osim``, ``ik.mot`` (OpenSim's coordinates, degrees), ``ik_marker_errors.sto``
(per frame: total squared error, RMS and largest marker error, metres) and
``ik_coordinates.png``.
"""

from __future__ import annotations

import re
import shutil
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from twistcap.body.anatomy import anatomy_of
from twistcap.body.model import BodyModel
from twistcap.body.pose import Pose
from twistcap.export.trc import OPENSIM_FROM_OURS, write_trc
from twistcap.export.virtual_markers import check_names, virtual_markers
from twistcap.native import native_output_silenced

Array = NDArray[np.float64]

DATA = Path(str(resources.files("twistcap") / "data" / "opensim"))
MODEL = DATA / "Model_Pose2Sim_simple.osim"
MARKER_SET = DATA / "Markers_BlazePose.xml"
SCALING_SETUP = DATA / "Scaling_Setup_Pose2Sim_Blazepose.xml"
IK_SETUP = DATA / "IK_Setup_Pose2Sim_Blazepose.xml"
PLOTTED = ("hip_flexion", "knee_angle", "ankle_angle", "arm_flex", "elbow_flex")
# OpenSim's coordinate <- twistcap's angle where their meanings agree (their zeros differ by a
# few degrees): where OpenSim's first IK frame starts, which from the model's default pose can
# stop in another minimum (a flexed elbow solved as a straight one, turned at its limits)
_SIDED_GUESS = (("hip_flexion", "hip_flexion"), ("hip_adduction", "hip_adduction"),
                ("hip_rotation", "hip_rotation"), ("knee_angle", "knee_flexion"),
                ("ankle_angle", "ankle_dorsiflexion"), ("arm_flex", "shoulder_flexion"),
                ("arm_add", "shoulder_adduction"), ("arm_rot", "shoulder_rotation"),
                ("elbow_flex", "elbow_flexion"))  # fmt: skip
FIRST_GUESS = {
    **{n: n for n in ("pelvis_tilt", "pelvis_list", "pelvis_rotation")},
    **{f"{o}_{s}": f"{t}_{s}" for o, t in _SIDED_GUESS for s in ("l", "r")},
}  # fmt: skip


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
    opensim.Logger.removeFileSink()  # else it writes opensim.log into the working folder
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


def _range(osim: Any, t0: float, t1: float) -> Any:
    arr = osim.ArrayDouble()
    arr.append(t0)
    arr.append(t1)
    return arr


def _setup(out: Path, setup: Path, text: str | None = None) -> str:
    """A copy of ``setup`` (or ``text`` in its place) in ``out``: OpenSim's tools take every path
    in a setup as relative to the setup file's folder, so the files it names are given by their
    names in ``out``."""
    (out / setup.name).write_text(setup.read_text() if text is None else text)
    return str(out / setup.name)


def _held_at(setup: str, pose: dict[str, float], markers: list[str]) -> str:
    """The scaling setup with its marker placer's tasks replaced: every coordinate held to its
    value in ``pose`` (OpenSim's units: radians, metres), every marker at weight 1 (the weight
    OpenSim gives a marker without a task). The marker tasks are written out because the placer
    reports its worst marker by an index into them: with none, it reads the name of marker -1
    (a bad_alloc, a length_error or a crash, now and then, on the same files)."""
    tasks = "".join(f'<IKCoordinateTask name="{n}"><apply>true</apply><weight>1</weight>'
                    f"<value_type>manual_value</value_type><value>{v!r}</value>"
                    "</IKCoordinateTask>" for n, v in pose.items())  # fmt: skip
    tasks += "".join(f'<IKMarkerTask name="{n}"><apply>true</apply><weight>1</weight>'
                     "</IKMarkerTask>" for n in markers)  # fmt: skip
    head, rest = setup.split("<MarkerPlacer>", 1)
    rest = re.sub(r"<IKTaskSet>.*?</IKTaskSet>",
                  f"<IKTaskSet><objects>{tasks}</objects><groups /></IKTaskSet>", rest,
                  count=1, flags=re.S)  # fmt: skip
    return f"{head}<MarkerPlacer>{rest}"


def _scale(osim: Any, out: Path, model_file: Path, times: Array, mass_kg: float,
           place_at: tuple[float, float] | None = None,
           pose: dict[str, float] | None = None) -> None:  # fmt: skip
    """OpenSim's ScaleTool into ``model_scaled.osim``: the segments scaled by marker-pair
    distances over ``times``; with ``place_at`` (a time range), every marker moved to its
    experimental position there, the model held at ``pose`` (:func:`_held_at`)."""
    text = SCALING_SETUP.read_text()
    held = _held_at(text, pose or {}, marker_names(out / "markerset.xml"))
    tool = osim.ScaleTool(_setup(out, SCALING_SETUP, held))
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
    placer.setApply(place_at is not None)
    placer.setMarkerFileName("markers.trc")
    if place_at is not None:
        placer.setTimeRange(_range(osim, *place_at))
    placer.setOutputModelFileName("model_scaled.osim")
    placer.setOutputMotionFileName("")
    placer.setOutputMarkerFileName("")
    (out / "model_scaled.osim").unlink(missing_ok=True)  # not an earlier pass's
    ok = tool.run()  # false whenever the placer is off: then the file is what counts
    if not (out / "model_scaled.osim").exists() or (place_at is not None and not ok):
        raise OpenSimError(f"OpenSim's scaling failed on {out / 'markers.trc'}")


def _in_model_units(osim: Any, model_file: Path, pose: dict[str, float]) -> dict[str, float]:
    """``pose`` (OpenSim's coordinates in degrees and metres, as its motion files have them) in
    the model's units (radians, metres); names the model has not are left out. Not clipped to
    the coordinates' ranges: the IK leaves the unclamped ones (the arms') beyond them."""
    model = osim.Model(str(model_file))  # alive while its coordinate set is read
    coordinates = model.getCoordinateSet()
    held = {}
    for name, value in pose.items():
        if coordinates.contains(name):
            rotational = coordinates.get(name).getMotionType() == osim.Coordinate.Rotational
            held[name] = float(np.radians(value) if rotational else value)
    return held


def _starting_model(osim: Any, out: Path, pose: dict[str, float]) -> Path:
    """A copy of the scaled model whose default pose is ``pose`` (degrees and metres, each
    within its coordinate's range): where its IK starts the first frame."""
    model = osim.Model(str(out / "model_scaled.osim"))
    coordinates = model.getCoordinateSet()
    for name, value in _in_model_units(osim, out / "model_scaled.osim", pose).items():
        c = coordinates.get(name)
        c.setDefaultValue(float(np.clip(value, c.getRangeMin(), c.getRangeMax())))
    path = out / "model_ik_start.osim"
    model.printToXML(str(path))
    return path


def _inverse_kinematics(osim: Any, out: Path, times: Array, name: str,
                        start: dict[str, float] | None = None) -> Path:  # fmt: skip
    """OpenSim's IK of ``markers.trc`` on the scaled model into ``<name>.mot`` (from the
    model's default pose, or from ``start``)."""
    tool = osim.InverseKinematicsTool(_setup(out, IK_SETUP))
    model = _starting_model(osim, out, start) if start else out / "model_scaled.osim"
    tool.set_model_file(str(model))  # this one is taken as it is
    tool.setName(name)
    tool.setMarkerDataFileName("markers.trc")
    tool.setStartTime(float(times[0]))
    tool.setEndTime(float(times[-1]))
    tool.setResultsDir(".")
    tool.setOutputMotionFileName(f"{name}.mot")
    tool.set_report_errors(True)
    if not tool.run():
        raise OpenSimError(f"OpenSim's inverse kinematics failed on {out / 'markers.trc'}")
    return out / f"{name}.mot"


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
                marker_set: Path = MARKER_SET, input_fps: float | None = None) -> dict[str, Any]:  # fmt: skip
    """The steps into ``out`` (created) for ``model`` at ``poses`` (the input's
    ``frames``, ``fps`` frames a second, times on the input's clock at ``input_fps``, by default
    ``fps``, as ``joints.trc``'s); returns the marker errors per frame (metres),
    ``{"rms_m": (N,), "max_m": (N,)}``."""
    osim = _opensim()
    load_model(osim, model_file)  # a model OpenSim cannot read is named before any work
    markers = virtual_markers(model, marker_names(marker_set))
    out = out.resolve()  # OpenSim's tools change into their setup's folder while they run
    out.mkdir(parents=True, exist_ok=True)
    positions = markers.positions(model, poses)
    write_trc(out / "markers.trc", list(markers.names), positions, fps, frames, input_fps)
    # every marker free to move when it is placed on the scaled model
    text = marker_set.read_text().replace("<fixed>true</fixed>", "<fixed>false</fixed>")
    (out / "markerset.xml").write_text(text)
    times = read_trc_times(out / "markers.trc")
    try:
        with native_output_silenced(1):  # the scale tool prints the model's inventory
            _passes(osim, out, model, poses, times, model_file, mass_kg)
    finally:
        for name in (SCALING_SETUP.name, IK_SETUP.name, "model_ik_start.osim", "ik_first.mot",
                     "ik_first_ik_marker_errors.sto"):  # fmt: skip
            (out / name).unlink(missing_ok=True)
    shutil.move(out / "ik_ik_marker_errors.sto", out / "ik_marker_errors.sto")
    labels, errors = read_sto(out / "ik_marker_errors.sto")
    plot_coordinates(out / "ik.mot", out / "ik_coordinates.png")
    return {"rms_m": errors[:, labels.index("marker_error_RMS")],
            "max_m": errors[:, labels.index("marker_error_max")]}  # fmt: skip


def _passes(
    osim: Any,
    out: Path,
    model: BodyModel,
    poses: list[Pose],
    times: Array,
    model_file: Path,
    mass_kg: float,
) -> None:
    """Scaling and the two IK passes: a first with the model's own markers finds OpenSim's pose
    at every frame; the markers are then placed in that pose at the frame it fits best, and the
    second pass, from the first's first frame, is the result (``ik.mot``)."""
    _scale(osim, out, model_file, times, mass_kg)
    first = _inverse_kinematics(osim, out, times, "ik_first", _first_guess(model, poses[0]))
    err_labels, err = read_sto(out / "ik_first_ik_marker_errors.sto")
    k = min(int(np.argmin(err[:, err_labels.index("marker_error_RMS")])), times.size - 2)
    labels, rows = read_sto(first)
    found = dict(zip(labels[1:], rows[k, 1:], strict=True))
    held = _in_model_units(osim, out / "model_scaled.osim", found)
    _scale(osim, out, model_file, times, mass_kg, (float(times[k]), float(times[k + 1])), held)
    _inverse_kinematics(osim, out, times, "ik", dict(zip(labels[1:], rows[0, 1:], strict=True)))


def _first_guess(model: BodyModel, pose: Pose) -> dict[str, float]:
    """OpenSim's coordinates of :data:`FIRST_GUESS` (degrees) from twistcap's angles at
    ``pose``, and the pelvis where the tracked one is (OpenSim's axes, metres)."""
    anatomy = anatomy_of(model)
    values = anatomy.angles([pose])[0][0]
    guess = {o: float(values[anatomy.column[t]]) for o, t in FIRST_GUESS.items()
             if t in anatomy.column}  # fmt: skip
    guess.update(zip(("pelvis_tx", "pelvis_ty", "pelvis_tz"),
                     (float(v) for v in OPENSIM_FROM_OURS @ values[:3]), strict=True))  # fmt: skip
    return guess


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
