"""Model files: save/load round trip, and every validation failure names the joint or field."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest

from twistcap.body import ModelFileError, load_model, save_model
from twistcap.body.model_file import mesh_to_arrays


def write_model(tmp_path: Path, human, mutate_doc=None, mutate_mesh=None) -> Path:
    path = tmp_path / "m.json"
    save_model(path, "test", human.skeleton, {"decimated": human.mesh})
    if mutate_doc is not None:
        doc = json.loads(path.read_text())
        mutate_doc(doc)
        path.write_text(json.dumps(doc))
    if mutate_mesh is not None:
        arrays = mesh_to_arrays(human.mesh, human.skeleton)
        mutate_mesh(arrays)
        np.savez(tmp_path / "m.decimated.npz", **arrays)
    return path


def joint(doc, name):
    return next(j for j in doc["joints"] if j["name"] == name)


def test_save_load_round_trip(tmp_path, human):
    path = write_model(tmp_path, human)
    back = load_model(path)
    assert back.skeleton.names == human.skeleton.names
    np.testing.assert_allclose(back.skeleton.centres_rest, human.skeleton.centres_rest, atol=1e-9)
    np.testing.assert_allclose(back.skeleton.axes_rest, human.skeleton.axes_rest, atol=1e-8)
    np.testing.assert_allclose(back.mesh.weights, human.mesh.weights, atol=1e-15)
    np.testing.assert_array_equal(back.mesh.faces, human.mesh.faces)
    np.testing.assert_array_equal(back.skeleton.limits, human.skeleton.limits)


def test_joints_may_come_in_any_order(tmp_path, human):
    path = write_model(tmp_path, human, lambda d: d["joints"].reverse())
    back = load_model(path)
    assert back.skeleton.names[0] == "Hips"
    for j, p in enumerate(back.skeleton.parents):
        assert p < j  # topological
    np.testing.assert_allclose(
        back.mesh.weights,
        human.mesh.weights[:, [human.skeleton.index(n) for n in back.skeleton.names]],
    )


def _set(name, key, value):
    def f(doc):
        joint(doc, name)[key] = value

    return f


CASES = [
    (
        _set("LeftForeArm", "parent", "LeftElbow"),
        r"joint 'LeftForeArm': unknown parent 'LeftElbow'",
    ),
    (
        lambda d: _set("Spine", "parent", "LeftArm")(d),
        r"joint '\w+': the parents form a cycle \(.*Spine.*LeftArm.*\)",
    ),
    (_set("LeftLeg", "axes", [[0.0, 0.0, 0.0]]), r"joint 'LeftLeg': axis 0 has zero length"),
    (
        _set("LeftLeg", "axes", [[float("nan"), 1.0, 0.0]]),
        r"joint 'LeftLeg': axis 0 is not 3 finite numbers",
    ),
    (
        _set("LeftLeg", "axes", []),
        r"joint 'LeftLeg': a revolute joint needs 1 axes in field 'axes', got 0",
    ),
    (
        _set("LeftFoot", "axes", [[1.0, 0, 0], [2.0, 0, 0]]),
        r"joint 'LeftFoot': the two saddle axes are parallel",
    ),
    (_set("Neck", "kind", "hinge"), r"joint 'Neck': field 'kind': unknown joint kind 'hinge'"),
    (_set("Neck", "centre", [0.0, 1.0]), r"joint 'Neck': field 'centre' must have 3 numbers"),
    (
        _set("Neck", "centre", [0.0, float("inf"), 1.0]),
        r"joint 'Neck': field 'centre' must be 3 finite numbers",
    ),
    (_set("LeftLeg", "limits", [[1.0, 0.0]]), r"joint 'LeftLeg': field 'limits' must be 1 pairs"),
    (_set("Hips", "parent", "Spine"), r"joint 'Hips': the root joint cannot have a parent"),
    (_set("Spine", "parent", None), r"joint 'Spine': field 'parent' is missing"),
    (lambda d: d["joints"].append(dict(joint(d, "Neck"))), r"joint 'Neck': the name is used twice"),
    (lambda d: d.update(version=7), r"unsupported model format version 7"),
    (lambda d: d.update(format="obj"), r"field 'format' must be 'twistcap-model'"),
    (lambda d: joint(d, "Neck").pop("centre"), r"joint 'Neck': field 'centre' is missing"),
    (lambda d: d.update(meshes={"decimated": "missing.npz"}), r"missing.npz: mesh file not found"),
]


@pytest.mark.parametrize(("mutate", "message"), CASES, ids=[c[1][:40] for c in CASES])
def test_broken_skeletons_are_rejected_with_a_clear_message(tmp_path, human, mutate, message):
    path = write_model(tmp_path, human, mutate_doc=mutate)
    with pytest.raises(ModelFileError, match=message) as info:
        load_model(path)
    assert str(path) in str(info.value)  # the message says which file


def _weights_off(a):
    first = a["skin_vertex"] == 17
    a["skin_weight"] = np.where(first, a["skin_weight"] * 0.5, a["skin_weight"])


MESH_CASES = [
    (_weights_off, r"skin weights of vertex 17 sum to 0\.5, not 1"),
    (
        lambda a: a.update(faces=np.where(a["faces"] == 5, 99999, a["faces"])),
        r"field 'faces': face \d+ has vertex index .*99999.* out of range \[0, 4001\)",
    ),
    (
        lambda a: a["skin_vertex"].__setitem__(3, 5000),
        r"field 'skin_vertex': entry 3 names vertex 5000, out of range \[0, 4001\)",
    ),
    (
        lambda a: a["skin_joint"].__setitem__(0, 99),
        r"field 'skin_joint': entry 0 is 99, out of range",
    ),
    (
        lambda a: a.update(skin_joint_names=np.array(["Hips", *["X"] * 15])),
        r"unknown joint\(s\) \['X'",
    ),
    (lambda a: a["skin_weight"].__setitem__(2, -0.1), r"field 'skin_weight': entry 2 is -0.1"),
    (
        lambda a: a["vertices"].__setitem__((10, 1), np.nan),
        r"field 'vertices': vertex 10 is not finite",
    ),
    (lambda a: a.pop("faces"), r"field 'faces' is missing"),
]


@pytest.mark.parametrize(("mutate", "message"), MESH_CASES, ids=[c[1][:40] for c in MESH_CASES])
def test_broken_meshes_are_rejected_with_a_clear_message(tmp_path, human, mutate, message):
    def m(a):
        for k in list(a):
            a[k] = copy.copy(np.array(a[k]))
        mutate(a)

    path = write_model(tmp_path, human, mutate_mesh=m)
    with pytest.raises(ModelFileError, match=message):
        load_model(path)


def test_not_json_is_reported_with_its_position(tmp_path):
    p = tmp_path / "bad.json"
    p.write_text('{"format": "twistcap-model",\n  "version": 1,,}')
    with pytest.raises(ModelFileError, match=r"bad.json: not valid JSON \(line 2"):
        load_model(p)
