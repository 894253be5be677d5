"""Helpers the tests share (fixtures are in conftest.py)."""

from __future__ import annotations

from pathlib import Path

EXAMPLES = Path(__file__).parents[1] / "examples"
CLIP = Path(__file__).parent / "data" / "cmu_131_01_first40.bvh"
TOOLS = Path(__file__).parents[1] / "tools"


def track(cfg, out, resume=False):
    """``twistcap track`` on a configuration object, quietly; its summary."""
    from twistcap.app.track import run_track

    return run_track(cfg, out, "test.toml", resume=resume, progress=False)


def with_(cfg, **sections):
    """``cfg`` with some options of its sections replaced: ``with_(cfg, tracking={...})``."""
    from dataclasses import replace

    return replace(cfg, **{s: replace(getattr(cfg, s), **v) for s, v in sections.items()})


def unposed(rig):
    """``rig``'s intrinsics, every camera at the origin: what an intrinsic calibration gives."""
    return rig.at_origin()


def pose_errors(got, truth) -> tuple[float, float]:
    """The mean over cameras of the rotation error (degrees) and centre error (mm) of the rig
    ``got`` against ``truth``."""
    import numpy as np

    pairs = list(zip(got, truth, strict=True))
    rot = [np.degrees(np.arccos(np.clip((np.trace(g.R_cam_world @ t.R_cam_world.T) - 1) / 2,
                                        -1, 1))) for g, t in pairs]  # fmt: skip
    centre = [1000 * np.linalg.norm(g.centre_world - t.centre_world) for g, t in pairs]
    return float(np.mean(rot)), float(np.mean(centre))
