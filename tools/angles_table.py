"""The anatomical angles against the studio's truth: per-angle RMSE for both models, clean and
with each named noise; the share of (frame, angle) within 2 sigma; and the sigmas with 8, 4 and
2 cameras. Runs ``twistcap demo`` once per case (both motions) and writes ``docs/angles-results.md``
(with the commit it measured) and prints it.

    .venv/bin/python tools/angles_table.py [--frames 60] [--out twistcap-out/angles]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from twistcap.app.demo import run_demo
from twistcap.config import DemoConfig
from twistcap.provenance import versions

PAGE = Path("docs/angles-results.md")
NOISES = ("", "erosion", "dilation", "blobs_holes", "calibration", "body_model")
CAMERAS = (8, 4, 2)
KEY_ANGLES = ("hip_flexion_l", "knee_flexion_l", "shoulder_flexion_l", "elbow_flexion_l")


def _config(frames: int, noise: str, cameras: int, models: tuple[str, ...]) -> DemoConfig:
    from dataclasses import replace

    d = DemoConfig()
    studio = replace(d.studio, frames=frames, noise=noise, cameras=cameras, models=models)
    return replace(d, studio=studio, run=replace(d.run, overlay_video=False, report=False))


def _pooled(out: Path, model: str) -> tuple[list[str], np.ndarray, np.ndarray]:
    """The angle names and every motion's ``angle_error`` and ``angle_sigma`` stacked."""
    errors, sigmas, names = [], [], []
    for folder in sorted((out / model).iterdir()):
        with np.load(folder / "poses.npz") as z:
            names = [str(n) for n in z["angle_names"]]
            errors.append(z["angle_error"])
            sigmas.append(z["angle_sigma"])
    return names, np.concatenate(errors), np.concatenate(sigmas)


def _case(out: Path, frames: int, noise: str, cameras: int, models: tuple[str, ...]) -> dict:
    run_demo(_config(frames, noise, cameras, models), out, progress=False)
    result = {}
    for model in models:
        names, E, S = _pooled(out, model)
        result[model] = {
            "names": names,
            "rmse": np.sqrt(np.mean(E**2, axis=0)),
            "within": float(np.mean(np.abs(E[:, 3:]) <= 2 * S[:, 3:])),
            "sigma_median": np.median(S, axis=0),
        }
    return result


def _rmse_table(cases: dict[str, dict]) -> list[str]:
    cols = [(noise or "clean", m) for noise in cases for m in ("ball", "revolute3")]
    names = cases[""]["ball"]["names"]
    out = ["| angle | " + " | ".join(f"{n} {m}" for n, m in cols) + " |",
           "|---|" + "---:|" * len(cols)]  # fmt: skip
    for i, name in enumerate(names):
        unit, scale = ("mm", 1000.0) if i < 3 else ("deg", 1.0)
        cells = [f"{scale * cases['' if n == 'clean' else n][m]['rmse'][i]:.2f}" for n, m in cols]
        out.append(f"| {name} ({unit}) | " + " | ".join(cells) + " |")
    return out


def _within_table(cases: dict[str, dict]) -> list[str]:
    out = ["| noise | ball: within 2 sigma | revolute3: within 2 sigma | ball: median sigma deg |",
           "|---|---:|---:|---:|"]  # fmt: skip
    for noise, r in cases.items():
        med = float(np.median(r["ball"]["sigma_median"][3:]))
        out.append(f"| {noise or 'clean'} | {r['ball']['within']:.3f} | "
                   f"{r['revolute3']['within']:.3f} | {med:.2f} |")  # fmt: skip
    return out


def _camera_table(by_cameras: dict[int, dict]) -> list[str]:
    head = " | ".join(f"{a} sigma" for a in KEY_ANGLES)
    out = [
        f"| cameras | median sigma deg (all angles) | {head} | RMSE deg (all angles) "
        "| within 2 sigma |",
        "|---:|---:|" + "---:|" * len(KEY_ANGLES) + "---:|---:|",
    ]
    for cams, r in by_cameras.items():
        b = r["ball"]
        col = {n: i for i, n in enumerate(b["names"])}
        key = " | ".join(f"{b['sigma_median'][col[a]]:.2f}" for a in KEY_ANGLES)
        rmse = float(np.sqrt(np.mean(b["rmse"][3:] ** 2)))
        out.append(f"| {cams} | {np.median(b['sigma_median'][3:]):.2f} | {key} | {rmse:.2f} "
                   f"| {b['within']:.3f} |")  # fmt: skip
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--out", type=Path, default=Path("twistcap-out/angles"))
    args = ap.parse_args(argv)
    v = versions()  # before the runs: the tree they ran from
    cases = {n: _case(args.out / (n or "clean"), args.frames, n, 8, ("ball", "revolute3"))
             for n in NOISES}  # fmt: skip
    by_cameras = {8: cases[""]}
    for cams in CAMERAS[1:]:
        by_cameras[cams] = _case(args.out / f"cameras{cams}", args.frames, "", cams, ("ball",))
    lines = [
        "# Joint angles against the studio's truth", "",
        f"Measured by `python tools/angles_table.py --frames {args.frames}` at commit "
        f"`{v.get('commit')}` (Python {v.get('python')}, numpy {v.get('numpy')}): "
        f"`twistcap demo` with {args.frames} frames of each motion (the CMU clip and the fast arm "
        "rotations), pooled; the truth's angles by the same decomposition of the rendered poses. "
        "Conventions: [angles.md](angles.md).", "",
        "## RMSE per angle, eight cameras", "", *_rmse_table(cases), "",
        "## Share of (frame, angle) whose error is within 2 sigma", "", *_within_table(cases), "",
        "## Sigma and error with fewer cameras (clean, ball joints)", "",
        *_camera_table(by_cameras), "",
    ]  # fmt: skip
    text = "\n".join(lines)
    PAGE.write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
