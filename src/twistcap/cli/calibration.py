"""``twistcap calibration``: check and convert calibration files."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

# the calibration formats that can be read (twistcap.calibration.FORMATS; kept here so that the
# parser does not import the calibration readers)
FORMAT_NAMES = ("easymocap", "opencv-json", "qualisys", "toml")


def _pairs(items: list[str], what: str) -> dict[str, str]:
    out = {}
    for it in items:
        name, sep, value = it.partition("=")
        if not sep or not name or not value:
            raise ValueError(f"{what} must be given as NAME=VALUE, got {it!r}")
        out[name] = value
    return out


def cmd_calibration_check(args: argparse.Namespace) -> int:
    import cv2

    from twistcap.calibration import load_calibration
    from twistcap.calibration.check import check_rig

    _board_and_views(args)
    sizes: dict[str, tuple[int, int]] = {}
    for name, size in _pairs(args.size, "--size").items():
        try:
            w, h = (int(v) for v in size.lower().split("x"))
        except ValueError:
            raise ValueError(f"--size {name}={size}: expected WIDTHxHEIGHT") from None
        sizes[name] = (w, h)
    for name, path in _pairs(args.video, "--video").items():
        if not Path(path).is_file():
            raise ValueError(f"--video {name}={path}: no such file")
        cap = cv2.VideoCapture(path)
        ok, frame = cap.read()
        cap.release()
        if not ok:
            raise ValueError(f"--video {name}={path}: cannot read a frame")
        sizes[name] = (frame.shape[1], frame.shape[0])
    rig = load_calibration(args.file, args.format, sizes)
    unknown = sorted(set(sizes) - set(rig.names))
    if unknown:
        raise ValueError(f"no camera(s) {unknown} in {args.file} (its cameras: {list(rig.names)})")
    for cam in rig:
        print(f"{cam.name}: {cam.width}x{cam.height}, f = {cam.K[0, 0]:.1f} px, centre "
              f"{[round(float(x), 3) for x in cam.centre_world]} m")  # fmt: skip
    findings = check_rig(rig, sizes)
    for f in findings:
        print(f)
    if not findings:
        print("no problems found")
    _reprojection_checks(args, rig)
    return 1 if any(f.level == "error" for f in findings) else 0


def _reprojection_checks(args: argparse.Namespace, rig: Any) -> None:
    """Per camera, how well the calibration reprojects what it was made from, or a recording."""
    from twistcap.app.calibrate import board_check, recording_check
    from twistcap.calibration.extrinsics import load_scene_points, scene_point_rms

    checks = []
    if args.scene_points:
        checks.append(
            ("scene points, RMS", scene_point_rms(rig, load_scene_points(args.scene_points)))
        )
    if args.board:
        checks.append(("board corners triangulated from every camera, RMS",
                       board_check(rig, args.board, Path(args.views), args.every)))  # fmt: skip
    if args.recording:
        checks.append(("the recording's keypoints triangulated, median",
                       recording_check(rig, Path(args.recording), args.frames)))  # fmt: skip
    for what, px in checks:
        print(f"reprojection of {what}: " + ", ".join(f"{c} {v:.2f} px" for c, v in px.items()))


def cmd_calibration_convert(args: argparse.Namespace) -> int:
    from twistcap.calibration import load_calibration, save_calibration

    src, dst = Path(args.input), Path(args.output)
    # the files the input is read from (an EasyMocap calibration: the folder and its two files)
    if src.is_dir() or src.name in ("intri.yml", "extri.yml"):
        folder = src if src.is_dir() else src.parent
        inputs = [folder, folder / "intri.yml", folder / "extri.yml"]
    else:
        inputs = [src]
    written = [dst / "intri.yml", dst / "extri.yml"] if args.to == "easymocap" else [dst]
    for w in (dst, *written):
        if any(w.exists() and i.exists() and w.samefile(i) for i in inputs):
            raise ValueError(f"{dst}: would overwrite the input {src}; write it elsewhere")
    if args.to == "easymocap" and dst.exists() and not dst.is_dir():
        raise ValueError(f"{dst}: a file is there; EasyMocap's calibration is a folder "
                         "(intri.yml, extri.yml)")  # fmt: skip
    if args.to != "easymocap" and dst.is_dir():
        raise ValueError(f"{dst}: a folder is there; give the file to write")
    rig = load_calibration(args.input, args.format)
    suffix = {"opencv-json": ".json", "toml": ".toml"}.get(args.to)
    if suffix and dst.suffix.lower() != suffix:
        print(f"warning: writing {args.to} into {dst.name} (not a {suffix} name)", file=sys.stderr)
    save_calibration(args.output, rig, args.to)
    print(f"wrote {args.output} ({args.to}, {len(rig)} cameras)")
    return 0


def _out_format(out: Path, to: str | None) -> str:
    """The format to write ``out`` in: ``to``, else the existing file's, else from its name."""
    from twistcap.calibration import detect_format

    if to:
        return to
    if out.exists():
        return detect_format(out)
    return "opencv-json" if out.suffix.lower() == ".json" else "toml"


