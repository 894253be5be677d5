"""Write docs/results.md and the README's "results at a glance" table from the files the
measuring commands leave, and copy the figures the docs show from them into docs/figures
(``make results`` runs the commands first):

* ``twistcap-out/demo/summary.json`` (``twistcap demo``),
* ``twistcap-out/pose2sim/`` (``twistcap track examples/pose2sim-demo/track.toml``),
* ``twistcap-out/convergence/`` (``twistcap experiment convergence``),
* ``twistcap-out/grid/`` (``twistcap experiment grid``: its figures),
* ``twistcap-out/bench.json`` (``make bench``).

Every table names the commit its file was measured at (``+changes``: with uncommitted changes)
and the machine. Figures are never typed into the pages by hand. Run from the repository root:
``python tools/results_page.py``.
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path
from typing import Any

OUT = Path("twistcap-out")
PAGE = Path("docs/results.md")
README = Path("README.md")
START, END = "<!-- results:start -->", "<!-- results:end -->"


def _load(path: Path) -> dict[str, Any] | None:
    return json.loads(path.read_text()) if path.exists() else None


def _f(v: Any, spec: str = ".1f") -> str:
    return "–" if v is None else format(v, spec)


def _measured(d: dict[str, Any], command: str) -> str:
    v = d.get("versions") or {}
    machine = v.get("platform", "?").split("-with-")[0]
    return (f"`{command}`, commit `{v.get('commit') or 'unknown'}`, Python {v.get('python')}, "
            f"numpy {v.get('numpy')}, {machine}.")  # fmt: skip


DEMO_HEAD = (
    "| model | motion | frames | MPJPE mm | worst joint mm (frame, joint) | frames over 100 mm "
    "| iterations per frame | frames/s | IoU |"
)


def demo_section(d: dict[str, Any]) -> list[str]:
    out = ["## The synthetic studio (`make demo`)", "", _measured(d, "twistcap demo"), "",
           DEMO_HEAD, "|---|---|---:|---:|---|---:|---:|---:|---:|"]  # fmt: skip
    for model, run in d["runs"].items():
        for motion, r in run["motions"].items():
            worst = r.get("worst") or {}
            out.append(
                f"| {model} | {motion} | {r['frames']} | {_f(r.get('mpjpe_mm'), '.2f')} | "
                f"{_f(r.get('max_joint_error_mm'))} ({worst.get('frame')}, {worst.get('joint')}) "
                f"| {len(r.get('frames_over_100mm', []))} | {_f(r.get('mean_iterations'))} | "
                f"{_f(r.get('fps'), '.2f')} | {_f((r.get('iou') or {}).get('mean'), '.3f')} |"
            )
    return out + [""]


def recording_section(d: dict[str, Any]) -> list[str]:
    tri, kp, iou = d.get("triangulation_px") or {}, d.get("keypoint_px") or {}, d["iou"]
    prepared = d.get("prepared") or {}
    lengths, girth = prepared.get("lengths") or {}, prepared.get("girth") or {}
    turns = (prepared.get("cameras") or {}).get("turns_deg") or {}
    offset = prepared.get("contour_offset") or {}
    per_cam = ", ".join(f"{c} {_f(v)}" for c, v in (tri.get("per_camera_median") or {}).items())
    return [
        "## The lab recording (`examples/pose2sim-demo`)", "",
        _measured(d, "twistcap track examples/pose2sim-demo/track.toml"), "",
        "| frames | IoU mean / lowest | keypoints px median / mean | triangulation px median "
        "(per camera) | frames/s |", "|---:|---|---|---|---:|",
        f"| {d['frames']} | {_f(iou['mean'], '.3f')} / {_f(iou['min'], '.3f')} | "
        f"{_f(kp.get('median'))} / {_f(kp.get('mean'))} | {_f(tri.get('median'))} ({per_cam}) | "
        f"{_f(d.get('fps'), '.2f')} |", "",
        f"Prepared: height {_f(lengths.get('height_m'), '.3f')} m (lengths from "
        f"{lengths.get('from')}), girth {girth.get('girth')}, cameras turned by "
        f"{', '.join(f'{c} {v:.2f}°' for c, v in turns.items()) or 'nothing'}, contour offset "
        f"{_offset(offset)}.",
        "",
    ]  # fmt: skip


def _offset(offset: dict[str, Any]) -> str:
    if offset.get("settled"):
        return f"settled at {_f(offset.get('offset_px'), '+.2f')} px"
    seen = ", ".join(_f(x, "+.2f") for x in offset.get("rounds_px", []))
    return f"not settled (rounds {seen} px): the contours as segmented"


def convergence_section(d: dict[str, Any]) -> list[str]:
    out = ["## The paper's convergence experiment (Fig. 5b, 6)", "",
           _measured(d, "twistcap experiment convergence"), "",
           "| model | iterations | converged | error decreasing at every iteration | final error m |",
           "|---|---:|---|---|---:|"]  # fmt: skip
    for name, m in d["models"].items():
        out.append(f"| {name} | {m['iterations']} | {m['converged']} | {m['monotonic']} | "
                   f"{m['errors'][-1]:.2e} |")  # fmt: skip
    return out + [""]


def bench_section(d: dict[str, Any]) -> list[str]:
    out = ["## Benchmarks (`make bench`)", "", _measured(d, "make bench"), "",
           "| benchmark | best | median | baseline (same run) | goal | note |",
           "|---|---:|---:|---:|---|---|"]  # fmt: skip

    def t(s: float | None) -> str:
        if s is None:
            return "–"
        return f"{s * 1e6:.1f} µs" if s < 1e-3 else f"{s * 1e3:.2f} ms" if s < 1 else f"{s:.2f} s"

    for r in d["results"]:
        out.append(f"| {r['name']} | {t(r['best_s'])} | {t(r['median_s'])} | "
                   f"{t(r.get('baseline_s'))} | {r.get('goal', '')} | {r.get('note', '')} |")  # fmt: skip
    return out + [""]


def glance(demo: dict | None, rec: dict | None, conv: dict | None) -> list[str]:
    """The README's table: one line per result, with where it comes from."""
    rows = ["| result | figure | measured by |", "|---|---|---|"]
    if demo:
        names = {"ball": "ball joints", "revolute3": "three revolute joints (the paper's baseline)"}
        for model, run in demo["runs"].items():
            rows.append(f"| studio, {names.get(model, model)}: MPJPE (worst joint), frames over "
                        "100 mm | "
                        f"{_f(run['mpjpe_mm'])} mm ({_f(run['max_joint_error_mm'])} mm), "
                        f"{run['frames_over_100mm']} of {run['frames']} | `make demo` |")  # fmt: skip
    if demo and demo.get("wall_s"):
        runs = list(demo["runs"].values())
        frames = sum(run["frames"] for run in runs)
        first = next(iter(runs[0]["motions"].values()))
        shape = (f"{len(runs[0]['motions'])} motions x {len(runs)} models, "
                 f"{len(first['iou']['per_camera_mean'])} cameras")  # fmt: skip
        rows.append(f"| studio: time for {frames} frames tracked ({shape}) with their "
                    f"preparation | {demo['wall_s']:.0f} s | `make demo` |")  # fmt: skip
    if rec:
        wall = (rec.get("timings") or {}).get("wall_s_this_session")
        prep = (rec.get("prepared") or {}).get("seconds")
        cams = len(rec["iou"]["per_camera_mean"])
        rows.append(f"| lab recording, {cams} cameras x {rec['frames']} frames: preparation, "
                    f"tracking (with the segmentation) | {_f(prep, '.0f')} s, {_f(wall, '.0f')} s "
                    "| `twistcap track examples/pose2sim-demo/track.toml` |")  # fmt: skip
        rows.append(f"| lab recording: silhouette IoU, keypoints px (median), triangulation px | "
                    f"{rec['iou']['mean']:.3f}, {_f(rec['keypoint_px']['median'])}, "
                    f"{_f(rec['triangulation_px']['median'])} | `twistcap track "
                    "examples/pose2sim-demo/track.toml` |")  # fmt: skip
    if conv:
        its = {k: m["iterations"] for k, m in conv["models"].items()}
        rows.append(f"| paper, two distant poses: iterations ball / revolute3 | "
                    f"{its.get('ball')} / {its.get('revolute3')} | "
                    "`twistcap experiment convergence` |")  # fmt: skip
    commits = sorted({(x.get("versions") or {}).get("commit") or "unknown"
                      for x in (demo, rec, conv) if x})  # fmt: skip
    return [*rows, "", f"Measured at commit {', '.join(f'`{c}`' for c in commits)}; "
            "[docs/results.md](docs/results.md) has every figure and how it was made."]  # fmt: skip


