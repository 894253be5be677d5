"""``report.html``: one self-contained page per run folder, to see whether a run worked.

The page holds its JavaScript (three.js, vendored with its licence, and the viewer) and its data
(``motion.glb`` as base64, the joints, cameras and per-frame figures as JSON); only the overlay
stills are beside it, in ``overlays/``, referenced by relative path, so the page opens from
``file://`` with nothing fetched. It is built from the run folder's files alone, so
``twistcap report RUN_DIR`` rebuilds it for any run, also an interrupted one (it shows the
frames that exist and says the run is incomplete). The demo adds ``index.html`` linking its
runs (:func:`write_index`).
"""

from __future__ import annotations

import base64
import html
import json
import re
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from twistcap.export.gltf import GLTF_FROM_OURS
from twistcap.run.clock import run_times_s
from twistcap.run.folder import MOTION_GLB, POSES, REPORT, RUN_FORMAT, SUMMARY
from twistcap.textfiles import atomic_write, json_ready, read_json

Array = NDArray[np.float64]

BACKGROUND = "#eef0f3"  # the 3-D view's background (the browser test looks for other pixels)
FRUSTUM_DEPTH_M = 0.5  # how far the drawn camera frusta reach
FOLD_CHARS = 400  # a summary entry longer than this is folded in the table
SPREAD_KEYS = 12  # an object of the summary with at most this many keys gets a row per key
_WHOLE = {"versions", "prepared"}  # objects shown whole (folded) in the table
_STILL = re.compile(r"frame_(\d+)(_worst)?\.png$")


class ReportError(ValueError):
    """A folder that cannot give a report, with what is wrong and where."""


def _asset(name: str) -> str:
    return (resources.files("twistcap") / "data" / "report" / name).read_text(encoding="utf-8")


def _finite_list(x: np.ndarray, digits: int) -> list:
    """``x`` rounded, NaN as ``None`` (JSON ``null``)."""
    return [None if not np.isfinite(v) else round(float(v), digits) for v in np.ravel(x)]


def _load_run(run_dir: Path) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    if not run_dir.is_dir():
        raise ReportError(f"{run_dir}: not a folder")
    if not (run_dir / SUMMARY).is_file():
        raise ReportError(f"{run_dir}: not a run folder (no {SUMMARY})")
    summary = read_json(run_dir / SUMMARY, "run summary", ReportError)
    if not isinstance(summary, dict) or summary.get("run_format") != RUN_FORMAT:
        found = summary.get("run_format") if isinstance(summary, dict) else None
        raise ReportError(
            f"{run_dir / SUMMARY}: run format {found!r}, this twistcap reads {RUN_FORMAT}"
        )
    if not (run_dir / POSES).is_file():
        raise ReportError(f"{run_dir}: the run has no frames yet (no {POSES})")
    try:
        with np.load(run_dir / POSES) as z:
            arrays = {k: z[k] for k in z.files}
    except Exception as e:  # a truncated or foreign file: say so, whatever numpy raised
        raise ReportError(f"{run_dir / POSES}: cannot be read ({type(e).__name__}: {e})") from None
    needed = {"frame", "index", "joints_world", "export_joint_names", "export_joint_parents",
              "camera_names", "camera_K", "camera_R_cam_world", "camera_t_cam_world",
              "camera_size", "iou", "rounds", "iterations", "residual_px", "fps"}  # fmt: skip
    missing = sorted(needed - set(arrays))
    if missing:
        raise ReportError(f"{run_dir / POSES}: not a twistcap run's poses (missing {missing})")
    return summary, arrays


def _frusta(a: dict[str, np.ndarray]) -> list[dict[str, Any]]:
    """Per camera, its centre and the four image corners at :data:`FRUSTUM_DEPTH_M` (glTF
    axes; distortion left out)."""
    out = []
    for name, K, R, t, (w, h) in zip(a["camera_names"], a["camera_K"], a["camera_R_cam_world"],
                                     a["camera_t_cam_world"], a["camera_size"], strict=True):  # fmt: skip
        pixels = np.array([[0, 0, 1], [w, 0, 1], [w, h, 1], [0, h, 1]], dtype=np.float64)
        corners_cam = FRUSTUM_DEPTH_M * pixels @ np.linalg.inv(K).T
        points = np.vstack([np.zeros(3), corners_cam]) - t
        points_world = points @ R  # R^T (x - t) per row
        out.append({"name": str(name),
                    "points": np.round(points_world @ GLTF_FROM_OURS.T, 4).tolist()})  # fmt: skip
    return out


