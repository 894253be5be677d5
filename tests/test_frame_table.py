"""The frame table gives back the records it was given, field for field, past its growth."""

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from twistcap.body.pose import Pose
from twistcap.run.record import FrameRecord
from twistcap.run.table import FIRST_CAPACITY, FrameTable

J, C = 3, 2


def _record(k: int, rng: np.random.Generator) -> FrameRecord:
    root = np.eye(4)
    root[:3, :3], root[:3, 3] = Rotation.random(random_state=k).as_matrix(), rng.normal(size=3)
    pose = Pose(root, Rotation.random(J, random_state=k + 1).as_matrix(), rng.normal(size=(J, 2)))
    keypoints = k % 3 == 0  # some frames with keypoints, some without
    return FrameRecord(
        frame=10 + 2 * k, pose=pose, joints_world=rng.normal(size=(J, 3)), rounds=k % 4,
        iterations=3 * k, residual_px=float(rng.uniform()), condition=float(k + 1),
        seconds=0.01 * k, correspondences=rng.integers(0, 90, C), iou=rng.uniform(size=C),
        keypoint_px=rng.uniform(size=C) if keypoints else None,
        keypoint_swapped=np.array([k % 2 == 0, False]) if keypoints else None,
        index=k, notes='{"cam1": "no person"}' if k % 5 == 0 else "",
        lost_limbs="LeftArm" if k % 7 == 0 else "",
    )  # fmt: skip


def _same(a: FrameRecord, b: FrameRecord) -> None:
    for f in dataclasses.fields(FrameRecord):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if f.name == "pose":
            for part in ("root", "rotations", "angles"):
                np.testing.assert_array_equal(getattr(x, part), getattr(y, part))
        elif x is None or y is None:
            assert x is None and y is None, f.name
        else:
            np.testing.assert_array_equal(x, y, err_msg=f.name)
            assert type(x) is type(y) or isinstance(x, np.ndarray), f.name


def test_the_records_come_back_as_given_past_the_table_s_growth():
    rng = np.random.default_rng(3)
    records = [_record(k, rng) for k in range(2 * FIRST_CAPACITY + 5)]
    table = FrameTable()
    for r in records:
        table.append(r, params=np.full(4, r.frame, float))
    assert len(table) == len(records)
    for k in (0, 1, FIRST_CAPACITY, len(records) - 1, -1, -len(records)):
        _same(table[k], records[k])
    for a, b in zip(table, records, strict=True):
        _same(a, b)
    assert [r.frame for r in table[5:9]] == [r.frame for r in records[5:9]]
    np.testing.assert_array_equal(table.column("params")[:, 0], [r.frame for r in records])
    np.testing.assert_array_equal(table.column("pose.rotations")[7], records[7].pose.rotations)
    assert list(table.column("lost_limbs")) == [r.lost_limbs for r in records]
    with pytest.raises(IndexError):
        table[len(records)]


def test_a_field_missing_in_some_records_is_masked_and_filled():
    rng = np.random.default_rng(4)
    records = [_record(k, rng) for k in range(10)]
    table = FrameTable()
    for r in records:
        table.append(r)
    given = [r.keypoint_px is not None for r in records]
    np.testing.assert_array_equal(table.given("keypoint_px"), given)
    filled = table.filled("keypoint_px", np.full(C, np.nan))
    for row, r in zip(filled, records, strict=True):
        expected = np.full(C, np.nan) if r.keypoint_px is None else r.keypoint_px
        np.testing.assert_array_equal(row, expected)
    # a field no record has: all fill; the record's own arrays cannot be written through
    assert np.isnan(table.filled("triangulation_px", np.full(C, np.nan))).all()
    with pytest.raises(ValueError):
        table[2].iou[0] = 5.0
    with pytest.raises(ValueError):
        table.column("iou")[0, 0] = 5.0
    with pytest.raises(ValueError, match="keypoint_px is None in some of the 10 records"):
        table.column("keypoint_px")  # not zeros that would pass for values


def test_a_record_of_another_shape_is_refused_with_its_field_and_frame():
    rng = np.random.default_rng(5)
    table = FrameTable()
    table.append(dataclasses.replace(_record(0, rng), subject_iou=np.zeros(C)))
    # refused at its last field, after its keypoints and notes were taken
    odd = dataclasses.replace(_record(3, rng), notes="x", subject_iou=np.zeros(C + 1))
    assert odd.keypoint_px is not None
    with pytest.raises(ValueError, match=r"FrameRecord.subject_iou of frame 1 has shape \(3,\)"):
        table.append(odd)
    second = _record(5, rng)  # no keypoints: nothing of the refused row may show through
    assert second.keypoint_px is None and second.subject_iou is None
    table.append(second)
    assert len(table) == 2 and len(table.column("notes")) == 2
    _same(table[1], second)
    # the refused row was the first with a field of its own: that field's shape is still open
    odd = dataclasses.replace(_record(6, rng), angle_sigma=np.zeros(4),
                              subject_iou=np.zeros(C + 1))  # fmt: skip
    with pytest.raises(ValueError, match=r"FrameRecord\.subject_iou"):
        table.append(odd)
    third = dataclasses.replace(_record(7, rng), angle_sigma=np.zeros(5))
    table.append(third)
    _same(table[2], third)
