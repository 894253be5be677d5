"""A run's frame records held as one growing array per field, so that a long run's records cost
their numbers' bytes, not a Python object per frame and per array."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any, overload

import numpy as np

from twistcap.body.pose import Pose
from twistcap.run.record import FrameRecord

POSE_FIELDS = ("root", "rotations", "angles")
FIELDS = tuple(f.name for f in dataclasses.fields(FrameRecord) if f.name != "pose")
FIRST_CAPACITY = 64  # frames; doubled when full


def _dtype(annotation: str) -> type:
    """The array type of a FrameRecord field from its annotation (a string: see __future__)."""
    for marker, dtype in (("bool", np.bool_), ("int", np.int64)):
        if marker in annotation:
            return dtype
    return np.float64


DTYPES = {f.name: _dtype(str(f.type)) for f in dataclasses.fields(FrameRecord)}
DTYPES.update({"pose." + name: np.float64 for name in POSE_FIELDS})


class FrameTable(Sequence[FrameRecord]):
    """The frame records of a run, in order: ``table[k]`` is the ``k``-th record (its arrays
    read-only views), :meth:`column` a field's values over all frames. A field's shape is that
    of the first record that has it, its type the one its annotation names (see ``DTYPES``); a
    field that is ``None`` in some records (e.g. the keypoint errors of a frame without
    keypoints) is kept with a mask of where it is given, and comes back as ``None`` there."""

    def __init__(self) -> None:
        self._n, self._capacity = 0, 0
        self._arrays: dict[str, np.ndarray] = {}  # field -> (capacity, *shape)
        self._given: dict[str, np.ndarray] = {}  # field -> (capacity,) bool, where not None
        self._strings: dict[str, list[str]] = {}

    def __len__(self) -> int:
        return self._n

    def _grow(self) -> None:
        self._capacity = max(FIRST_CAPACITY, 2 * self._capacity)
        for group in (self._arrays, self._given):
            for name, a in group.items():
                grown = np.zeros((self._capacity, *a.shape[1:]), a.dtype)
                grown[: self._n] = a[: self._n]
                group[name] = grown

    def _checked(self, name: str, value: Any) -> Any:
        """``value`` as the column ``name`` stores it; a shape unlike the earlier frames' is
        refused."""
        if value is None or isinstance(value, str):
            return value
        a = np.asarray(value, dtype=DTYPES.get(name, np.float64))
        column = self._arrays.get(name)
        if column is not None and a.shape != column.shape[1:]:
            raise ValueError(f"FrameRecord.{name} of frame {self._n} has shape {a.shape}, the "
                             f"earlier frames' {column.shape[1:]}")  # fmt: skip
        return a

    def _put(self, name: str, value: Any) -> None:
        if isinstance(value, str):
            self._strings.setdefault(name, [""] * self._n).append(value)
            return
        if name not in self._given:
            self._given[name] = np.zeros(self._capacity, bool)
        if value is None:
            return
        if name not in self._arrays:
            self._arrays[name] = np.zeros((self._capacity, *value.shape), value.dtype)
        self._arrays[name][self._n] = value
        self._given[name][self._n] = True

    def append(self, rec: FrameRecord, **extra: np.ndarray) -> None:
        """Add ``rec`` after the last record, and ``extra`` columns of the caller's (arrays of
        the same shape in every record, read back by :meth:`column` only). A record with a
        field of another shape than the earlier records' is refused whole."""
        values = {"pose." + name: getattr(rec.pose, name) for name in POSE_FIELDS}
        values.update({name: getattr(rec, name) for name in FIELDS}, **extra)
        values = {name: self._checked(name, v) for name, v in values.items()}  # before any write
        if self._n == self._capacity:
            self._grow()
        for name, value in values.items():
            self._put(name, value)
        self._n += 1

    def column(self, name: str) -> np.ndarray:
        """``(N, ...)`` the field ``name`` (``pose.root`` etc. for the pose's) over every
        record, read-only; a field that some record has as ``None`` is refused (see
        :meth:`filled`)."""
        if name in self._strings:
            return np.array(self._strings[name], dtype=str)
        if name not in self._arrays and self._n == 0:
            return np.zeros(0, DTYPES.get(name, np.float64))
        if name not in self._arrays or not self._given[name][: self._n].all():
            raise ValueError(f"FrameRecord.{name} is None in some of the {self._n} records")
        view = self._arrays[name][: self._n]
        view.flags.writeable = False
        return view

    def filled(self, name: str, fill: Any) -> np.ndarray:
        """``(N, ...)`` the field ``name`` over every record, ``fill`` (one record's value)
        where a record has ``None``."""
        fill = np.asarray(fill, dtype=DTYPES.get(name, np.float64))
        if name not in self._arrays:
            return np.broadcast_to(fill, (self._n, *fill.shape)).copy()
        out = self._arrays[name][: self._n].copy()
        out[~self._given[name][: self._n]] = fill
        return out

    def given(self, name: str) -> np.ndarray:
        """``(N,)`` where the field ``name`` is not ``None``."""
        return self._given[name][: self._n].copy()

    def _value(self, name: str, k: int) -> Any:
        if name in self._strings:
            return self._strings[name][k]
        if name not in self._arrays or not self._given[name][k]:
            return None
        value = self._arrays[name][k]
        if value.ndim == 0:
            return value.item()
        value = value.view()
        value.flags.writeable = False
        return value

    def _pose(self, k: int) -> Pose:
        return Pose(*(self._value("pose." + name, k) for name in POSE_FIELDS))

    def _record(self, k: int) -> FrameRecord:
        return FrameRecord(pose=self._pose(k), **{name: self._value(name, k) for name in FIELDS})

    @overload
    def __getitem__(self, k: int) -> FrameRecord: ...
    @overload
    def __getitem__(self, k: slice) -> list[FrameRecord]: ...
    def __getitem__(self, k: int | slice) -> FrameRecord | list[FrameRecord]:
        if isinstance(k, slice):
            return [self._record(i) for i in range(*k.indices(self._n))]
        if not -self._n <= k < self._n:
            raise IndexError(f"record {k} of {self._n}")
        return self._record(k % self._n)

    def poses(self) -> list[Pose]:
        """Every record's pose."""
        return [self._pose(k) for k in range(self._n)]
