"""A session folder and its trials, as ``twistcap batch`` reads them, and one trial run.

Layout (as Pose2Sim's)::

    SESSION/
      session.toml          any configuration key, for every trial
      calibration/          the calibration file, used when session.toml names none
      <trial>/              one folder per trial: its inputs and, optionally,
        trial.toml          keys that override session.toml's for this trial
      results/              what the batch writes: results/<trial>/ run folders,
                            session.csv and index.html

Paths in ``trial.toml`` are relative to the trial's folder. Paths in ``session.toml`` are
relative to the session folder, except those of its ``[input]`` table, which name each trial's
own files (``video = "cam01.mp4"`` is ``<trial>/cam01.mp4``). A trial is any folder of the
session other than ``calibration``, ``results`` and hidden ones.
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path
from typing import Any

from twistcap.config import RESOLVED, ConfigError, TrackConfig, differences, to_dict
from twistcap.config.layers import Layer, load_layers
from twistcap.textfiles import tomllib

SESSION_FILE = "session.toml"
TRIAL_FILE = "trial.toml"
CALIBRATION_DIR = "calibration"
RESULTS_DIR = "results"
_NOT_TRIALS = {CALIBRATION_DIR, RESULTS_DIR}
# what a calibration file may be called in calibration/ (twistcap.calibration reads them)
_CALIBRATION_SUFFIXES = (".toml", ".json", ".txt", ".yml", ".yaml")
_DECODER_OPTIONS = "OPENCV_FFMPEG_CAPTURE_OPTIONS"  # read by OpenCV when it opens a video


def find_trials(session: Path, only: list[str] | None = None,
                results: Path | None = None) -> list[str]:  # fmt: skip
    """The session's trial names, sorted (``only``: those, each checked to exist; ``results``:
    a results folder inside the session, which is not a trial)."""
    if not (session / SESSION_FILE).is_file():
        raise ConfigError(f"{session}: not a session folder (no {SESSION_FILE})")
    skip = _NOT_TRIALS | ({results.name} if results and results.parent == session else set())
    names = sorted(p.name for p in session.iterdir()
                   if p.is_dir() and p.name not in skip and not p.name.startswith("."))  # fmt: skip
    if not names:
        raise ConfigError(f"{session}: the session has no trials (one folder per trial, "
                          f"beside {SESSION_FILE})")  # fmt: skip
    if only:
        unknown = sorted(set(only) - set(names))
        if unknown:
            raise ConfigError(f"--only: no trial {unknown} in {session} (its trials: {names})")
        names = [n for n in names if n in only]
    return names


def session_calibration(session: Path) -> str | None:
    """The calibration in ``calibration/``: its one file (or the folder, for EasyMocap's
    intri.yml and extri.yml); ``None`` when there is no such folder."""
    folder = session / CALIBRATION_DIR
    if not folder.is_dir():
        return None
    if (folder / "intri.yml").is_file() and (folder / "extri.yml").is_file():
        return str(folder)
    files = sorted(p for p in folder.iterdir() if p.is_file()
                   and p.name.lower().endswith(_CALIBRATION_SUFFIXES))  # fmt: skip
    if len(files) != 1:
        raise ConfigError(f"{folder}: needs exactly one calibration file "
                          f"({', '.join(_CALIBRATION_SUFFIXES)}), found {[p.name for p in files]}; "
                          f"or name it in {SESSION_FILE}'s [calibration] file")  # fmt: skip
    return str(files[0])


def trial_config(session: Path, trial: str) -> TrackConfig:
    """``session.toml`` with the trial's ``trial.toml`` over it (errors name the file)."""
    folder = session / trial
    layers = [Layer(session / SESSION_FILE, session, input_base=folder)]
    if (folder / TRIAL_FILE).is_file():
        layers.append(Layer(folder / TRIAL_FILE, folder))
    calibration = None if _names_calibration(layers) else session_calibration(session)
    extra = {"calibration": {"file": calibration}} if calibration else None
    return load_layers(layers, TrackConfig, extra)


def _names_calibration(layers: list[Layer]) -> bool:
    """Whether a layer sets ``[calibration] file`` (a file that cannot be read says so later,
    in load_layers)."""
    for layer in layers:
        try:
            if "file" in (tomllib.loads(layer.path.read_text()).get("calibration") or {}):
                return True
        except (OSError, ValueError):
            pass
    return False


