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
from twistcap.body.angle_sigma import SIGMA_CAP_DEG
from twistcap.config import DemoConfig
from twistcap.provenance import versions

PAGE = Path("docs/angles-results.md")
NOISES = ("", "erosion", "dilation", "blobs_holes", "calibration", "body_model")
CAMERAS = (8, 4, 2)
KEY_ANGLES = ("hip_flexion_l", "knee_flexion_l", "shoulder_flexion_l", "elbow_flexion_l")


# OpenSim's coordinate -> twistcap's angle, for the comparison
OPENSIM_PAIRS = (("hip_flexion", "hip_flexion"), ("hip_adduction", "hip_adduction"),
                 ("hip_rotation", "hip_rotation"), ("knee_angle", "knee_flexion"),
                 ("elbow_flex", "elbow_flexion"))  # fmt: skip


def _config(frames: int, noise: str, cameras: int, models: tuple[str, ...]) -> DemoConfig:
    from dataclasses import replace

    d = DemoConfig()
    studio = replace(d.studio, frames=frames, noise=noise, cameras=cameras, models=models)
    run = replace(d.run, overlay_video=False, report=False, opensim=not noise and cameras == 8)
    return replace(d, studio=studio, run=run)


def _opensim_rows(out: Path) -> list[str]:
    """Marker errors of OpenSim's IK and its coordinates against twistcap's angles, per model,
    pooled over the motions: RMSE, mean difference (OpenSim minus twistcap) and its SD."""
    import csv
    import json

    from twistcap.export.opensim_ik import read_sto

    rows = ["| model | marker RMS median mm | marker RMS max mm | "
            + " | ".join(f"{a} RMSE / mean / SD deg" for a, _ in OPENSIM_PAIRS) + " |",
            "|---|---:|---:|" + "---|" * len(OPENSIM_PAIRS)]  # fmt: skip
    for model in ("ball", "revolute3"):
        diffs: dict[str, list[float]] = {a: [] for a, _ in OPENSIM_PAIRS}
        rms = []
        for folder in sorted((out / model).iterdir()):
            summary = json.loads((folder / "summary.json").read_text())
            labels, ik = read_sto(folder / "opensim" / "ik.mot")
            with open(folder / "angles.csv", newline="") as f:
                ours = list(csv.DictReader(f))
            rms += list(read_sto(folder / "opensim" / "ik_marker_errors.sto")[1][:, 2])
            for a, b in OPENSIM_PAIRS:
                for side in ("l", "r"):
                    d = ik[:, labels.index(f"{a}_{side}")] - np.array(
                        [float(r[f"{b}_{side}"]) for r in ours])  # fmt: skip
                    diffs[a] += list(d)
            assert "opensim_skipped" not in summary, summary["opensim_skipped"]
        cells = []
        for a, _ in OPENSIM_PAIRS:
            d = np.array(diffs[a])
            cells.append(f"{np.sqrt(np.mean(d**2)):.2f} / {d.mean():+.2f} / {d.std():.2f}")
        r = 1000 * np.array(rms)
        rows.append(f"| {model} | {np.median(r):.1f} | {r.max():.1f} | " + " | ".join(cells) + " |")
    return rows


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
            # over the (frame, angle) a frame determined: a sigma at the cap says it did not
            "within": float(np.mean((np.abs(E[:, 3:]) <= 2 * S[:, 3:])[S[:, 3:] < SIGMA_CAP_DEG])),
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
        "## Share of (frame, angle) whose error is within 2 sigma", "",
        "Over the angles a frame determined (a sigma at its 180-degree cap says it did not).", "",
        *_within_table(cases), "",
        "## Sigma and error with fewer cameras (clean, ball joints)", "",
        *_camera_table(by_cameras), "",
        "## OpenSim's inverse kinematics on the virtual markers (clean, eight cameras)", "",
        "Marker errors as OpenSim reports them (`ik_marker_errors.sto`); its coordinates against "
        "twistcap's angles, both sides pooled: the mean is the difference of the two models' "
        "zero (their segment frames differ), the SD what remains.", "",
        *_opensim_rows(args.out / "clean"), "",
    ]  # fmt: skip
    text = "\n".join(lines)
    PAGE.write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