def cmd_calibration_intrinsics(args: argparse.Namespace) -> int:
    import cv2

    from twistcap.calibration import load_calibration, save_calibration
    from twistcap.calibration.board import parse_board
    from twistcap.calibration.intrinsics import (
        calibrate_intrinsics,
        corner_figure,
        frames,
        with_intrinsics,
    )

    out = Path(args.out)
    fmt = _out_format(out, args.to)
    rig = load_calibration(out) if out.exists() else None
    result = calibrate_intrinsics(parse_board(args.board), args.inputs, args.every)
    for name, why in result.rejected.items():
        print(f"left out {name}: {why}", file=sys.stderr)
    K = result.K
    print(f"{args.camera}: {len(result.view_rms_px)} views, reprojection RMS "
          f"{result.rms_px:.3f} px; fx {K[0, 0]:.1f} fy {K[1, 1]:.1f} cx {K[0, 2]:.1f} "
          f"cy {K[1, 2]:.1f}; k1 k2 p1 p2 k3 {' '.join(f'{d:.4g}' for d in result.dist)}"
          + (" (k3 fixed: few views)" if result.k3_fixed else ""))  # fmt: skip
    for name, rms in result.view_rms_px.items():
        print(f"  {name}: {rms:.3f} px")
    if args.figures:
        folder = Path(args.figures)
        folder.mkdir(parents=True, exist_ok=True)
        for name, gray in frames(args.inputs, args.every):
            if name in result.reprojected:  # the corners as the calibration found them
                img = corner_figure(gray, result.detected[name], result.reprojected[name],
                                    f"{name}: {result.view_rms_px[name]:.2f} px")  # fmt: skip
                cv2.imwrite(str(folder / f"{Path(name).stem}_corners.jpg"), img)
    save_calibration(out, with_intrinsics(rig, args.camera, result), fmt)
    kept = "merged into" if rig is not None else "wrote"
    print(f"{kept} {out} ({fmt})" + ("" if rig is not None and args.camera in rig.names else
                                     f"; {args.camera}'s pose is unknown (at the origin)"))  # fmt: skip
    return 0


def _posed_by_person(args: argparse.Namespace) -> Any:
    from twistcap.app.calibrate import person_calibration

    if args.height is None:
        raise SystemExit("--person needs --height: the subject's height in metres (the scale)")
    result, check, crowded = person_calibration(Path(args.person), args.height, args.frames)
    for cam, frames in crowded.items():
        print(f"warning: camera {cam!r}: {len(frames)} frame(s) show two or more people "
              f"(first {frames[:5]}); left out of the calibration", file=sys.stderr)  # fmt: skip
    for cam in result.rig:
        c = cam.centre_world
        print(f"{cam.name}: centre ({c[0]:.3f}, {c[1]:.3f}, {c[2]:.3f}) m, reprojection median "
              f"{result.reprojection_px[cam.name]:.2f} px over "
              f"{result.observations[cam.name]} keypoints")  # fmt: skip
    print(f"triangulation check, median reprojection: {check['recovered']:.2f} px with these "
          f"cameras, {check['file']:.2f} px with the configuration's calibration")  # fmt: skip
    return result.rig


def _board_and_views(args: argparse.Namespace) -> None:
    if (args.board is None) != (args.views is None):
        raise SystemExit("--board and --views go together: the board's spec and the folder of "
                         "its views")  # fmt: skip


def _posed_by_board_or_points(args: argparse.Namespace, rig: Any) -> Any:
    from twistcap.app.calibrate import board_calibration
    from twistcap.calibration.extrinsics import load_scene_points, scene_point_extrinsics

    if args.board is not None:
        posed, rms, found = board_calibration(rig, args.board, Path(args.views), args.every)
        for name, why in found.rejected.items():
            print(f"left out {name}: {why}", file=sys.stderr)
        used = {c: sum(cam == c for cam, _ in found.observations) for c in rig.names}
    else:
        posed, rms = scene_point_extrinsics(rig, load_scene_points(args.scene_points))
        used = {}
    for cam in posed:
        c = cam.centre_world
        over = f" over {used[cam.name]} board views" if used else ""
        print(f"{cam.name}: centre ({c[0]:.3f}, {c[1]:.3f}, {c[2]:.3f}) m, reprojection RMS "
              f"{rms[cam.name]:.2f} px{over}")  # fmt: skip
    return posed


