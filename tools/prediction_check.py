"""Track the default demo's two motions (clean, ball joints, 90 frames each) from the previous
pose or with constant-velocity prediction, and print for each how far tracking got, its MPJPE
over the frames fitted, the worst joint, the frames with a joint over 100 mm and the matching
rounds per frame: the measurement behind the prediction figures in the README ("Benchmarks",
"Options tried") and in :mod:`twistcap.track.sequence`.

Run from the repository root: ``python tools/prediction_check.py [--predict]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from threadpoolctl import threadpool_limits

from twistcap.body import load_default_human
from twistcap.camera import studio_ring
from twistcap.demo import DemoOptions, demo_motions
from twistcap.synth.studio import StudioSource
from twistcap.track.icp import IcpOptions, SilhouetteFitter
from twistcap.track.sequence import TrackingLost, track_sequence


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--predict", action="store_true", help="constant-velocity prediction")
    args = ap.parse_args()
    with threadpool_limits(1):  # as the demo
        model = load_default_human("decimated")
        rig = studio_ring()
        for name, (poses, _fps) in demo_motions(DemoOptions()).items():
            studio = StudioSource(model, rig, poses)
            views = [[v.contour for v in studio.views(k)] for k in range(len(poses))]
            truth = studio.truth()
            fitter = SilhouetteFitter(model, rig, IcpOptions())
            lost = "no"
            t0 = time.perf_counter()
            try:
                fits = track_sequence(fitter, views, poses[0], predict=args.predict).fits
            except TrackingLost as exc:
                lost = str(exc)
                fits = exc.result.fits if exc.result is not None else []
            wall = time.perf_counter() - t0
            fitter.close()
            if not fits:
                print(f"{name}: no frame fitted ({lost})")
                continue
            E = np.array([
                1000.0 * np.linalg.norm(
                    model.kinematics(f.pose).centres_world - truth.joints_world[k], axis=1
                )
                for k, f in enumerate(fits)
            ])  # fmt: skip
            over = np.flatnonzero(E.max(axis=1) > 100.0)
            print(
                f"{name}: {len(fits)} frames fitted, lost: {lost}; MPJPE {E.mean():.2f} mm, "
                f"worst joint {E.max():.1f} mm, frames over 100 mm: {over.size}"
                f"{f' (first {over[0]})' if over.size else ''}; "
                f"{np.mean([f.rounds for f in fits]):.2f} rounds, "
                f"{1000.0 * wall / len(fits):.0f} ms per frame"
            )


if __name__ == "__main__":
    main()
