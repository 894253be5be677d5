"""The exported BVH in Blender itself: its own importer, with its defaults, must put every bone
head where the model's joint centre is, frame by frame (run when ``TWISTCAP_BLENDER_PYTHON``
names a Python with Blender as a module, ``pip install bpy``, in an environment of its own,
or where ``blender`` is on the PATH; skipped otherwise)."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest

from tests.viewers import blender_command
from twistcap.app.demo import default_clip_path
from twistcap.body import load_default_human
from twistcap.export.bvh import write_bvh
from twistcap.synth.bvh import load_bvh
from twistcap.synth.motions import fast_arm_rotations
from twistcap.synth.retarget import retarget_bvh

TOOL = Path(__file__).parents[1] / "tools" / "blender_bvh_heads.py"


@pytest.mark.parametrize("motion", ["fast_arm_rotations", "cmu"])
def test_blender_puts_the_bone_heads_on_the_joint_centres(motion, tmp_path):
    model = load_default_human("decimated")
    if motion == "cmu":
        poses = retarget_bvh(load_bvh(default_clip_path()), model, frames=slice(0, 40),
                             stride=2).poses  # fmt: skip
    else:
        poses = fast_arm_rotations(model, 20)
    write_bvh(tmp_path / "motion.bvh", model, poses, fps=60.0)
    command = blender_command(TOOL, str(tmp_path / "motion.bvh"), str(tmp_path / "heads.json"))
    subprocess.run(command, check=True, capture_output=True)
    got = json.loads((tmp_path / "heads.json").read_text())
    names = model.skeleton.names
    assert sorted(got["heads"]) == sorted(names)
    heads = np.stack([np.array(got["heads"][n]) for n in names], axis=1)  # (frames, joints, 3)
    truth = np.stack([model.kinematics(p).centres_world for p in poses])
    assert heads.shape == truth.shape
    # Blender keeps bones in single precision: a micrometre is its rounding at a metre
    np.testing.assert_allclose(heads, truth, rtol=0, atol=1e-5)
    # its rest armature is the model's rest pose with the root at the origin (see bvh_export)
    q = model.skeleton.centres_rest
    rest = np.array([got["rest_heads"][n] for n in names])
    np.testing.assert_allclose(rest, q - q[0], rtol=0, atol=1e-5)
