"""The OpenSim step of a run (``[run] opensim``): checked before the tracking, run after it."""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from twistcap.body.model import BodyModel
from twistcap.run.folder import OPENSIM_DIR, RunFolder
from twistcap.run.options import RunOptions


def check_opensim_files(run: RunOptions) -> None:
    """Before anything runs: OpenSim loads the run's model and its marker set names virtual
    markers (errors name the file or list the markers)."""
    from twistcap.export.opensim_ik import check_files

    check_files(*_opensim_files(run))


def check_opensim(model: BodyModel, run: RunOptions) -> None:
    """Before the tracking: ``model`` (the exported body) has every marker of the marker set."""
    from twistcap.export.opensim_ik import marker_names
    from twistcap.export.virtual_markers import virtual_markers

    virtual_markers(model, marker_names(_opensim_files(run)[1]))


def _opensim_files(run: RunOptions) -> tuple[Path, Path]:
    """The OpenSim model and marker set a run uses (the bundled ones by default)."""
    from twistcap.export.opensim_ik import MARKER_SET, MODEL

    return (Path(run.opensim_model) if run.opensim_model else MODEL,
            Path(run.opensim_markers) if run.opensim_markers else MARKER_SET)  # fmt: skip


def write_opensim(folder: RunFolder, run: RunOptions, summary: dict[str, Any]) -> None:
    """``opensim/`` and its marker errors in the summary; a failure of OpenSim's tools is said
    in the summary, not raised (the tracking is done and kept)."""
    from twistcap.export.opensim_ik import OpenSimError, run_opensim

    t0 = time.perf_counter()
    frames, step = folder.input_clock()
    model_file, marker_set = _opensim_files(run)
    try:
        err = run_opensim(
            folder.path / OPENSIM_DIR, folder.export_model,
            folder.export_poses(), frames, folder.fps,
            mass_kg=run.subject_mass_kg, model_file=model_file, marker_set=marker_set,
            input_fps=folder.fps * step,
        )  # fmt: skip
        summary["opensim"] = {
            "marker_rms_mm": {"median": 1000 * float(np.median(err["rms_m"])),
                              "max": 1000 * float(np.max(err["rms_m"]))},
            "marker_max_mm": 1000 * float(np.max(err["max_m"])),
        }  # fmt: skip
    except (OpenSimError, RuntimeError, OSError) as e:  # OpenSim's tools: RuntimeError
        summary["opensim_skipped"] = f"{type(e).__name__}: {e}"
        print(f"warning: the OpenSim step did not finish ({summary['opensim_skipped']}); the "
              "tracking is kept", file=sys.stderr)  # fmt: skip
    summary.setdefault("timings", {})["opensim_s_this_session"] = time.perf_counter() - t0