# docs/figures/<name>: made by a command of make results (the run folder's or experiment's file)
FIGURES = {
    "pose2sim_frame50.jpg": OUT / "pose2sim" / "overlays" / "frame_00050.png",
    "report.jpg": OUT / "pose2sim" / "report_frame50.png",  # tools/screenshot_report.py
    "board_detection.jpg": OUT / "calibration" / "figures" / "cam01_03_int_corners.jpg",
    "error_vs_iterations.png": OUT / "convergence" / "error_vs_iterations.png",
    "revolute_angles.png": OUT / "convergence" / "revolute_angles.png",
    "ball_scaled_axis.png": OUT / "convergence" / "ball_scaled_axis.png",
    "histogram_orthogonal.png": OUT / "grid" / "histogram_orthogonal.png",
    "histogram_non_orthogonal.png": OUT / "grid" / "histogram_non_orthogonal.png",
    "surface_theta3.png": OUT / "grid" / "surface_theta3.png",
}


def copy_figures() -> list[str]:
    """The figures the docs show, from the measuring commands' files (JPEGs at most 1200 px
    wide, to keep the repository small); the names of those missing."""
    import shutil

    import cv2

    missing = []
    for name, source in FIGURES.items():
        target = Path("docs/figures") / name
        if not source.exists():
            missing.append(name)
        elif target.suffix == ".jpg":
            img = cv2.imread(str(source))
            h, w = img.shape[:2]
            width = min(w, 1200)  # made smaller, never larger
            small = cv2.resize(img, (width, round(h * width / w)), interpolation=cv2.INTER_AREA)
            cv2.imwrite(str(target), small, [cv2.IMWRITE_JPEG_QUALITY, 85])
        else:
            shutil.copyfile(source, target)
    return missing


def main() -> int:
    demo = _load(OUT / "demo" / "summary.json")
    rec = _load(OUT / "pose2sim" / "summary.json")
    conv = _load(OUT / "convergence" / "summary.json")
    bench = _load(OUT / "bench.json")
    page = ["# Results", "",
            "Written by `python tools/results_page.py` from the files `make results` makes (do "
            "not edit by hand); each section names the command, the commit and the machine.", ""]  # fmt: skip
    for data, section in ((demo, demo_section), (rec, recording_section),
                          (conv, convergence_section), (bench, bench_section)):  # fmt: skip
        if data is not None:
            page += section(data)
    PAGE.write_text("\n".join(page).rstrip() + "\n")
    text = README.read_text()
    if START in text and END in text:
        block = "\n".join([START, *glance(demo, rec, conv), END])
        README.write_text(re.sub(re.escape(START) + ".*?" + re.escape(END), lambda _: block,
                                 text, flags=re.S))  # fmt: skip
    missing = copy_figures()
    print(f"wrote {PAGE}, the table in {README} and the figures in docs/figures"
          + (f" (not made: {', '.join(missing)})" if missing else ""))  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