def _series(a: dict[str, np.ndarray]) -> list[dict[str, Any]]:
    """The per-frame plots: error (or match distance), IoU, keypoints, iterations."""
    cams = [str(c) for c in a["camera_names"]]
    out = []
    if "joint_error_mm" in a:
        e = a["joint_error_mm"]
        out.append({"title": "error against the ground truth", "unit": "mm", "lines": [
            {"name": "MPJPE", "values": _finite_list(np.mean(e, axis=1), 2)},
            {"name": "worst joint", "values": _finite_list(np.max(e, axis=1), 2)}]})  # fmt: skip
    else:
        out.append({"title": "mean silhouette match distance", "unit": "px", "lines": [
            {"name": "match distance", "values": _finite_list(a["residual_px"], 3)}]})  # fmt: skip
    out.append({"title": "silhouette IoU per camera", "unit": "IoU", "lines": [
        {"name": c, "values": _finite_list(a["iou"][:, i], 4)} for i, c in enumerate(cams)]})  # fmt: skip
    if "keypoint_px" in a:
        out.append({"title": "keypoints: mean distance from the model", "unit": "px", "lines": [
            {"name": c, "values": _finite_list(a["keypoint_px"][:, i], 2)}
            for i, c in enumerate(cams)]})  # fmt: skip
    out.append({"title": "iterations per frame", "unit": "count", "lines": [
        {"name": "ICP rounds", "values": a["rounds"].tolist()},
        {"name": "solver iterations", "values": a["iterations"].tolist()}]})  # fmt: skip
    return out


def _stills(run_dir: Path, frames: np.ndarray) -> list[dict[str, Any]]:
    """The overlay stills of frames the run has, by frame, with their relative paths."""
    out = []
    for p in sorted((run_dir / "overlays").glob("frame_*.png")):
        m = _STILL.search(p.name)
        hit = np.flatnonzero(frames == int(m.group(1))) if m else []
        if len(hit):
            out.append({"frame": int(m.group(1)), "index": int(hit[0]),
                        "src": f"overlays/{p.name}"})  # fmt: skip
    return out


_INCOMPLETE = {
    "running": "summary.json still says 'running': the run is going on, or it was killed",
    "interrupted": "the run was interrupted",
    "lost": "the run stopped where it lost the person",
}
_RESUMABLE = {"running", "interrupted"}  # statuses that --resume continues


def _banners(run_dir: Path, summary: dict[str, Any], n_frames: int) -> list[str]:
    status = str(summary.get("status"))
    out = []
    if status != "complete":
        why = _INCOMPLETE.get(status, f"status {status!r}")
        if status == "failed":
            why = f"the run failed: {summary.get('error')}"
        then = " `--resume` continues it." if status in _RESUMABLE else ""
        out.append(f"This run is incomplete ({why}): {n_frames} of {summary.get('frames_total')} "
                   f"frames tracked.{then}")  # fmt: skip
    glb = run_dir / MOTION_GLB
    if not glb.is_file():
        out.append(f"No {MOTION_GLB} (it is written when a run ends): the skeleton only.")
    elif glb.stat().st_mtime < (run_dir / POSES).stat().st_mtime:
        out.append(f"{MOTION_GLB} is older than {POSES} (the run went on after it was written): "
                   "the body shows the frames it holds.")  # fmt: skip
    if summary.get("lost_frames"):
        out.append(f"{len(summary['lost_frames'])} frames were judged lost: "
                   f"{summary['lost_frames'][:20]}")  # fmt: skip
    return out


