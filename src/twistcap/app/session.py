"""What ``twistcap track`` and ``twistcap demo`` share around the preparation: the output
folder (a new run, or a resumed one whose configuration must be the same), and tracking what was
prepared with either model."""

from __future__ import annotations

import shutil
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

from twistcap.config import RESOLVED, ConfigError, differences, to_dict, to_toml
from twistcap.prepare import Prepared
from twistcap.run.folder import OPENSIM_DIR, POSES, RUN_FILES, RUN_FORMAT
from twistcap.run.opensim_step import check_opensim_files
from twistcap.run.tracking import Display, Exported, RunOptions, run_tracking
from twistcap.sources.base import FrameSource
from twistcap.sources.truth import GroundTruth
from twistcap.textfiles import tomllib
from twistcap.track.icp import IcpOptions

PREPARED = "prepared"  # the preparation's folder inside a run folder


def say_on_stderr(progress: bool) -> Any:
    """The preparation's messages: on the terminal with progress, else only warnings."""

    def say(message: str) -> None:
        if progress or message.startswith("warning"):
            print(message, file=sys.stderr)

    return say


def begin(out: Path, config: Any, resume: bool, runs: list[Path]) -> bool:
    """Make ``out`` ready for a run of ``config`` (its run folders: ``runs``) and write its
    ``config.resolved.toml``; whether the run resumes. ``--resume`` goes on only with the same
    configuration (else ``ConfigError`` listing what differs) and run folders of this run
    format; frames without a resolved configuration beside them are not resumed. A new run
    first removes what an earlier run left in its run folders and the earlier preparation, so
    that nothing of it can be resumed under the new configuration."""
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out}: a file is there; the run folder must be a folder")
    if config.run.opensim:  # a model or marker set OpenSim cannot use, before any work
        check_opensim_files(config.run)
    resolved = out / RESOLVED
    if resume and resolved.exists():
        _check_same(resolved, config)
        for folder in runs:
            _check_format(folder)
        resolved.write_text(to_toml(config))  # options a resume may change are the new ones
        return True
    if resume and any((f / POSES).exists() for f in runs):
        raise ConfigError(
            f"{out}: its frames have no {RESOLVED} beside them (not a run of this twistcap's "
            "run format): start a new run, without --resume"
        )
    for folder in runs:
        for name in (*RUN_FILES, RESOLVED):
            (folder / name).unlink(missing_ok=True)
        shutil.rmtree(folder / OPENSIM_DIR, ignore_errors=True)
    if any((out / PREPARED).rglob("prepared.json")):  # only a preparation of twistcap's
        shutil.rmtree(out / PREPARED)
    out.mkdir(parents=True, exist_ok=True)
    resolved.write_text(to_toml(config))
    return False


def _check_same(resolved: Path, config: Any) -> None:
    try:
        old = tomllib.loads(resolved.read_text())
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise ConfigError(f"{resolved}: cannot be read to resume ({e}); start a new run") from None
    changed = differences(old, to_dict(config), type(config))
    if changed:
        raise ConfigError(
            f"{resolved.parent} was run with another configuration; resume it with the same one, "
            "or start a new run (without --resume). Differences (run -> now): " + "; ".join(changed)
        )


def _check_format(folder: Path) -> None:
    import json

    summary = folder / "summary.json"
    if not summary.exists():
        return  # not begun
    try:
        found = json.loads(summary.read_text()).get("run_format")
    except (OSError, ValueError, AttributeError):
        found = None
    if found != RUN_FORMAT:
        raise ConfigError(
            f"{folder}: a run folder of format {found!r}; this twistcap resumes format "
            f"{RUN_FORMAT}: start a new run"
        )


def track_prepared(
    kind: str,
    prepared: Prepared,
    source: FrameSource,
    out: Path,
    fps: float,
    icp: IcpOptions,
    run: RunOptions,
    *,
    truth: GroundTruth | None,
    resume: bool,
    described: dict[str, Any],
    label: str,
    display: Display,
    config: str = RESOLVED,
) -> dict[str, Any]:
    """Track ``source`` with the prepared body as ``kind`` ("ball" or "revolute3", which
    converts the first pose and exports the ball-joint form) into the run folder ``out``
    (``config``: where its resolved configuration is, from there)."""
    from twistcap.body import three_revolute_variant

    ball = prepared.body
    variant = three_revolute_variant(ball) if kind == "revolute3" else None
    model = variant.model if variant else ball
    initial = variant.from_ball_pose(prepared.start) if variant else prepared.start
    exported = Exported(ball, variant.to_ball_pose) if variant else None
    return run_tracking(
        model, prepared.rig, source, initial, out, fps,
        replace(icp, contour_offset_px=prepared.contour_offset_px), run, exported=exported,
        truth=truth, resume=resume, label=label, display=display,
        described={"config": config, **described, "prepared": prepared.record},
    )  # fmt: skip
