"""The stress set tracked whole: ``twistcap demo --motions stress --frames all`` (both models,
no overlay video or report) for each camera count asked, and per motion the figures against
the truth beside what the run knew (frames the limb check declared a limb lost). Writes
``docs/stress-results.md`` (with the commit it measured) and prints it.

    .venv/bin/python tools/stress_table.py [--cameras 8,4] [--noise NAME] [--keep DIR]

With ``--noise NAME`` (a named noise of the studio) the page is ``docs/stress-results-NAME.md``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

ROOT = Path(__file__).parents[1]
PAGE = ROOT / "docs" / "stress-results{}.md"  # the noise's name, if any
TWISTCAP = Path(sys.executable).with_name("twistcap")
MODELS = ("ball", "revolute3")


def _demo(cameras: int, noise: str, out: Path) -> dict[str, Any]:
    cmd = [str(TWISTCAP), "demo", "--motions", "stress", "--frames", "all", "--cameras",
           str(cameras), "--noise", noise, "--no-overlay-video", "--no-report", "--quiet",
           "--out", str(out)]  # fmt: skip
    done = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    if done.returncode:
        raise SystemExit(f"{' '.join(cmd)} failed ({done.returncode}):\n{done.stderr[-2000:]}")
    return json.loads((out / "summary.json").read_text())


def _cells(r: dict[str, Any]) -> str:
    over, lost = r.get("frames_over_100mm", []), r.get("frames_with_a_limb_lost", [])
    return (f"{r['mpjpe_mm']:.1f} | {r['p99_joint_error_mm']:.0f} | "
            f"{r['max_joint_error_mm']:.0f} | {len(over)} "
            f"({r.get('longest_run_over_100mm', 0)}) | {len(lost)} "
            f"({len(set(lost) & set(over))})")  # fmt: skip


def table(summary: dict[str, Any]) -> list[str]:
    """One row per motion: frames, then per model MPJPE, the 99th percentile and the worst
    joint error (mm), frames over 100 mm (the longest run of them) and frames with a limb
    declared lost (of those over 100 mm)."""
    head = "| motion | frames | " + " | ".join(
        f"{m} MPJPE mm | {m} p99 mm | {m} worst mm | {m} >100 mm (longest run) | "
        f"{m} declared lost (>100)" for m in MODELS) + " |"  # fmt: skip
    rows = [head, "|---|---|" + "---|" * 5 * len(MODELS)]
    motions = summary["runs"][MODELS[0]]["motions"]
    for name in motions:
        per = [summary["runs"][m]["motions"][name] for m in MODELS]
        rows.append(f"| {name} | {per[0]['frames']} | " + " | ".join(_cells(r) for r in per) + " |")
    return rows


def detection(summary: dict[str, Any]) -> list[str]:
    """Per model, over all motions: the limb check's recall (the frames over 100 mm in which it
    declared a limb lost) and precision (the declared frames that are over 100 mm)."""
    out = []
    for m in MODELS:
        over = declared = both = 0
        for r in summary["runs"][m]["motions"].values():
            o, d = set(r.get("frames_over_100mm", [])), set(r.get("frames_with_a_limb_lost", []))
            over, declared, both = over + len(o), declared + len(d), both + len(o & d)
        recall = f"{both / over:.2f} ({both}/{over})" if over else "- (no frame over 100 mm)"
        precision = f"{both / declared:.2f} ({both}/{declared})" if declared else "- (none)"
        out.append(f"- {m}: the limb check's recall {recall}, precision {precision}")
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cameras", default="8,4", help="camera counts (default: %(default)s)")
    ap.add_argument("--noise", default="", help="a named noise of the studio ('': clean)")
    ap.add_argument("--keep", default="", help="keep the run folders under this folder")
    ap.add_argument(
        "--from",
        dest="source",
        default="",
        help="write the page from the runs kept under this folder (no new runs)",
    )
    args = ap.parse_args(argv)
    parts, commits = [], set()
    for n in [int(c) for c in args.cameras.split(",")]:
        with tempfile.TemporaryDirectory() as tmp:
            if args.source:
                summary = json.loads((Path(args.source) / f"cameras{n}" / "summary.json")
                                     .read_text())  # fmt: skip
            else:
                keep = Path(args.keep) / f"cameras{n}" if args.keep else Path(tmp)
                summary = _demo(n, args.noise, keep)
        rows = table(summary) + [""] + detection(summary)
        commits.add(summary["versions"].get("commit", "unknown"))
        parts += [f"## {n} cameras", "", *rows, ""]
        print("\n".join(rows), flush=True)
    commit = ", ".join(sorted(commits))
    text = "\n".join([
        "# The stress set, tracked whole", "",
        f"Measured at commit `{commit}` by `.venv/bin/python tools/stress_table.py --cameras "
        f"{args.cameras}{f' --noise {args.noise}' if args.noise else ''}`: `twistcap demo "
        "--motions stress --frames all` with both models, the studio (clothed, "
        f"`docs/tracking.md`) {f'with the noise {args.noise}' if args.noise else 'clean'}, "
        "defaults otherwise. The motions are described in "
        "`src/twistcap/synth/stress.py`; the CMU clip and the arm rotations are the default "
        "demo's. Errors are against the studio's true joints; *declared lost* counts the "
        "frames in which the run's own limb check (`docs/tracking.md`) declared some limb lost, "
        "without the truth, and in brackets those of them over 100 mm. Under each table, over "
        "all motions, the check's recall (the frames over 100 mm it declared) and precision "
        "(the declared frames over 100 mm), on the fits kept: after the lost-limb restarts, "
        "so a loss they found again is neither.", "", *parts])  # fmt: skip
    page = Path(str(PAGE).format(f"-{args.noise}" if args.noise else ""))
    page.write_text(text)
    print(f"wrote {page}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