def cmd_calibration_extrinsics(args: argparse.Namespace) -> int:
    from twistcap.calibration import load_calibration, save_calibration

    methods = [args.scene_points, args.board, args.person]
    if sum(m is not None for m in methods) != 1:
        raise SystemExit("give one method: --board SPEC --views DIR --intrinsics CALIBRATION, "
                         "--scene-points FILE --intrinsics CALIBRATION, or --person CONFIG.toml "
                         "--height METRES")  # fmt: skip
    _board_and_views(args)
    if args.person is not None:
        posed = _posed_by_person(args)
    else:
        if args.intrinsics is None:
            raise SystemExit("--board and --scene-points need --intrinsics CALIBRATION")
        posed = _posed_by_board_or_points(args, load_calibration(args.intrinsics))
    out = Path(args.out)
    fmt = _out_format(out, args.to)
    save_calibration(out, posed, fmt)
    print(f"wrote {out} ({fmt}, {len(posed)} cameras)")
    return 0


def add_calibration_commands(sub: Any) -> None:
    cal = sub.add_parser(
        "calibration",
        help="check and convert calibration files",
        description="Calibration files: OpenCV-style JSON, Qualisys .qca.txt, Pose2Sim/Anipose "
        "TOML, EasyMocap intri.yml/extri.yml (a folder); the format is detected from the file.",
    )
    csub = cal.add_subparsers(dest="calibration_command", metavar="ACTION")
    csub.required = True
    chk = csub.add_parser("check", help="report implausible calibrations",
                          description="Print each camera and every finding: image sizes that "
                          "differ from the videos', odd fields of view, strong distortion, "
                          "cameras that do not see a common volume. Exit status 1 on errors.")  # fmt: skip
    chk.add_argument("file", help="calibration file (or EasyMocap folder)")
    chk.add_argument("--format", default=None, choices=FORMAT_NAMES,
                     help="the format, if detection fails")  # fmt: skip
    chk.add_argument("--video", action="append", default=[], metavar="NAME=PATH",
                     help="a camera's video, to compare image sizes (repeatable)")  # fmt: skip
    chk.add_argument("--scene-points", default=None, metavar="FILE",
                     help="reproject these marked scene points (the extrinsics' points file)")  # fmt: skip
    chk.add_argument("--board", default=None, metavar="SPEC", help="with --views: a board")
    chk.add_argument("--views", default=None, metavar="DIR",
                     help="reproject the board's corners found in these views (as the "
                     "extrinsics command reads them), triangulated from every camera")  # fmt: skip
    chk.add_argument("--every", type=float, default=1.0, metavar="SECONDS",
                     help="with --views of videos: a frame every this many seconds")  # fmt: skip
    chk.add_argument("--recording", default=None, metavar="CONFIG",
                     help="triangulate the 2D keypoints of this track configuration's "
                     "recording with the calibration checked")  # fmt: skip
    chk.add_argument("--frames", type=int, default=None, metavar="N",
                     help="with --recording: its first N frames (default: all)")  # fmt: skip
    chk.add_argument("--size", action="append", default=[], metavar="NAME=WxH",
                     help="a camera's video size (repeatable)")  # fmt: skip
    chk.set_defaults(func=cmd_calibration_check)
    conv_cal = csub.add_parser(
        "convert",
        help="convert between calibration formats",
        description="Read a calibration (format detected from the file, or --format) and write "
        "it in another format. The cameras keep their names, intrinsics, distortion, poses and "
        "image sizes.",
    )
    conv_cal.add_argument("input", help="calibration file (or EasyMocap folder) to read")
    conv_cal.add_argument(
        "output", help="file to write (for easymocap: a folder, given intri.yml and extri.yml)"
    )
    conv_cal.add_argument(
        "--to", required=True, choices=["easymocap", "opencv-json", "toml"],
        help="the format to write: easymocap (intri.yml/extri.yml), opencv-json, or toml "
        "(Pose2Sim / Anipose)",
    )  # fmt: skip
    conv_cal.add_argument("--format", default=None, choices=FORMAT_NAMES,
                          help="the input's format, if detection fails")  # fmt: skip
    conv_cal.set_defaults(func=cmd_calibration_convert)
    intr = csub.add_parser(
        "intrinsics",
        help="one camera's intrinsics from images or a video of a board",
        description="Find the board in each image (or in a video's frames, one every --every "
        "seconds), leave out the views where it is not found, seen in part, blurred or nearly "
        "parallel to the image plane (each said), calibrate fx, fy, cx, cy, k1, k2, p1, p2 "
        "(and k3 from 15 views), print the reprojection error per view, and write the camera "
        "into --out: merged into the file when it exists (its pose kept), else a new file.",
    )
    intr.add_argument("inputs", nargs="+", metavar="IMAGE_OR_VIDEO")
    intr.add_argument("--board", required=True, metavar="SPEC",
                      help="checkerboard:COLSxROWS:SQUARE (inner corners, e.g. checkerboard:4x7:"
                      "60mm) or charuco:COLSxROWS:SQUARE:MARKER[:DICT] (squares)")  # fmt: skip
    intr.add_argument("--camera", required=True, help="the camera's name in the calibration")
    intr.add_argument("--out", required=True, help="the calibration file to write or merge into")
    intr.add_argument("--to", default=None, choices=["easymocap", "opencv-json", "toml"],
                      help="the format to write (default: the file's, or from its name)")  # fmt: skip
    intr.add_argument("--every", type=float, default=1.0, metavar="SECONDS",
                      help="videos: a frame every this many seconds (default: %(default)s)")  # fmt: skip
    intr.add_argument("--figures", default=None, metavar="DIR",
                      help="write each used view with its corners and their reprojections")  # fmt: skip
    intr.set_defaults(func=cmd_calibration_intrinsics)
    _add_extrinsics(csub)


