"""The calibration methods against their references: intrinsics from the Pose2Sim demo's real
checkerboard images against the Qualisys file; camera poses from a board drawn into the
studio's images and from marked scene points, against the studio's true poses, as the noise on
the corners or the marks grows; and camera poses from the person on the example recording
against the Qualisys file. Writes ``docs/calibration-results.md`` (with the commit it measured)
and prints it.

    .venv/bin/python tools/calibration_table.py [--person-frames 100]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

from twistcap.app.calibrate import recording_keypoints, triangulation_px
from twistcap.calibration import load_calibration
from twistcap.calibration.board import parse_board
from twistcap.calibration.board_poses import board_extrinsics
from twistcap.calibration.board_views import read_board_views
from twistcap.calibration.check import fit_to_video_sizes
from twistcap.calibration.compare import similarity_errors
from twistcap.calibration.extrinsics import ScenePoints, scene_point_extrinsics
from twistcap.calibration.intrinsics import calibrate_intrinsics
from twistcap.calibration.person import person_extrinsics
from twistcap.camera import CameraRig, studio_ring
from twistcap.provenance import versions
from twistcap.synth.boards import board_positions, write_board_views

ROOT = Path(__file__).parents[1]
PAGE = ROOT / "docs" / "calibration-results.md"
DEMO = ROOT / "examples" / "pose2sim-demo"
IMAGES = ROOT / "tests" / "data" / "pose2sim-calibration" / "intrinsics"
BOARDS = ("checkerboard:5x8:100mm", "charuco:6x9:100mm:75mm")
NOISES_PX = (0.0, 0.5, 1.0, 2.0)
DRAWS = 3
HEIGHT_M = 1.64  # the example recording's subject


def _errors(got: CameraRig, truth: CameraRig) -> tuple[float, float, float, float]:
    """Mean and max over cameras of the rotation (deg) and centre (mm) errors, no similarity
    (the board and the points fix the world)."""
    rot = [np.degrees(np.arccos(np.clip((np.trace(g.R_cam_world @ t.R_cam_world.T) - 1) / 2,
                                        -1, 1))) for g, t in zip(got, truth, strict=True)]  # fmt: skip
    centre = [1000 * np.linalg.norm(g.centre_world - t.centre_world)
              for g, t in zip(got, truth, strict=True)]  # fmt: skip
    return float(np.mean(rot)), float(np.max(rot)), float(np.mean(centre)), float(np.max(centre))


def intrinsics_rows() -> list[str]:
    qualisys = load_calibration(DEMO / "Calib.qca.txt")
    rows = ["| camera | views used | f error (fx, fy) | principal point off | reprojection RMS |",
            "|---|---|---|---|---|"]  # fmt: skip
    for cam in qualisys.names:
        got = calibrate_intrinsics(parse_board("checkerboard:4x7:60mm"),
                                   sorted((IMAGES / f"int_{cam}_img").glob("*.jpg")))  # fmt: skip
        ref = qualisys[cam].K
        f = 100 * (np.array([got.K[0, 0], got.K[1, 1]]) / ref[[0, 1], [0, 1]] - 1)
        c = np.hypot(*(got.K[:2, 2] - ref[:2, 2]))
        rows.append(f"| {cam} | {len(got.view_rms_px)} of 7 | {f[0]:+.2f} %, {f[1]:+.2f} % | "
                    f"{c:.0f} px | {got.rms_px:.2f} px |")  # fmt: skip
    return rows


def board_rows(rig: CameraRig) -> list[str]:
    rows = [
        "| board | corner noise added | rotation mean / max | centre mean / max |",
        "|---|---|---|---|",
    ]
    for spec in BOARDS:
        board = parse_board(spec)
        with tempfile.TemporaryDirectory() as tmp:
            write_board_views(Path(tmp), rig, board, board_positions(12, np.random.default_rng(0)))
            views = read_board_views(tmp, rig.names, board)
        for noise in NOISES_PX:
            errs = []
            for seed in range(DRAWS if noise else 1):
                rng = np.random.default_rng(seed)
                obs = {k: (px + rng.normal(0, noise, px.shape), ids)
                       for k, (px, ids) in views.observations.items()}  # fmt: skip
                errs.append(_errors(board_extrinsics(rig.at_origin(), board, obs)[0], rig))
            e = np.mean(errs, axis=0)
            rows.append(f"| `{spec}` | {noise:g} px | {e[0]:.3f} / {e[1]:.3f} deg | "
                        f"{e[2]:.1f} / {e[3]:.1f} mm |")  # fmt: skip
    return rows


def scene_rows(rig: CameraRig) -> list[str]:
    rows = ["| marking noise | rotation mean / max | centre mean / max |", "|---|---|---|"]
    for noise in NOISES_PX[1:]:
        errs = []
        for seed in range(DRAWS):
            rng = np.random.default_rng(seed)
            world = np.c_[rng.uniform(-1.5, 1.5, (16, 2)), rng.choice([0.0, 0.5, 1.0], 16)]
            pixels = {c.name: c.project(world)[0] + rng.normal(0, noise, (16, 2)) for c in rig}
            points = ScenePoints(tuple(f"p{i}" for i in range(16)), world, pixels)
            errs.append(_errors(scene_point_extrinsics(rig.at_origin(), points)[0], rig))
        e = np.mean(errs, axis=0)
        rows.append(f"| {noise:g} px | {e[0]:.3f} / {e[1]:.3f} deg | {e[2]:.1f} / {e[3]:.1f} mm |")
    return rows


def person_rows(frames: int) -> list[str]:
    rig, kps, names, _ = recording_keypoints(DEMO / "track.toml", frames)
    qualisys = fit_to_video_sizes(load_calibration(DEMO / "Calib.qca.txt"),
                                  {c.name: (c.width, c.height) for c in rig})  # fmt: skip
    result = person_extrinsics(rig, kps, names, HEIGHT_M)
    e = similarity_errors(result.rig, qualisys)
    ours, theirs = triangulation_px(result.rig, kps), triangulation_px(qualisys, kps)
    rows = [
        "| camera | rotation | centre | triangulation median, recovered / Qualisys |",
        "|---|---|---|---|",
    ]
    for c, cam in enumerate(rig.names):
        rows.append(f"| {cam} | {e.rotation_deg[c]:.2f} deg | {e.centre_mm[c]:.0f} mm | "
                    f"{ours[cam]:.1f} / {theirs[cam]:.1f} px |")  # fmt: skip
    rows.append(f"| all | | scale {e.scale:.3f} | {ours['all']:.2f} / {theirs['all']:.2f} px |")
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--person-frames", type=int, default=100,
                    help="frames of the recording for the person method (default: 100)")  # fmt: skip
    args = ap.parse_args(argv)
    rig = studio_ring(8)
    commit = versions().get("commit", "unknown")
    lines = [
        "# Calibration results", "",
        f"Measured at commit `{commit}` by `.venv/bin/python tools/calibration_table.py "
        f"--person-frames {args.person_frames}` (the method is in [calibration.md](calibration.md)).",
        "", "## Intrinsics from the Pose2Sim demo's checkerboard images",
        "", "Seven images per camera of a 4 x 7 checkerboard, 60 mm squares, against the Qualisys "
        "file of the same cameras.", "", *intrinsics_rows(),
        "", "## Camera poses from a board, in the studio",
        "", "The board drawn into the eight studio cameras' images (1000 x 1000, f = 1400 px, "
        "4.5 m away) at 12 positions, the first lying on the floor; the corners found, then "
        f"Gaussian noise added to them (mean over {DRAWS} draws); errors against the true poses, "
        "in the board's world.", "", *board_rows(rig),
        "", "## Camera poses from scene points, in the studio",
        "", "16 points on the floor and up to 1 m above it, their true projections plus Gaussian "
        f"noise (mean over {DRAWS} draws).", "", *scene_rows(rig),
        "", "## Camera poses from the person, on the example recording",
        "", f"The first {args.person_frames} frames' MediaPipe keypoints, the Qualisys file's "
        f"intrinsics only, the subject's height {HEIGHT_M} m; errors after the similarity the "
        "gauge leaves free; the triangulation check over the same frames.", "",
        *person_rows(args.person_frames), "",
    ]  # fmt: skip
    text = "\n".join(lines)
    PAGE.write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
