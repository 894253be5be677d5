"""``twistcap track CONFIG.toml``: a recording tracked into a run folder. The configuration's
inputs are opened (:mod:`twistcap.app.inputs`), prepared (:func:`twistcap.prepare.prepare`)
and tracked (:func:`twistcap.app.session.track_prepared`)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

from twistcap.app.inputs import (
    close_source,
    ground_truth,
    open_body,
    open_calibration,
    open_source,
    start_pose,
)
from twistcap.app.session import PREPARED, begin, say_on_stderr, track_prepared
from twistcap.app.subject import choose_in_recording
from twistcap.config import ConfigError, TrackConfig
from twistcap.prepare import PreparationError, prepare
from twistcap.prepare.options import frames_needed
from twistcap.run.tracking import Display
from twistcap.sources.base import FirstFrames, FrameSource


def trial(cfg: TrackConfig, frames: int | None) -> TrackConfig:
    """``cfg`` cut to at most ``frames`` frames of its range (a trial run; a later resume with
    more frames extends it)."""
    if frames is None:
        return cfg
    if frames < 1:
        raise ConfigError(f"--frames must be at least 1, got {frames}")
    inp = cfg.input
    end = inp.first + frames * inp.stride
    return replace(cfg, input=replace(inp, end=end if not inp.end else min(inp.end, end)))


def run_track(
    cfg: TrackConfig,
    out: Path,
    where: str,
    resume: bool = False,
    progress: bool = True,
    label: str = "",
) -> dict[str, Any]:
    """Track what ``cfg`` (read from ``where``) describes into the run folder ``out``; returns
    the run's summary. ``label`` names the run in its figures (default: the model and the
    configuration file's name)."""
    rig, findings = open_calibration(cfg, where)
    body = open_body(cfg)  # before begin(), which may clear an earlier run's preparation
    resuming = begin(out, cfg, resume, [out])
    need = frames_needed(cfg.preparation, cfg.input.has_keypoints, cfg.initial_pose.pose == "auto")
    choice = choose_in_recording(cfg, rig, out, where, need, progress, resuming)
    source = open_source(cfg, rig, out, where, need, choice and choice.others)
    try:  # the videos and the detectors are closed however the run ends
        try:
            prepared = prepare(body, rig, source, start_pose(cfg, body), cfg.preparation,
                               cfg.tracking, out / PREPARED, say_on_stderr(progress))  # fmt: skip
        except PreparationError as e:
            raise ConfigError(f"{where}: [preparation] {e}") from None
        tracked = _tracked_frames(cfg, source)
        described = {"source": where, "calibration_findings": findings,
                     "frame_range": [cfg.input.first, cfg.input.end or None],
                     **(choice.described if choice else {})}  # fmt: skip
        summary = track_prepared(
            cfg.model.kind, prepared, tracked, out, cfg.input.fps / cfg.input.stride,
            cfg.tracking, cfg.run, truth=ground_truth(cfg, prepared.body, tracked),
            resume=resuming, described=described,
            label=label or f"{cfg.model.kind} {Path(where).stem}",
            display=Display(progress, whole_frames=cfg.input.kind != "masks"),
        )  # fmt: skip
    finally:
        close_source(source)
    return summary


def _tracked_frames(cfg: TrackConfig, source: FrameSource) -> FrameSource:
    """The frames of ``source`` in the configuration's range (the source may hold more, for the
    preparation)."""
    if not cfg.input.end:
        return source
    n = sum(1 for k in getattr(source, "frames", range(len(source))) if k < cfg.input.end)
    return source if n == len(source) else FirstFrames(source, n)
