"""``twistcap demo`` and ``twistcap track``: their flags come from the configuration's fields
(:mod:`twistcap.config.flags`); each builds its configuration and calls the app."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

# below this mean silhouette IoU a run is reported as a poor fit
POOR_IOU = 0.5
DEMO_SECTIONS = ("studio", "preparation", "tracking", "run")
TRACK_SECTIONS = ("preparation", "tracking", "run")


def cmd_demo(args: argparse.Namespace) -> int:
    from twistcap.app.demo import run_demo, summary_table
    from twistcap.config import DemoConfig
    from twistcap.config.flags import apply_flags

    cfg = apply_flags(DemoConfig(), args)
    if 0 < cfg.studio.cameras < 3:
        print(f"warning: {cfg.studio.cameras} camera(s): silhouettes from so few views leave "
              "the depth of the body poorly determined", file=sys.stderr)  # fmt: skip
    t0 = time.perf_counter()
    out = Path(args.out)
    summary = run_demo(cfg, out, resume=args.resume, progress=not args.quiet)
    print(summary_table(summary))
    for model, run in summary["runs"].items():
        for motion, per in run.get("motions", {}).items():
            blind = per.get("frames_without_views") or []
            if blind:
                print(f"warning: {model} / {motion}: {len(blind)} of {per.get('frames')} frames "
                      "had no usable view in any camera and kept the previous pose (see "
                      "cameras_sat_out in its summary.json)", file=sys.stderr)  # fmt: skip
    print(f"wrote {out / 'summary.json'} and the run folders in {out} "
          f"({time.perf_counter() - t0:.0f} s)")  # fmt: skip
    return 0


def cmd_track(args: argparse.Namespace) -> int:
    from twistcap.app.track import run_track, trial
    from twistcap.config import load_config
    from twistcap.config.flags import apply_flags

    cfg = trial(apply_flags(load_config(args.config), args), args.frames)
    summary = run_track(cfg, Path(args.out), args.config, resume=args.resume,
                        progress=not args.quiet)  # fmt: skip
    keys = ("status", "frames", "mean_iterations", "fps", "mpjpe_mm", "max_joint_error_mm")
    for k in keys:
        if summary.get(k) is not None:
            v = summary[k]
            print(f"{k:>20}: {v:.3f}" if isinstance(v, float) else f"{k:>20}: {v}")
    iou = summary.get("iou", {})
    if iou.get("mean") is not None:
        print(f"{'IoU mean / min':>20}: {iou['mean']:.3f} / {iou['min']:.3f}")
    kp = summary.get("keypoint_px")
    if kp and kp.get("median") is not None:
        print(f"{'keypoints px':>20}: median {kp['median']:.1f}, mean {kp['mean']:.1f}")
    tri = summary.get("triangulation_px")
    if tri and tri.get("median") is not None:
        cams = ", ".join(
            f"{c} {v:.1f}" for c, v in tri["per_camera_median"].items() if v is not None
        )
        print(f"{'triangulation px':>20}: median {tri['median']:.1f} ({cams})")
    _warn_missing_views(summary)
    _warn_other_views(summary)
    _warn_findings(summary)
    print(f"wrote the run folder {args.out}")
    return 0


def _warn_findings(summary: dict) -> None:
    """Say on the terminal what summary.json records about the calibration, the subject fit
    and a poor fit, which would otherwise go unseen."""
    for finding in summary.get("calibration_findings") or []:
        print(f"calibration: {finding}", file=sys.stderr)
    lengths = (summary.get("prepared") or {}).get("lengths") or {}
    for note in lengths.get("notes") or []:
        print(f"lengths fit: {note}", file=sys.stderr)
    iou = (summary.get("iou") or {}).get("mean")
    if iou is not None and iou < POOR_IOU:
        print(f"warning: the model covers the silhouettes poorly (mean IoU {iou:.2f}, below "
              f"{POOR_IOU}): check the first pose, the calibration and the masks",
              file=sys.stderr)  # fmt: skip


def _warn_missing_views(summary: dict) -> None:
    """Say on the terminal when frames were tracked without a view, or cameras sat out (the
    summary holds the details)."""
    frames = summary.get("frames") or 0
    blind = summary.get("frames_without_views") or []
    if blind:
        which = ", ".join(str(k) for k in blind[:10]) + (", ..." if len(blind) > 10 else "")
        print(f"warning: {len(blind)} of {frames} frames had no usable view in any camera and "
              f"kept the previous pose (frames {which}); see cameras_sat_out in summary.json",
              file=sys.stderr)  # fmt: skip
    per_camera: dict[str, int] = {}  # frames in which a camera sat out while others took part
    blind_set = {str(k) for k in blind}
    for frame, notes in (summary.get("cameras_sat_out") or {}).items():
        if frame not in blind_set:
            for cam in notes:
                if cam != "fit":  # the frame's own note, not a camera
                    per_camera[cam] = per_camera.get(cam, 0) + 1
    if per_camera:
        cams = ", ".join(f"{c} {n}" for c, n in sorted(per_camera.items()))
        print(f"warning: cameras sat out some frames (frames per camera: {cams}); see "
              "cameras_sat_out in summary.json", file=sys.stderr)  # fmt: skip


def _warn_other_views(summary: dict) -> None:
    """Say on the terminal which cameras saw someone other than the subject, and which are far
    from the other cameras over the run."""
    for cam, frames in (summary.get("views_not_the_subject") or {}).items():
        print(f"warning: camera {cam!r} saw someone other than the subject in {len(frames)} "
              f"frames ({frame_ranges(frames)}) and sat them out; see subject_iou_{cam} in "
              "diagnostics.csv", file=sys.stderr)  # fmt: skip
    for cam, why in (summary.get("cameras_far_from_the_others") or {}).items():
        print(f"warning: camera {cam!r} is far from the other cameras over the run ({why}): "
              "check its view for another person, its segmentation and its calibration",
              file=sys.stderr)  # fmt: skip


def frame_ranges(frames: list[int]) -> str:
    """``[3, 4, 5, 9]`` as ``"3-5, 9"``."""
    runs: list[list[int]] = []
    for f in frames:
        if runs and f == runs[-1][-1] + 1:
            runs[-1].append(f)
        else:
            runs.append([f])
    return ", ".join(str(r[0]) if len(r) == 1 else f"{r[0]}-{r[-1]}" for r in runs)


def cmd_report(args: argparse.Namespace) -> int:
    from twistcap.run.report import write_report

    print(write_report(args.run_dir))
    return 0


def cmd_batch(args: argparse.Namespace) -> int:
    from pathlib import Path

    from twistcap.app.batch import run_batch
    from twistcap.app.trials import RESULTS_DIR

    if args.workers is not None and args.workers < 1:
        raise ValueError(f"--workers must be at least 1, got {args.workers}")
    if args.workers is not None and args.scheduler:
        raise ValueError("--workers sizes a local cluster; a running cluster (--scheduler) has "
                         "its own workers")  # fmt: skip
    rows = run_batch(Path(args.session), Path(args.out) if args.out else None, args.scheduler,
                     args.workers, args.resume, [t for t in args.only.split(",") if t],
                     progress=not args.quiet)  # fmt: skip
    width = max(len(r["trial"]) for r in rows)
    for r in rows:
        iou = r["iou_mean"] if r["iou_mean"] is not None else float("nan")
        kept = " (kept from the last batch)" if r["kept"] else ""
        what = (
            r["error"] if r["status"] == "failed" else f"{r['frames']} frames, IoU {iou:.3f}{kept}"
        )
        print(f"{r['trial']:{width}s}  {r['status']:10s}  {what}")
    failed = sum(1 for r in rows if r["status"] == "failed")
    out = Path(args.out) if args.out else Path(args.session) / RESULTS_DIR
    print(f"wrote {out}/session.csv ({len(rows) - failed} trials tracked, {failed} failed)")
    return 1 if failed else 0


def add_run_commands(sub: Any) -> None:
    from twistcap.config import DemoConfig, TrackConfig
    from twistcap.config.flags import add_flags

    demo = sub.add_parser(
        "demo",
        help="render the default human in the synthetic studio and track it (main job)",
        description="The synthetic studio end to end: the default human moved by a real CMU "
        "clip (retargeted) and by generated fast arm rotations, rendered as silhouettes in the "
        "camera ring, prepared and tracked as twistcap track does, with ball joints and with "
        "three revolute joints. Writes DIR/summary.json and one run folder per model and motion "
        "(DIR/<model>/<motion>/). Every option is described in docs/configuration.md.",
    )
    demo.add_argument(
        "--out", default="twistcap-out/demo", help="output folder (default: %(default)s)"
    )
    demo.add_argument("--resume", action="store_true", help="continue an interrupted demo")
    demo.add_argument("--quiet", action="store_true", help="no progress bars")
    add_flags(demo, DemoConfig, DEMO_SECTIONS)
    demo.set_defaults(func=cmd_demo)
    track = sub.add_parser(
        "track",
        help="track a person in your own silhouettes or videos (a TOML config)",
        description="Track the recording a TOML configuration describes (twistcap config init "
        "writes a starter; examples/studio/track.toml and examples/pose2sim-demo/track.toml run "
        "as they are) into a run folder. Flags override the file's [preparation], [tracking] "
        "and [run]; docs/configuration.md describes every option.",
    )
    track.add_argument("config", help="the TOML configuration")
    track.add_argument("--out", required=True, help="the run folder to write")
    track.add_argument("--resume", action="store_true", help="continue an interrupted run")
    track.add_argument("--quiet", action="store_true", help="no progress bar")
    track.add_argument("--frames", type=int, default=None, metavar="N",
                       help="track at most the first N frames of the range (a trial; --resume "
                       "without it, or with a larger N, goes on)")  # fmt: skip
    add_flags(track, TrackConfig, TRACK_SECTIONS, overrides_file=True)
    track.set_defaults(func=cmd_track)
    report = sub.add_parser(
        "report",
        help="(re)build a run folder's report.html, the page to look at a run in a browser",
        description="Write RUN_DIR/report.html from the run folder's files: the tracked body "
        "(motion.glb) and its skeleton in 3-D with the cameras, the overlay stills, the "
        "per-frame plots and the summary, in one file that opens from disk in a browser. "
        "Works on an interrupted run too (it shows the frames there are).",
    )
    report.add_argument("run_dir", metavar="RUN_DIR", help="a run folder of twistcap track or demo")
    report.set_defaults(func=cmd_report)
    _add_batch(sub)


def _add_batch(sub: Any) -> None:
    batch = sub.add_parser(
        "batch",
        help="track every trial of a session folder, on this machine or a Dask cluster",
        description="A session folder holds session.toml (any configuration key), "
        "calibration/ (the calibration, when session.toml names none) and one folder per "
        "trial with its inputs and an optional trial.toml overriding session.toml. Each trial "
        "is tracked into SESSION_DIR/results/<trial>/ as twistcap track would, one Dask task "
        "per trial; then results/session.csv and results/index.html. Needs the batch extra.",
    )
    batch.add_argument("session", metavar="SESSION_DIR", help="the session folder")
    batch.add_argument("--out", default=None, help="the results folder (default: "
                       "SESSION_DIR/results)")  # fmt: skip
    batch.add_argument("--scheduler", default=None, metavar="ADDRESS",
                       help="a running Dask scheduler, e.g. tcp://host:8786 (default: a local "
                       "cluster)")  # fmt: skip
    batch.add_argument("--workers", type=int, default=None, metavar="N",
                       help="local cluster: worker processes (default: one per core)")  # fmt: skip
    batch.add_argument("--resume", action="store_true",
                       help="keep the complete trials and resume the others")  # fmt: skip
    batch.add_argument("--only", default="", metavar="TRIAL,...", help="only these trials")
    batch.add_argument("--quiet", action="store_true", help="no progress lines")
    batch.set_defaults(func=cmd_batch)