def _rounded(value: Any) -> Any:
    """``value`` with every float to 4 significant digits, for reading."""
    if isinstance(value, float):
        return float(f"{value:.4g}")
    if isinstance(value, dict):
        return {k: _rounded(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_rounded(v) for v in value]
    return value


def _cell(value: Any) -> str:
    if isinstance(value, list) and len(value) > 12:
        return f"{len(value)} items: {json.dumps(_rounded(value[:12]))} …"
    return value if isinstance(value, str) else json.dumps(_rounded(value))


def _folded(text: str) -> str:
    body = f"<pre>{html.escape(text)}</pre>"
    if len(text) <= FOLD_CHARS:
        return body
    return f"<details><summary>{len(text)} characters</summary>{body}</details>"


def summary_table(summary: dict[str, Any]) -> str:
    """The summary's entries as an HTML table, small objects one row per key; a long entry
    (the preparation's record, a per-frame record) folded."""
    rows = []
    for key, value in summary.items():
        if isinstance(value, dict) and len(value) <= SPREAD_KEYS and key not in _WHOLE:
            rows += [(f"{key}.{k}", _cell(v)) for k, v in value.items()]
        else:
            rows.append((key, _cell(value)))
    body = "\n".join(f"<tr><th>{html.escape(k)}</th><td>{_folded(v)}</td></tr>" for k, v in rows)
    return f"<table>\n{body}\n</table>"


def report_data(run_dir: Path, summary: dict[str, Any], a: dict[str, np.ndarray]) -> dict:
    """What the viewer reads (see ``viewer.js``): frames, times, joints and cameras in glTF
    axes, the per-frame series, the stills and ``motion.glb`` as base64."""
    joints = a["joints_world"] @ GLTF_FROM_OURS.T
    frames = a["frame"]
    glb = run_dir / MOTION_GLB
    return {
        "label": summary.get("label", ""),
        "background": BACKGROUND,
        "frames": frames.tolist(),
        "times": np.round(run_times_s(a["index"], float(a["fps"])), 6).tolist(),
        "fps": float(a["fps"]),
        "joint_names": [str(n) for n in a["export_joint_names"]],
        "parents": a["export_joint_parents"].tolist(),
        "joints": _finite_list(joints, 4),
        "look_at": np.round(np.nanmean(joints[0], axis=0), 4).tolist(),
        "cameras": _frusta(a),
        "series": _series(a),
        "stills": _stills(run_dir, frames),
        "glb": base64.b64encode(glb.read_bytes()).decode() if glb.is_file() else None,
    }


def _page(title: str, parts: dict[str, str]) -> str:
    parts = {"TITLE": html.escape(title), **parts}
    return re.sub(r"@@([A-Z]+)@@", lambda m: parts[m.group(1)], _asset("report.html"))


def write_report(run_dir: str | Path) -> Path:
    """Write ``run_dir/report.html`` from the run folder's files; returns its path. Raises
    :class:`ReportError` for a folder that is not a run folder or has no frames."""
    run_dir = Path(run_dir)
    summary, a = _load_run(run_dir)
    data = report_data(run_dir, summary, a)
    banners = _banners(run_dir, summary, len(data["frames"]))
    still = ('<img id="still" alt="overlay"><div id="still-label" class="note"></div>'
             if data["stills"] else
             '<div class="note">No overlay stills in this run.</div><img id="still" hidden>'
             '<div id="still-label" hidden></div>')  # fmt: skip
    text = _page(f"twistcap run {summary.get('label') or run_dir.name}", {
        "BACKGROUND": BACKGROUND,
        "BANNERS": "\n".join(f'<div class="banner">{html.escape(b)}</div>' for b in banners),
        "STILL": still,
        "TABLE": summary_table(summary),
        # JSON inside <script>: "</" would end the element
        "DATA": json.dumps(json_ready(data), separators=(",", ":")).replace("</", "<\\/"),
        "THREE": _asset("three.min.js"),
        "VIEWER": _asset("viewer.js"),
    })  # fmt: skip
    out = run_dir / REPORT
    atomic_write(out, lambda p: p.write_text(text, encoding="utf-8"))
    return out


def write_index(out_dir: str | Path, runs: dict[str, dict[str, Any]]) -> Path:
    """``out_dir/index.html``: one row per run (its folder relative to ``out_dir`` → its
    summary) with its main figures and a link to its report where it has one."""
    out_dir = Path(out_dir)
    keys = ("status", "frames", "fps", "mpjpe_mm", "max_joint_error_mm", "frames_over_100mm")
    head = "".join(f"<th>{k}</th>" for k in ("run", *keys, "IoU"))
    rows = []
    for rel, s in runs.items():
        has_report = (out_dir / rel / REPORT).is_file()
        cells = [f'<a href="{html.escape(rel)}/{REPORT}">{html.escape(rel)}</a>' if has_report
                 else html.escape(rel)]  # fmt: skip
        cells += [html.escape(_cell(s.get(k))) for k in keys]
        cells.append(html.escape(_cell((s.get("iou") or {}).get("mean"))))
        rows.append("<tr>" + "".join(f"<td>{c}</td>" for c in cells) + "</tr>")
    text = (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8"><title>twistcap runs'
        "</title><style>body{font-family:system-ui,sans-serif}td,th{border:1px solid #ddd;"
        "padding:3px 8px}table{border-collapse:collapse}</style></head><body><h1>twistcap runs"
        f"</h1><table><tr>{head}</tr>\n" + "\n".join(rows) + "\n</table></body></html>\n"
    )
    out = out_dir / "index.html"
    atomic_write(out, lambda p: p.write_text(text, encoding="utf-8"))
    return out