def _add_extrinsics(csub: Any) -> None:
    extr = csub.add_parser(
        "extrinsics",
        help="the cameras' poses from a board, scene points of known world coordinates, or "
        "the person",
        description="Pose the cameras, their intrinsics kept. --board with --views: from a "
        "board seen by several cameras at once (DIR/<camera>/ images, the same file name the "
        "same instant, or one synchronised video DIR/<camera>.mp4 per camera); the first "
        "position, in the names' order, shows the board lying on the floor and sets the world "
        "frame. --scene-points: from scene points "
        "of known world coordinates marked in each camera's image (a TOML file: [points] name = "
        "[x, y, z] in metres, [cameras.<name>] point = [u, v] in pixels; at least 6 per camera) "
        "and the intrinsics of --intrinsics; the points fix the world frame. --person: from the "
        "2D keypoints of the person in a recording (a track configuration: its videos, its "
        "calibration's intrinsics, not its poses), moving through the volume; the floor from "
        "the feet, the scale from --height. Each ends in one bundle adjustment with a robust "
        "loss.",
    )
    extr.add_argument("--board", default=None, metavar="SPEC",
                      help="checkerboard:COLSxROWS:SQUARE (inner corners, odd on one side and "
                      "even on the other) or charuco:COLSxROWS:SQUARE:MARKER[:DICT]")  # fmt: skip
    extr.add_argument("--views", default=None, metavar="DIR", help="with --board: its views")
    extr.add_argument("--every", type=float, default=1.0, metavar="SECONDS",
                      help="with --views of videos: a frame every this many seconds "
                      "(default: %(default)s)")  # fmt: skip
    extr.add_argument("--scene-points", default=None, metavar="FILE", help="the points file")
    extr.add_argument("--intrinsics", default=None, metavar="CALIBRATION",
                      help="with --board or --scene-points: a calibration holding every "
                      "camera's intrinsics")  # fmt: skip
    extr.add_argument("--person", default=None, metavar="CONFIG",
                      help="a track configuration whose recording shows one person")  # fmt: skip
    extr.add_argument("--height", type=float, default=None, metavar="METRES",
                      help="with --person: the subject's height, which sets the scale")  # fmt: skip
    extr.add_argument("--frames", type=int, default=None, metavar="N",
                      help="with --person: use the first N frames (default: all)")  # fmt: skip
    extr.add_argument("--out", required=True, help="the calibration file to write")
    extr.add_argument("--to", default=None, choices=["easymocap", "opencv-json", "toml"],
                      help="the format to write (default: the file's, or from its name)")  # fmt: skip
    extr.set_defaults(func=cmd_calibration_extrinsics)
