"""twistcap benchmarks: ``make bench``.

Each line reports the best and median wall time over repeats, with the goal beside it, and, where
one exists, a baseline measured in the same run (so that machine noise affects both alike).
Results are also written to ``twistcap-out/bench.json``. Timings are never asserted in tests.
On Linux each group of lines is followed by the share of CPU time the host took from this machine
meanwhile (steal): on a shared virtual machine, a high share means slow figures.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

RESULTS: list[dict[str, Any]] = []


def measure(fn: Callable[[], object], repeat: int = 7, warmup: int = 1) -> tuple[float, float]:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times), statistics.median(times)


def fmt(seconds: float) -> str:
    if seconds < 1e-3:
        return f"{seconds * 1e6:8.1f} us"
    if seconds < 1.0:
        return f"{seconds * 1e3:8.2f} ms"
    return f"{seconds:8.2f} s "


def report(
    name: str,
    best: float,
    median: float,
    goal: str = "",
    baseline: float | None = None,
    note: str = "",
) -> None:
    extra = ""
    if baseline is not None:
        extra = f"  baseline {fmt(baseline)}  ratio {best / baseline:5.2f}"
    print(f"{name:58s} best {fmt(best)}  median {fmt(median)}{extra}  {goal}  {note}".rstrip())
    RESULTS.append(
        {
            "name": name,
            "best_s": best,
            "median_s": median,
            "goal": goal,
            "baseline_s": baseline,
            "note": note,
        }
    )


def bench_lie() -> None:
    from scipy.spatial.transform import Rotation

    from twistcap import lie

    rng = np.random.default_rng(0)
    phi = rng.normal(size=(1_000_000, 3))
    R = lie.so3_exp(phi)
    b_exp, _ = measure(lambda: Rotation.from_rotvec(phi).as_matrix(), repeat=5)
    o_exp, mo_exp = measure(lambda: lie.so3_exp(phi), repeat=5)
    report(
        "so3_exp, 1e6 rotation vectors (baseline: scipy from_rotvec)",
        o_exp,
        mo_exp,
        "goal: ratio <= 1",
        b_exp,
    )
    b_log, _ = measure(lambda: Rotation.from_matrix(R).as_rotvec(), repeat=3)
    o_log, mo_log = measure(lambda: lie.so3_log(R), repeat=5)
    report(
        "so3_log, 1e6 rotation matrices (baseline: scipy as_rotvec)",
        o_log,
        mo_log,
        "goal: ratio <= 1",
        b_log,
    )
    xi = rng.normal(size=(100_000, 6))
    g = lie.se3_exp(xi)
    report("se3_exp, 1e5 twists", *measure(lambda: lie.se3_exp(xi), repeat=5))
    report("se3_log, 1e5 rigid motions", *measure(lambda: lie.se3_log(g), repeat=5))


def bench_model_load() -> None:
    code = (
        "import time; t=time.perf_counter();"
        "from twistcap.body import load_default_human; m=load_default_human('full');"
        "print(time.perf_counter()-t)"
    )
    times = [
        float(subprocess.check_output([sys.executable, "-c", code]).decode()) for _ in range(3)
    ]
    report(
        "default human: import + load (full mesh), fresh process",
        min(times),
        statistics.median(times),
        "goal: < 1 s",
    )


def bench_body() -> None:
    from twistcap.body import forward_kinematics, load_default_human, point_jacobian, skin_vertices
    from twistcap.body.poses import reach_pose

    for mesh in ("decimated", "full"):
        model = load_default_human(mesh)
        pose = reach_pose(model)
        sk = model.skeleton

        def fk_skin(model=model, pose=pose, sk=sk):
            return skin_vertices(forward_kinematics(sk, pose), model.mesh)

        goal = "goal: < 1 ms" if mesh == "decimated" else ""
        report(
            f"forward kinematics + skinning, {mesh} ({model.mesh.n_vertices} vertices)",
            *measure(fk_skin, repeat=50),
            goal,
        )
    model = load_default_human("decimated")
    pose = reach_pose(model)
    kin = forward_kinematics(model.skeleton, pose)
    X = skin_vertices(kin, model.mesh)
    seg = model.mesh.dominant_segment
    report(
        f"point Jacobian, all {X.shape[0]} decimated vertices (N x 3 x {model.skeleton.n_dof})",
        *measure(lambda: point_jacobian(model.skeleton, kin, X, seg), repeat=20),
    )


def bench_solver() -> None:
    from twistcap.body.poses import reach_pose, walk_pose
    from twistcap.camera import studio_ring
    from twistcap.solve import ModelPoints, dense_system, lines_through_points, normal_equations
    from twistcap.solve.solver import _solve_plain

    model = load_default_human_cached()
    rig = studio_ring()
    pts = ModelPoints.from_mesh(model.mesh)
    lines = lines_through_points(rig, pts, model.vertices(reach_pose(model)))
    from twistcap.body import forward_kinematics

    kin = forward_kinematics(model.skeleton, walk_pose(model))

    def normal():
        ne = normal_equations(model.skeleton, kin, lines)
        return _solve_plain(ne.AtA, ne.Atb, 1e-12)[0]

    def qr():
        A, b = dense_system(model.skeleton, kin, lines)
        return np.linalg.lstsq(A, b, rcond=None)[0]

    d_n, d_q = normal(), qr()
    rel = float(np.abs(d_n - d_q).max() / np.abs(d_q).max())
    b_qr, _ = measure(qr, repeat=5)
    report(
        f"build + solve A Delta = b, normal equations ({len(lines)} constraints, 8 cams)",
        *measure(normal, repeat=30),
        "goal: < 5 ms",
        b_qr,
        f"baseline: QR (lstsq on A); steps agree to {rel:.1e} (relative)",
    )


def bench_raster() -> None:
    from twistcap.body.poses import reach_pose
    from twistcap.camera import studio_ring
    from twistcap.render.raster import rasterize

    model = load_default_human_cached()
    rig = studio_ring()
    verts = model.vertices(reach_pose(model))
    faces = model.mesh.faces
    results = {}
    for label, kw in (
        ("whole image", {}),
        ("cropped", {"crop": True}),
        ("cropped, back faces culled", {"crop": True, "cull_back_faces": True}),
    ):

        def all_cams(kw=kw):
            for cam in rig:
                rasterize(cam, verts, faces, **kw)

        results[label] = measure(all_cams, repeat=10)
    best, med = results["whole image"]
    report(
        f"silhouette + depth raster, decimated ({faces.shape[0]} triangles), 1000x1000, per camera",
        best / len(rig), med / len(rig), "goal: < 2 ms (tracking issue)",
        note="; ".join(f"{k} {v[0] / len(rig) * 1e3:.2f} ms" for k, v in results.items()),
    )  # fmt: skip
    # the throughput the tracker gets: the 8 cameras cropped and culled (the tracker's
    # default), one thread per core (the rasteriser releases the GIL), against the same
    # cameras one after the other
    from concurrent.futures import ThreadPoolExecutor

    from twistcap.track.icp import CULL_BACK_FACES, usable_cores

    cull = CULL_BACK_FACES
    with ThreadPoolExecutor(usable_cores()) as pool:

        def threaded():
            list(pool.map(
                lambda cam: rasterize(cam, verts, faces, crop=True, cull_back_faces=cull), rig
            ))  # fmt: skip

        best_t, med_t = measure(threaded, repeat=10)
    label = "cropped, back faces culled" if cull else "cropped"
    report(
        f"the same, {label}, 8 cameras in {usable_cores()} threads, per camera (throughput)",
        best_t / len(rig), med_t / len(rig), "",
        baseline=results[label][0] / len(rig),
        note="baseline: the cameras one after the other",
    )  # fmt: skip


def bench_nearest() -> None:
    """The matches' nearest-point queries on one camera's real sizes (a studio contour and the
    model's outline at the next frame), against scipy's KD-tree in the same run."""
    from scipy.spatial import cKDTree

    from twistcap.camera import studio_ring
    from twistcap.silhouette.nearest import PointGrid
    from twistcap.silhouette.outline import model_outline
    from twistcap.synth.motions import fast_arm_rotations

    model = load_default_human_cached()
    cam = studio_ring()[0]
    poses = fast_arm_rotations(model, 12)
    contour = _studio_views(model, [cam], poses[10:11])[0][0]
    verts = model.vertices(poses[9])
    _, outline = model_outline(cam, verts, model.mesh.faces)
    grid, tree = contour.grid, cKDTree(contour.pixels)
    d_grid, _ = grid.query(outline)
    assert np.array_equal(d_grid, tree.query(outline)[0])  # the same distances, bit for bit
    n_q, n_c = len(outline), len(contour.pixels)
    b_tree, _ = measure(lambda: tree.query(outline), repeat=200)
    report(
        f"nearest contour pixel of {n_q} outline vertices ({n_c} contour pixels), grid",
        *measure(lambda: grid.query(outline), repeat=200), "", b_tree,
        note="baseline: scipy cKDTree.query; the same distances",
    )  # fmt: skip
    b_build, _ = measure(lambda: cKDTree(outline), repeat=200)
    report(
        f"search structure over the {n_q} outline vertices (built every round), grid",
        *measure(lambda: PointGrid.build(outline), repeat=200), "", b_build,
        note="baseline: scipy cKDTree",
    )  # fmt: skip


def _studio_views(model, rig, poses):
    from twistcap.sources.studio import StudioSource

    src = StudioSource(model, rig, poses)
    return [[v.contour for v in src.views(k)] for k in range(len(poses))]


def bench_icp_round() -> None:
    from twistcap.camera import studio_ring
    from twistcap.synth.motions import fast_arm_rotations
    from twistcap.track.icp import IcpOptions, SilhouetteFitter

    model = load_default_human_cached()
    rig = studio_ring()
    poses = fast_arm_rotations(model, 2)
    views = _studio_views(model, rig, poses)
    fitter = SilhouetteFitter(model, rig, IcpOptions(max_rounds=1))
    best, med = measure(lambda: fitter.fit(views[1], poses[0]), repeat=10)
    report(
        "one ICP round, 8 cameras (render, outline, match, lines, 3 solver steps)",
        best, med, "",
    )  # fmt: skip


def _track(fitter: Any, frames: list[Any], start: Any) -> list[Any]:
    """Every frame fitted from the previous frame's pose."""
    fits = []
    for contours in frames:
        fits.append(fitter.fit(contours, fits[-1].pose if fits else start))
    return fits


def bench_tracking() -> None:
    from twistcap.camera import studio_ring
    from twistcap.synth.motions import fast_arm_rotations
    from twistcap.track.icp import IcpOptions, SilhouetteFitter

    model = load_default_human_cached()
    rig = studio_ring()
    poses = fast_arm_rotations(model, 30)
    frames = _studio_views(model, rig, poses)
    walls = {}
    # cameras in turn (the baseline, with the breakdown), then in threads; then the paper's rays
    # instead of the default tangent planes, and the outline at half resolution, in threads
    for threads, planes, scale in ((1, True, 1.0), (0, True, 1.0), (0, False, 1.0), (0, True, 0.5)):
        opts = IcpOptions(threads=threads, tangent_planes=planes, outline_scale=scale)
        # warm-up: this configuration's compiled kernels are built (or loaded from numba's
        # cache) outside its timing
        fitter = SilhouetteFitter(model, rig, opts)
        _track(fitter, frames[:2], poses[0])
        fitter.close()
        fitter = SilhouetteFitter(model, rig, opts)
        t0 = time.perf_counter()
        fits = _track(fitter, frames, poses[0])
        wall = walls[threads, planes, scale] = time.perf_counter() - t0
        fitter.close()
        rounds = np.mean([f.rounds for f in fits])
        note = f"{len(frames) / wall:.2f} frames/s, {rounds:.1f} ICP rounds per frame"
        if threads == 1:
            parts = ", ".join(f"{k} {v / wall * 100:.0f}%" for k, v in fitter.timings.items())
            note = f"{note}; {parts}"
            label = "cameras in turn"
            base = None
        elif scale != 1.0:
            label = "outline at half resolution, cameras in threads (against full resolution)"
            base = walls[0, True, 1.0] / len(frames)
        elif planes:
            label = "cameras in threads, one per core"
            base = walls[1, True, 1.0] / len(frames)
        else:
            label = "rays instead of tangent planes, cameras in threads (against the planes)"
            base = walls[0, True, 1.0] / len(frames)
        report(
            f"silhouette tracking, 8 cameras, {len(frames)} frames of fast arm rotations, "
            f"{label}, per frame",
            wall / len(frames), wall / len(frames), "goal: >= 10 frames/s", baseline=base,
            note=note,
        )  # fmt: skip
    _bench_limb_check(model, rig, poses, walls[0, True, 1.0] / len(frames))


def _bench_limb_check(model, rig, poses, tracking_s: float) -> None:
    """What the lost-limb check adds to every frame (one render per camera and the limbs'
    shares), and what the restarts cost in a frame with one limb lost (the left arm turned
    0.8 rad), both against a tracked frame in threads."""
    from twistcap.body.kinematics import apply_update
    from twistcap.sources.studio import StudioSource
    from twistcap.track.icp import FrameFit, IcpOptions, SilhouetteFitter
    from twistcap.track.limb_check import check_limbs
    from twistcap.track.limbs import limbs_of
    from twistcap.track.recovery import recover_limbs

    views = StudioSource(model, rig, poses).views(0)
    limbs = limbs_of(model)
    best, med = measure(lambda: check_limbs(model, rig, poses[0], views, limbs), repeat=5)
    report("lost-limb check, 8 cameras, per frame", best, med, baseline=tracking_s,
           note="against a tracked frame (cameras in threads)")  # fmt: skip
    sk = model.skeleton
    delta = np.zeros(sk.n_dof)
    delta[sk.dof_offsets[sk.index("LeftArm")]] = 0.8
    lost = FrameFit(apply_update(sk, poses[0], delta), 1, 1, 1.0, np.zeros(len(rig), np.int64), 1.0)
    fitter = SilhouetteFitter(model, rig, IcpOptions(threads=0))
    contours = [v.contour for v in views]
    fitter.fit(contours, poses[0])  # warm-up
    _, rec = recover_limbs(fitter, views, lost)
    best, med = measure(lambda: recover_limbs(fitter, views, lost), repeat=3)
    fitter.close()
    report("lost-limb restarts, one arm lost, 8 cameras, per frame", best, med, baseline=tracking_s,
           note=f"{rec.restarts} restarts, replaced by {rec.replaced_by or 'none'}; against a "
           "tracked frame")  # fmt: skip


RECORDING = Path(__file__).parents[1] / "examples" / "pose2sim-demo"


def bench_recording(frames: int = 30) -> None:
    """The real recording, its first ``frames`` frames: person segmentation (MediaPipe, per
    camera frame) and tracking (both cues, from cached detections), separately."""
    import tempfile

    from twistcap.keypoints.mediapipe_pose import mediapipe_available

    if not mediapipe_available():
        print("recording benchmarks skipped: the video extra (mediapipe) is not installed")
        return
    from twistcap.calibration import load_calibration
    from twistcap.calibration.check import fit_to_video_sizes
    from twistcap.keypoints.initialise import fit_subject, initial_pose
    from twistcap.keypoints.triangulate import triangulate
    from twistcap.sources.segmented import SegmentedVideoSource
    from twistcap.track.icp import IcpOptions, SilhouetteFitter

    rig = load_calibration(RECORDING / "Calib.qca.txt")
    sizes = {"cam01": (1080, 1920), "cam02": (1080, 1920), "cam03": (1088, 1920),
             "cam04": (1088, 1920)}  # fmt: skip
    rig = fit_to_video_sizes(rig, sizes)
    videos = {c: str(RECORDING / f"{c}.mp4") for c in rig.names}
    with tempfile.TemporaryDirectory() as tmp:
        src = SegmentedVideoSource(rig, videos, tmp, end=frames)
        t0 = time.perf_counter()
        views = [src.views(k) for k in range(frames)]
        wall = time.perf_counter() - t0
        n = src.frames_detected
        report(
            "person segmentation (MediaPipe Pose, full model), 1080x1920, per camera frame",
            src.seconds_detecting / n, src.seconds_detecting / n,
            note=f"{n / src.seconds_detecting:.1f} camera frames/s in the detector; "
            f"{n / wall:.1f} with video decoding and mask cleaning",
        )  # fmt: skip
        kps = [src.keypoints(k) for k in range(frames)]
        src.close()
    _bench_person_calibration(rig, np.stack(kps), src.keypoint_set.names)
    P = np.stack([triangulate(rig, kp).points for kp in kps])
    model = fit_subject(load_default_human_cached(), src.keypoint_set, P).model
    pose = initial_pose(model, src.keypoint_set, P[0])
    for cues in ("both", "silhouettes", "keypoints"):
        fitter = SilhouetteFitter(model, rig, IcpOptions(cues=cues), src.keypoint_set)
        p = pose
        fits = []
        t0 = time.perf_counter()
        for v, kp in zip(views, kps, strict=True):
            fits.append(fitter.fit([x.contour for x in v], p, kp))
            p = fits[-1].pose
        wall = time.perf_counter() - t0
        if cues == "both":
            _bench_angles(model, fits, wall / frames, fitter.timings["covariance"] / frames)
        work = sum(fitter.timings.values())  # summed over the threads
        parts = ", ".join(f"{k} {t / work * 100:.0f}%" for k, t in fitter.timings.items())
        fitter.close()
        report(
            f"tracking the recording, 4 cameras 1080x1920, cues {cues}, per frame",
            wall / frames, wall / frames,
            note=f"{frames / wall:.2f} frames/s; share of the work: {parts}",
        )  # fmt: skip


def _bench_person_calibration(rig, kps, names) -> None:
    """The cameras posed from the recording's person (its detected keypoints; the detection is
    the segmentation benchmark's)."""
    from twistcap.calibration.person import person_extrinsics

    # the rig's poses are not read: its intrinsics only
    best, med = measure(lambda: person_extrinsics(rig, kps, names, 1.64), repeat=3)
    report(f"camera poses from the person, recording, {kps.shape[0]} frames x 4 cameras", best,
           med, note="keypoints detected beforehand")  # fmt: skip


def _bench_angles(model, fits, tracking_s: float, covariance_s: float) -> None:
    """What the joint angles add to a frame of the recording: the pose's covariance (inside the
    fit), the angles' sigmas, and the angles decomposed and written (angles.csv, angles.mot)."""
    import tempfile

    from twistcap.body.anatomy import anatomy_of
    from twistcap.body.angle_sigma import AngleSigma
    from twistcap.export.angles import write_angles_csv, write_mot

    anatomy = anatomy_of(model)
    t0 = time.perf_counter()
    sigma_of = AngleSigma(anatomy, model.skeleton)
    setup = time.perf_counter() - t0
    t0 = time.perf_counter()
    sigma = np.array([sigma_of.sigmas(f.pose, f.covariance) for f in fits])
    sigmas_s = (time.perf_counter() - t0) / len(fits)
    t0 = time.perf_counter()
    values, flags = anatomy.angles([f.pose for f in fits])
    n = len(fits)
    with tempfile.TemporaryDirectory() as tmp:
        frames, times = np.arange(n), np.arange(n) / 60.0
        write_angles_csv(Path(tmp) / "a.csv", anatomy, frames, times, values, sigma, flags)
        write_mot(Path(tmp) / "a.mot", anatomy, times, values)
    files_s = (time.perf_counter() - t0) / n
    added = covariance_s + sigmas_s + files_s
    report("joint angles and their sigmas on the recording, per frame", added, added,
           baseline=tracking_s,
           note=f"covariance {covariance_s * 1e3:.2f} ms (inside the fit), sigmas "
           f"{sigmas_s * 1e3:.2f} ms, angles and files {files_s * 1e3:.2f} ms; once per run "
           f"{setup * 1e3:.0f} ms; baseline: the tracking per frame, cues both")  # fmt: skip
    import importlib.util

    if importlib.util.find_spec("opensim") is None:
        print("OpenSim benchmark skipped: the opensim extra is not installed")
        return
    from twistcap.export.opensim_ik import run_opensim

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        try:
            err = run_opensim(Path(tmp), model, [f.pose for f in fits], np.arange(n), 60.0,
                              mass_kg=70.0)  # fmt: skip
        except RuntimeError as e:  # OpenSim's ScaleTool fails in some processes (CHANGELOG)
            print(f"OpenSim benchmark: OpenSim's tools failed in this process ({e})")
            return
        wall = time.perf_counter() - t0
    report(f"OpenSim scaling and inverse kinematics on the recording, {n} frames, per frame",
           wall / n, wall / n, baseline=tracking_s,
           note=f"whole step {wall:.2f} s; marker RMS median "
           f"{1000 * np.median(err['rms_m']):.1f} mm, max {1000 * err['rms_m'].max():.1f} mm; "
           "baseline: the tracking per frame, cues both")  # fmt: skip


def load_default_human_cached():
    from twistcap.body import load_default_human

    return load_default_human("decimated")


def bench_grid(workers: int, both: bool) -> None:
    import tempfile
    from dataclasses import replace

    from twistcap.experiments.grid import run_grid
    from twistcap.experiments.setup import PAPER_SOLVER

    for limits in (True, False) if both else (True,):
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            s = run_grid(Path(tmp), workers=workers, progress=False,
                         options=replace(PAPER_SOLVER, joint_limits=limits))  # fmt: skip
            wall = time.perf_counter() - t0
        runs = sum(len(v["iterations"]) for d in s["starts"].values() for v in d.values())
        its = sum(sum(v["iterations_run"]) for d in s["starts"].values() for v in d.values())
        label = "with" if limits else "without"
        report(
            f"grid experiment, 1000 targets x 2 starts x 2 models, {label} hinge limits",
            wall, wall, "goal: < 60 s on 2 cores",
            note=f"{workers} workers, {runs} solves, {its} iterations, "
            f"{wall / its * 1e3 * workers:.2f} ms/iteration",
        )  # fmt: skip


def cpu_jiffies() -> tuple[int, int] | None:
    """``(all, steal)`` CPU time since boot from ``/proc/stat`` (Linux), or ``None``: steal is the
    time this virtual machine's CPUs were ready to run but the host ran something else."""
    try:
        with open("/proc/stat") as f:
            fields = [int(x) for x in f.readline().split()[1:]]
    except (OSError, ValueError):
        return None
    return sum(fields[:8]), fields[7] if len(fields) > 7 else 0


def steal_note(before: tuple[int, int] | None, after: tuple[int, int] | None) -> str:
    """The share of CPU time stolen by the host between two :func:`cpu_jiffies` readings."""
    if before is None or after is None or after[0] <= before[0]:
        return ""
    share = (after[1] - before[1]) / (after[0] - before[0])
    return f"  [host took {100 * share:.1f} % of the CPU time (steal) during these lines]"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", default="twistcap-out/bench.json")
    ap.add_argument(
        "--skip-grid", action="store_true", help="skip the full grid experiment (minutes)"
    )
    ap.add_argument("--workers", type=int, default=2, help="processes for the grid (default: 2)")
    ap.add_argument("--grid-both", action="store_true",
                    help="also time the grid without hinge limits (about 8 minutes more)")  # fmt: skip
    ap.add_argument("--only", default="",
                    help="comma-separated benchmarks to run (lie, model_load, body, solver, "
                    "raster, nearest, icp_round, tracking, recording, grid, viewer, batch, "
                    "calibration, people); "
                    "default: all")  # fmt: skip
    args = ap.parse_args()
    sys.path.insert(0, str(Path(__file__).parent))
    from batch import bench_batch
    from calibration import bench_calibration
    from people import bench_people
    from viewer import bench_viewer

    print(
        f"twistcap benchmarks on {platform.machine()}, Python {platform.python_version()}, "
        f"numpy {np.__version__}"
    )
    benches: dict[str, Callable[[], None]] = {
        "lie": bench_lie, "model_load": bench_model_load, "body": bench_body,
        "solver": bench_solver, "raster": bench_raster, "nearest": bench_nearest,
        "icp_round": bench_icp_round,
        "tracking": bench_tracking, "recording": bench_recording,
        "grid": lambda: bench_grid(args.workers, args.grid_both),
        "viewer": lambda: bench_viewer(report, measure),
        "batch": lambda: bench_batch(report),
        "calibration": lambda: bench_calibration(report, measure),
        "people": lambda: bench_people(report, measure),
    }  # fmt: skip
    only = [b for b in args.only.split(",") if b] or list(benches)
    unknown = sorted(set(only) - set(benches))
    if unknown:
        ap.error(f"unknown benchmark(s) {unknown}; known: {sorted(benches)}")
    for name in only:
        if name == "grid" and args.skip_grid:
            continue
        before, first = cpu_jiffies(), len(RESULTS)
        benches[name]()
        note = steal_note(before, cpu_jiffies())
        if note:  # machine noise beside the figures it affects
            print(note)
            for r in RESULTS[first:]:
                r["steal_note"] = note.strip()
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    from twistcap.provenance import versions

    out.write_text(json.dumps({"versions": versions(), "results": RESULTS}, indent=2))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
