"""``twistcap people``: the people a recording shows, before it is tracked."""

from __future__ import annotations

import argparse
from typing import Any


def cmd_people(args: argparse.Namespace) -> int:
    from pathlib import Path

    from twistcap.app.people import list_people

    out = Path(args.out)
    listing = list_people(Path(args.config), out, progress=not args.quiet)
    frames = listing["frames_searched"]
    for finding in listing["calibration_findings"]:
        print(f"calibration: {finding}")
    print(f"{len(listing['people'])} people in {len(frames)} frames searched "
          f"({listing['detection_s_per_camera_frame']:.2f} s per "
          "camera frame):")  # fmt: skip
    for p in listing["people"]:
        views = ", ".join(f"{c} {n}" for c, n in p["frames_per_camera"].items() if n)
        height = f"{p['height_m']:.2f} m" if p["height_m"] is not None else "height unknown"
        xy, far = p["floor_xy_m_first_placed"], p["distance_to_capture_centre_m"]
        where = (f"at ({xy[0]:.2f}, {xy[1]:.2f}) m, {far:.2f} m from the capture centre"
                 if xy is not None else "not placed (no hips triangulated)")  # fmt: skip
        chosen = "  <- the likely subject" if p["id"] == listing["likely_subject"] else ""
        print(f"  person {p['id']}: {p['frames_found']} frames (views: {views}), {height}, "
              f"{where}, {out / p['picture']}{chosen}")  # fmt: skip
    print(f"wrote {out / 'people.json'}")
    return 0


def add_people_command(sub: Any) -> None:
    from twistcap.keypoints.people import SEARCH_EVERY

    people = sub.add_parser(
        "people",
        help="list the people a recording shows, with a picture of each (a TOML config)",
        description="A first pass over the videos of a TOML configuration (input kinds "
        f"'segment' and 'video'): every person in every {SEARCH_EVERY}th frame of each view, "
        "grouped across views by the consistency of their triangulations and followed across "
        "frames. Writes OUT/people.json, OUT/person_<id>.png and OUT/people.png, and names the "
        "likely subject: the person in the most views through the most frames, the nearest to "
        "the capture volume's centre among equals. The ids are those [input] subject takes.",
    )
    people.add_argument("config", help="the TOML configuration")
    people.add_argument("--out", default="twistcap-out/people",
                        help="the folder to write (default: %(default)s)")  # fmt: skip
    people.add_argument("--quiet", action="store_true", help="no progress bar")
    people.set_defaults(func=cmd_people)
