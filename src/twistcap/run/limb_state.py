"""What a run's records say of its limbs, for the restarts of a run that goes on (a resumed
one finds the same state as a run that never stopped)."""

from __future__ import annotations

from collections.abc import Sequence

from twistcap.body.pose import Pose
from twistcap.run.record import FrameRecord
from twistcap.track.limbs import Limb


def last_good(records: Sequence[FrameRecord], limbs: Sequence[Limb]) -> dict[str, Pose]:
    """Each limb's pose in the last of ``records`` where it was not declared lost."""
    out: dict[str, Pose] = {}
    for rec in reversed(records):
        lost = rec.lost_limbs.split()
        out.update({limb.name: rec.pose for limb in limbs
                    if limb.name not in lost and limb.name not in out})  # fmt: skip
        if len(out) == len(limbs):
            break
    return out


def declared_runs(records: Sequence[FrameRecord], limbs: Sequence[Limb]) -> dict[str, int]:
    """Each limb's run of frames declared lost at the end of ``records`` (0: not declared in
    the last one), from which a resumed run knows when the restarts are due."""
    out = {}
    for limb in limbs:
        n = 0
        for rec in reversed(records):
            if limb.name not in rec.lost_limbs.split():
                break
            n += 1
        out[limb.name] = n
    return out
