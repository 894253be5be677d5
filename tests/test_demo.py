"""`twistcap demo`: the summary's schema and run folders, on a tiny setting."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from twistcap.cli import main

CLIP = Path(__file__).parent / "data" / "cmu_131_01_first40.bvh"


def test_demo_writes_both_runs_and_their_folders(tmp_path, capsys):
    out = tmp_path / "demo"
    rc = main(["demo", "--out", str(out), "--frames", "3", "--cameras", "4", "--workers", "1",
               "--motion", str(CLIP), "--no-video", "--quiet"])  # fmt: skip
    assert rc == 0
    table = capsys.readouterr().out
    assert "ball" in table and "revolute3" in table
    summary = json.loads((out / "summary.json").read_text())
    for model in ("ball", "revolute3"):
        run = summary["runs"][model]
        for key in ("mpjpe_mm", "max_joint_error_mm", "mean_iterations", "fps", "frames"):
            assert run[key] is not None, (model, key)
        assert run["frames"] == 6  # 3 frames of each motion
        for motion in ("cmu_131_01_first40", "fast_arm_rotations"):
            folder = out / model / motion
            per = json.loads((folder / "summary.json").read_text())
            assert per["status"] == "complete" and per["frames"] == 3
            assert run["motions"][motion]["mpjpe_mm"] == pytest.approx(per["mpjpe_mm"])
            for name in ("joints.csv", "poses.npz", "motion.bvh", "diagnostics.csv"):
                assert (folder / name).stat().st_size > 0
        assert run["mpjpe_mm"] < 20.0


def test_demo_rejects_bad_options(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path), "--frames", "0"]) == 2
    assert "--frames must be at least 1" in capsys.readouterr().err
    assert main(["demo", "--out", str(tmp_path), "--models", "hinge"]) == 2
    assert "unknown model(s) ['hinge']" in capsys.readouterr().err
    assert main(["demo", "--out", str(tmp_path), "--noise", "mask_px=abc"]) == 2


@pytest.mark.parametrize(("noise", "thicker"), [("dilation", True), ("erosion", False)])
def test_girth_fitting_follows_grown_and_shrunk_silhouettes(tmp_path, noise, thicker):
    """With --fit-girth the tracked body thickens for silhouettes grown by 2 px and thins for
    silhouettes shrunk by 2 px (the studio renders the default human: girth 1 is the truth)."""
    out = tmp_path / "demo"
    rc = main(["demo", "--out", str(out), "--frames", "3", "--cameras", "4", "--workers", "1",
               "--motion", str(CLIP), "--no-video", "--quiet", "--models", "ball",
               "--noise", noise, "--fit-girth"])  # fmt: skip
    assert rc == 0
    for motion in ("cmu_131_01_first40", "fast_arm_rotations"):
        per = json.loads((out / "ball" / motion / "summary.json").read_text())
        girth = per["settings"]["girth"]
        assert (girth > 1.0) if thicker else (girth < 1.0), (motion, girth)
