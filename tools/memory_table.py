"""Peak memory of the demo against its length: ``twistcap demo --models ball`` (both motions,
no overlay video or report) at 100, 1,000 and 5,000 frames, each in its own process, its peak
resident set size and its time, and the figures over the frames tracked. Writes
``docs/memory-results.md`` (with the commit it measured) and prints it.

    .venv/bin/python tools/memory_table.py [--frames 100,1000,5000]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from twistcap.provenance import versions

ROOT = Path(__file__).parents[1]
PAGE = ROOT / "docs" / "memory-results.md"
TWISTCAP = Path(sys.executable).with_name("twistcap")


def _run(frames: int, out: Path) -> tuple[float, float]:
    """Peak RSS (MB) and wall time (s) of one demo of ``frames`` frames into ``out``."""
    cmd = [str(TWISTCAP), "demo", "--frames", str(frames), "--models", "ball",
           "--no-overlay-video", "--no-report", "--quiet", "--out", str(out)]  # fmt: skip
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stderr=subprocess.DEVNULL)
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode:
        raise SystemExit(f"{' '.join(cmd)} failed ({proc.returncode})")
    return usage.ru_maxrss / 1024, time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", default="100,1000,5000", help="the lengths (default: %(default)s)")
    args = ap.parse_args(argv)
    lengths = [int(f) for f in args.frames.split(",")]
    rows = ["| --frames | frames tracked (clip, arms) | peak RSS | wall time | MPJPE | frames "
            "over 100 mm |", "|---|---|---|---|---|---|"]  # fmt: skip
    for n in lengths:
        with tempfile.TemporaryDirectory() as tmp:
            peak_mb, wall_s = _run(n, Path(tmp))
            run = json.loads((Path(tmp) / "summary.json").read_text())["runs"]["ball"]
        tracked = ", ".join(str(m["frames"]) for m in run["motions"].values())
        rows.append(f"| {n} | {tracked} | {peak_mb:.0f} MB | {wall_s:.0f} s | "
                    f"{run['mpjpe_mm']:.1f} mm | {run['frames_over_100mm']} |")  # fmt: skip
        print(rows[-1], flush=True)
    commit = versions().get("commit", "unknown")
    text = "\n".join([
        "# Memory against the length of a run", "",
        f"Measured at commit `{commit}` by `.venv/bin/python tools/memory_table.py --frames "
        f"{args.frames}`: `twistcap demo --models ball --no-overlay-video --no-report` in its "
        "own process, its peak resident set size (the kernel's, for the whole process: Python, "
        "the libraries, the body model and the run) and its wall time. The CMU clip has fewer "
        "frames than the longer runs ask for: it is tracked whole, and the demo says so.", "",
        *rows, "",
    ])  # fmt: skip
    PAGE.write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
