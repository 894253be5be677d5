"""The studio's two-person scene (:func:`twistcap.sources.two_people.passer_by_scene`): the
subject's figures alone, with the second person seen by a one-person segmentation, and the
same without the test of each view (``track.subject_views``; its ratio set to 0, which
judges no camera someone else's), with the subject chosen (her pixels hidden), and how many of
the second person's views the fit used.
Silhouettes only, the exact-model studio, the default tracking from the true first pose. Writes
``docs/two-people-results.md`` (with the commit it measured) and prints it.

    .venv/bin/python tools/two_people_table.py [--frames 300] [--cameras 8,4]
"""

from __future__ import annotations

import argparse
import csv
import tempfile
from pathlib import Path

import numpy as np

from twistcap.body import load_default_human
from twistcap.camera import studio_ring
from twistcap.provenance import versions
from twistcap.run.tracking import Display, RunOptions, run_tracking
from twistcap.sources.studio import StudioSource
from twistcap.sources.two_people import TwoPeopleStudio, passer_by_scene, view_counts
from twistcap.track import subject_views
from twistcap.track.icp import IcpOptions

ROOT = Path(__file__).parents[1]
PAGE = ROOT / "docs" / "two-people-results.md"


def _rows(frames: int, cameras: int, folder: Path) -> list[str]:
    human = load_default_human("decimated")
    rig = studio_ring(cameras)
    poses, other, walk = passer_by_scene(human, frames)
    alone = StudioSource(human, rig, poses)
    two = TwoPeopleStudio(human, rig, poses, other, walk)
    chosen = TwoPeopleStudio(human, rig, poses, other, walk, chosen=True)
    shown = two.shows_other()
    # the frames in which she hides part of the subject in some camera (from the scene alone)
    passing = []
    for k in range(frames):
        cut = zip(alone.render(k), chosen.render(k), strict=True)
        if any(whole.area > seen.area for whole, seen in cut):
            passing.append(k)
    ratio = subject_views.SOMEONE_ELSE_RATIO
    rows = []
    for name, source, r in (("alone", alone, ratio), ("two people", two, ratio),
                            ("two people, no view test", two, 0.0),
                            ("two people, subject chosen", chosen, ratio)):  # fmt: skip
        subject_views.SOMEONE_ELSE_RATIO = r
        try:
            s = run_tracking(human, rig, source, poses[0], folder / f"{cameras}-{name}", 60.0,
                             IcpOptions(), RunOptions(overlay_video=False), truth=alone.truth(),
                             display=Display(progress=False))  # fmt: skip
        finally:
            subject_views.SOMEONE_ELSE_RATIO = ratio
        mixed = source is not alone
        seen = source.shows_other() if mixed else shown
        used, wrong = view_counts(seen, s["cameras_sat_out"], rig.names) if mixed else ("", "")
        with open(folder / f"{cameras}-{name}" / "diagnostics.csv") as f:
            per_frame = np.array([float(r["mpjpe_mm"]) for r in csv.DictReader(f)])
        while_passing = float(per_frame[passing].mean()) if passing else float("nan")
        rows.append(f"| {cameras} | {name} | {s['mpjpe_mm']:.2f} | {while_passing:.2f} | "
                    f"{s['p99_joint_error_mm']:.1f} | "
                    f"{s['max_joint_error_mm']:.1f} | {len(s['frames_over_100mm'])} | "
                    f"{int(seen.sum()) if mixed else ''} | {used} | {wrong} |")  # fmt: skip
        print(rows[-1], flush=True)
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=300, help="frames (default: %(default)s)")
    ap.add_argument("--cameras", default="8,4", help="camera counts (default: %(default)s)")
    args = ap.parse_args(argv)
    rows = ["| cameras | scene | MPJPE mm | MPJPE mm while she hides him | p99 mm | worst mm | "
            "frames > 100 mm | views of the second person | of those, used | subject's views "
            "sat out |", "|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        for n in (int(c) for c in args.cameras.split(",")):
            rows += _rows(args.frames, n, Path(tmp))
    commit = versions().get("commit", "unknown")
    text = "\n".join([
        "# The subject among other people: the studio's two-person scene", "",
        f"Measured at commit `{commit}` by `.venv/bin/python tools/two_people_table.py "
        f"--frames {args.frames} --cameras {args.cameras}`. The default human does the fast arm "
        "rotations on the spot; a second person (shorter, longer-limbed, thicker) walks at "
        "1.4 m/s across the studio 1.3 m in front of the subject on the first camera's side, "
        "passing it at the middle frame. Each "
        "camera's silhouette is that of the person with more pixels in its view, as a "
        "one-person segmentation gives (`sources/two_people.py`); with the *subject chosen*, "
        "every camera's silhouette is the subject's visible part and her pixels are hidden, "
        "as a run that paints the other people over gives. Silhouettes only, the "
        "exact-model studio, the default tracking (lost-limb restarts on) from the true first "
        "pose; the errors are the subject's. "
        "*No view test*: the test of each view (`track/subject_views.py`) judges no camera "
        "someone else's. A view of the second person is *used* when its camera did not sit "
        "the frame out (the first frame of a run is not judged). *While she hides him*: the "
        "mean over the frames in which she hides part of the subject in some camera, from "
        "the scene's renders.", "", *rows, "",
    ])  # fmt: skip
    PAGE.write_text(text)
    print(f"wrote {PAGE}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
