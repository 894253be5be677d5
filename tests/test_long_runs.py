"""What long runs need: memory that does not grow with the frames (the studio keeps only its
last frames' views), a run folder that keeps what was computed without rewriting everything
after every frame, a clip that stands where it stands whatever --frames says, and summary
figures that show the worst frames, not only the mean."""

from __future__ import annotations

import json

import numpy as np
import pytest

import twistcap.run.folder as run_folder
from tests.helpers import CLIP, with_
from tests.test_pipeline import RIG, _Interrupted, _run
from twistcap.app.demo import clip_frames, demo_motion, motion_names, short_clips
from twistcap.config import DemoConfig
from twistcap.run.summary import longest_run
from twistcap.sources.studio import VIEW_CACHE_FRAMES, StudioSource
from twistcap.synth.motions import fast_arm_rotations
from twistcap.synth.noise import NoiseSpec


def test_the_studio_keeps_only_its_last_frames_and_draws_them_again_alike(human):
    """With blobs and holes (noise seeded per frame and camera): frame 0's views drawn again,
    after the cache has moved on, are the first drawing's to the pixel."""
    poses = fast_arm_rotations(human, 3 * VIEW_CACHE_FRAMES)
    studio = StudioSource(human, RIG, poses, NoiseSpec.parse("blobs_holes"))
    first = studio.views(0)
    for k in range(len(poses)):
        studio.views(k)
    assert len(studio._views) == VIEW_CACHE_FRAMES and 0 not in studio._views
    again = studio.views(0)
    assert again is not first
    for a, b in zip(first, again, strict=True):
        np.testing.assert_array_equal(a.mask.bits, b.mask.bits)
        np.testing.assert_array_equal(a.contour.pixels, b.contour.pixels)


def test_a_killed_run_resumes_from_the_last_poses_it_saved(human, tmp_path, monkeypatch):
    """poses.npz rewritten after the first frame and then not for the rest of the run (its
    share of the time made tiny), and a run that dies without its last rewrite (flush made a
    no-op, as under SIGKILL) after 5 of 8 frames: resumed, it goes on from the frame poses.npz
    holds, drops the CSV rows after it, and ends as an uninterrupted run."""
    motion = fast_arm_rotations(human, 8)
    whole = _run(human, motion, tmp_path / "whole")
    monkeypatch.setattr(run_folder, "SAVE_SHARE", 1e-9)  # one rewrite, then none for ages
    monkeypatch.setattr(run_folder.RunFolder, "flush", lambda self: None)
    with pytest.raises(KeyboardInterrupt):
        _run(human, motion, tmp_path / "part", _Interrupted(StudioSource(human, RIG, motion), 5))
    with np.load(tmp_path / "part" / "poses.npz") as z:
        saved = z["frame"].size
    rows = (tmp_path / "part" / "diagnostics.csv").read_text().splitlines()
    assert saved == 1 and len(rows) == 1 + 5
    monkeypatch.undo()
    again = _run(human, motion, tmp_path / "part", resume=True)
    assert again["resumed_from_frame"] == saved and again["frames"] == 8
    with (
        np.load(tmp_path / "whole" / "poses.npz") as a,
        np.load(tmp_path / "part" / "poses.npz") as b,
    ):
        np.testing.assert_array_equal(a["params"], b["params"])
    for name in ("joints.csv", "joints.trc"):
        assert (tmp_path / "whole" / name).read_text() == (tmp_path / "part" / name).read_text()
    assert again["mpjpe_mm"] == whole["mpjpe_mm"]


def test_a_clip_stands_where_it_stands_whatever_the_frames():
    """The first frames of a clip are the same poses whether 5 or all are asked for, and asking
    for more frames than a clip has says how many it has."""
    cfg = with_(DemoConfig(), studio={"motion": str(CLIP)})
    clip = motion_names(cfg)[0]
    few, _ = demo_motion(cfg, clip, 5)
    every, _ = demo_motion(cfg, clip, 10**6)
    assert len(every) == clip_frames(cfg, clip) < 10**6
    for a, b in zip(few, every[:5], strict=True):
        np.testing.assert_array_equal(a.root, b.root)
        np.testing.assert_array_equal(a.rotations, b.rotations)
    long = with_(cfg, studio={"frames": len(every) + 1})
    assert short_clips(long) == {clip: len(every)}
    assert short_clips(with_(cfg, studio={"frames": len(every)})) == {}


def test_the_longest_run_of_frames():
    assert longest_run(np.array([], bool)) == 0
    assert longest_run(np.array([False, False])) == 0
    assert longest_run(np.array([True, False, True, True, False, True, True, True])) == 3
    assert longest_run(np.ones(4, bool)) == 4


def test_the_summary_gives_the_worst_frames(human, tmp_path):
    """p99, frames over 50 and 100 mm and the longest run over 100 mm, against the joint errors
    in poses.npz; the frames and limbs declared lost, against its lost_limbs."""
    motion = fast_arm_rotations(human, 6)
    summary = _run(human, motion, tmp_path / "run")
    with np.load(tmp_path / "run" / "poses.npz") as z:
        E, frames, lost = z["joint_error_mm"], z["frame"], z["lost_limbs"]
    assert summary["p99_joint_error_mm"] == pytest.approx(np.percentile(E, 99))
    assert summary["frames_over_50mm"] == frames[E.max(axis=1) > 50].tolist()
    assert summary["longest_run_over_100mm"] == longest_run(E.max(axis=1) > 100)
    assert summary["frames_with_a_limb_lost"] == frames[np.char.str_len(lost) > 0].tolist()
    for limb, figures in summary["limbs_lost"].items():
        declared = np.array([limb in str(x).split() for x in lost])
        assert figures == {"frames": int(declared.sum()), "longest_run": longest_run(declared)}
    on_disk = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert on_disk["p99_joint_error_mm"] == summary["p99_joint_error_mm"]
