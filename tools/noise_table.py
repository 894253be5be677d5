"""The default demo under each moderate noise, on the clothed studio and on the exact model:
``twistcap demo --models ball --noise NAME --surface S`` (both motions, no overlay video or
report) for the clean studio and every noise of ``twistcap.synth.noise.MODERATE``, and the
figures against the truth. Writes ``docs/noise-results.md`` (with the commit it measured) and
prints it.

    .venv/bin/python tools/noise_table.py [--frames 90] [--models ball]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

from twistcap.provenance import versions
from twistcap.synth.noise import MODERATE

ROOT = Path(__file__).parents[1]
PAGE = ROOT / "docs" / "noise-results.md"
TWISTCAP = Path(sys.executable).with_name("twistcap")
SURFACES = ("clothed", "model")


def _demo(noise: str, surface: str, args: argparse.Namespace, out: Path) -> dict[str, Any]:
    cmd = [str(TWISTCAP), "demo", "--frames", str(args.frames), "--models", args.models,
           "--surface", surface, "--no-overlay-video", "--no-report", "--quiet",
           "--out", str(out)] + ([] if noise == "clean" else ["--noise", noise])  # fmt: skip
    done = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    if done.returncode:
        raise SystemExit(f"{' '.join(cmd)} failed ({done.returncode}):\n{done.stderr[-2000:]}")
    return json.loads((out / "summary.json").read_text())["runs"]


def _row(noise: str, runs: dict[str, dict[str, Any]], models: list[str]) -> str:
    cells = [noise]
    for surface in SURFACES:
        for model in models:
            r = runs[surface][model]
            cells.append(f"{r['mpjpe_mm']:.1f} / {r['p99_joint_error_mm_worst_motion']:.0f} / "
                         f"{r['max_joint_error_mm']:.0f} / {r['frames_over_100mm']}")  # fmt: skip
    return "| " + " | ".join(cells) + " |"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=90, help="frames per motion (default: 90)")
    ap.add_argument("--models", default="ball", help="the models tracked (default: ball)")
    args = ap.parse_args(argv)
    models = args.models.split(",")
    head = [f"{s} {m}" for s in SURFACES for m in models]
    rows = ["| noise | " + " | ".join(head) + " |", "|---|" + "---|" * len(head)]
    for noise in ("clean", *MODERATE):
        runs = {}
        for surface in SURFACES:
            with tempfile.TemporaryDirectory() as tmp:
                runs[surface] = _demo(noise, surface, args, Path(tmp))
        rows.append(_row(noise, runs, models))
        print(rows[-1], flush=True)
    commit = versions().get("commit", "unknown")
    text = "\n".join([
        "# The studio under noise", "",
        f"Measured at commit `{commit}` by `.venv/bin/python tools/noise_table.py --frames "
        f"{args.frames} --models {args.models}`: `twistcap demo` with {args.frames} frames of "
        "each motion (the CMU clip and the fast arm rotations, pooled), on the clothed studio "
        "(the default) and on the exact model (`--surface model`), clean and with every "
        "moderate noise of `src/twistcap/synth/noise.py` (`MODERATE`; the studio's noises in "
        "docs/tracking.md). Each cell: MPJPE mm / 99th percentile of the worse motion mm / "
        "worst joint mm / frames over 100 mm.", "",
        *rows, "",
    ])  # fmt: skip
    PAGE.write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
