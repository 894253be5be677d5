"""The limb check against the studio's truth: ``twistcap demo --models ball`` at a length, and
per motion the frames with a joint over 100 mm, the frames the check declared a limb lost in,
its recall (the share of frames over 100 mm it flagged) and precision (the share of flagged
frames with a joint over 100 mm, and over 50 mm). Writes ``docs/loss-results.md`` (with the
commit it measured) and prints it.

    .venv/bin/python tools/loss_table.py [--frames 600] [--noise ",erosion,dilation,calibration"]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from twistcap.provenance import versions

ROOT = Path(__file__).parents[1]
PAGE = ROOT / "docs" / "loss-results.md"
TWISTCAP = Path(sys.executable).with_name("twistcap")


def _share(a: int, b: int) -> str:
    return f"{a / b:.2f} ({a}/{b})" if b else "-"


def _rows(out: Path, noise: str) -> list[str]:
    rows = []
    for folder in sorted((out / "ball").iterdir()):
        with np.load(folder / "poses.npz") as z:
            worst = z["joint_error_mm"].max(axis=1)
            flagged = np.char.str_len(z["lost_limbs"]) > 0
        off, off50 = worst > 100, worst > 50
        hit = int((flagged & off).sum())
        s = json.loads((folder / "summary.json").read_text())
        cells = [noise or "clean", folder.name, str(worst.size), f"{s['mpjpe_mm']:.1f} mm",
                 str(int(off.sum())), str(s["longest_run_over_100mm"]), str(int(flagged.sum())),
                 _share(hit, int(off.sum())), _share(hit, int(flagged.sum())),
                 _share(int((flagged & off50).sum()), int(flagged.sum())), f"{s['fps']:.1f}"]  # fmt: skip
        rows.append("| " + " | ".join(cells) + " |")
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=600)
    ap.add_argument("--noise", default=",erosion,dilation,calibration",
                    help="the studio's noises, comma-separated ('' clean)")  # fmt: skip
    ap.add_argument("--no-recover-limbs", dest="recover_limbs", action="store_false",
                    help="without the lost-limb restarts (twistcap demo --no-recover-limbs)")  # fmt: skip
    ap.add_argument("--page", default=str(PAGE), help="the page to write (default: %(default)s)")
    args = ap.parse_args(argv)
    rows = ["| noise | motion | frames | MPJPE | over 100 mm | longest run over 100 mm | flagged | "
            "recall | precision (100 mm) | precision (50 mm) | frames/s |",
            "|---|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for noise in args.noise.split(","):
        with tempfile.TemporaryDirectory() as tmp:
            cmd = [str(TWISTCAP), "demo", "--frames", str(args.frames), "--models", "ball",
                   "--no-overlay-video", "--no-report", "--quiet", "--out", tmp]  # fmt: skip
            if noise:
                cmd += ["--noise", noise]
            cmd += ["--recover-limbs" if args.recover_limbs else "--no-recover-limbs"]
            subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            rows += _rows(Path(tmp), noise)
        print(rows[-1], flush=True)
    commit = versions().get("commit", "unknown")
    text = "\n".join([
        "# Lost limbs: the check against the truth", "",
        f"Measured at commit `{commit}` by `.venv/bin/python tools/loss_table.py --frames "
        f"{args.frames} --noise \"{args.noise}\"{'' if args.recover_limbs else ' --no-recover-limbs'}`"
        f": `twistcap demo --models ball` (8 cameras, lost-limb restarts "
        f"{'on' if args.recover_limbs else 'off'}), per motion. A frame is flagged when the limb check "
        "(`twistcap.track.limb_check`) declares any limb lost; it is off when a joint is over "
        "100 mm from the truth.", "", *rows, "",
    ])  # fmt: skip
    Path(args.page).write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