def shared_caches(session: Path, trials: list[str]) -> dict[str, list[str]]:
    """Detection caches that several trials would write (``[input] cache`` resolved to one
    folder): the folder → its trials. Trials whose configuration does not load are left to
    their task, which reports it."""
    users: dict[str, list[str]] = {}
    for trial in trials:
        try:
            cfg = trial_config(session, trial)
        except (ConfigError, OSError):
            continue
        if cfg.input.cache:
            users.setdefault(cfg.input.cache, []).append(trial)
    return {cache: names for cache, names in users.items() if len(names) > 1}


def _kept(out: Path, cfg: TrackConfig) -> dict[str, Any] | None:
    """The summary of a complete run of ``cfg`` in ``out`` (a resumed batch keeps it), or
    ``None``."""
    import json

    try:
        summary = json.loads((out / "summary.json").read_text())
        old = tomllib.loads((out / RESOLVED).read_text())
    except (OSError, ValueError):
        return None
    same = not differences(old, to_dict(cfg), TrackConfig)
    done = summary.get("status") == "complete" and summary.get("outputs_written")
    return summary if same and done else None


@contextmanager
def _one_thread() -> Iterator[None]:
    """One worker, one core: OpenCV's own thread pool, its video decoder and MediaPipe's graphs
    in one thread each (otherwise a trial of the example recording keeps more than one core busy,
    and two workers on two cores slow each other down)."""
    import cv2

    from twistcap.keypoints.mediapipe_pose import graph_threads

    before, decoder = cv2.getNumThreads(), os.environ.get(_DECODER_OPTIONS)
    cv2.setNumThreads(1)
    os.environ[_DECODER_OPTIONS] = "threads;1"
    try:
        with graph_threads(1):
            yield
    finally:
        cv2.setNumThreads(before)
        if decoder is None:
            os.environ.pop(_DECODER_OPTIONS, None)
        else:
            os.environ[_DECODER_OPTIONS] = decoder


def run_trial(session: str, trial: str, out: str, resume: bool) -> dict[str, Any]:
    """Track one trial into ``out`` (a Dask task: plain arguments, the result a row of
    ``session.csv``); an error is the row's, not raised."""
    from threadpoolctl import threadpool_limits

    from twistcap.app.track import run_track

    t0 = time.perf_counter()
    where = Path(session) / trial / TRIAL_FILE
    try:
        cfg = trial_config(Path(session), trial)
        kept = _kept(Path(out), cfg) if resume else None
        if kept is not None:
            return row(trial, kept, out, 0.0, kept=True)
        cfg = replace(cfg, tracking=replace(cfg.tracking, threads=1))  # the cameras in turn
        with threadpool_limits(1), _one_thread():
            summary = run_track(cfg, Path(out), str(where if where.is_file() else
                                                    Path(session) / SESSION_FILE),
                                resume=resume, progress=False,
                                label=f"{cfg.model.kind} {trial}")  # fmt: skip
    except Exception as e:  # the trial fails, the batch goes on
        return failed_row(trial, out, e, time.perf_counter() - t0)
    return row(trial, summary, out, time.perf_counter() - t0)


def failed_row(trial: str, out: str, error: BaseException, wall_s: float = 0.0) -> dict:
    """The row of a trial that failed with ``error``."""
    return {**row(trial, {}, out, wall_s), "status": "failed",
            "error": f"{type(error).__name__}: {error}"}  # fmt: skip


ROW_COLUMNS = ("trial", "status", "frames", "frames_total", "fps", "iou_mean",
               "keypoint_px_median", "height_m", "girth", "lost_frames", "wall_s", "kept",
               "run_folder", "error")  # fmt: skip


def row(trial: str, s: dict[str, Any], out: str, wall_s: float, kept: bool = False) -> dict:
    """A trial's row of ``session.csv`` from its run's summary ``s``."""
    prepared = s.get("prepared") or {}
    return {
        "trial": trial, "status": s.get("status", ""), "frames": s.get("frames"),
        "frames_total": s.get("frames_total"), "fps": s.get("fps"),
        "iou_mean": (s.get("iou") or {}).get("mean"),
        "keypoint_px_median": (s.get("keypoint_px") or {}).get("median"),
        "height_m": (prepared.get("lengths") or {}).get("height_m"),
        "girth": (prepared.get("girth") or {}).get("girth"),
        "lost_frames": len(s.get("lost_frames") or []) if s else None,
        "wall_s": round(wall_s, 3), "kept": kept, "run_folder": out, "error": s.get("error", ""),
    }  # fmt: skip
