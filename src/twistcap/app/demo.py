"""``twistcap demo``: the synthetic studio end to end, as a synthetic source, its truth and the
same pipeline as ``twistcap track``.

By default the default human is moved by two motions, a real CMU capture (subject 131, "start,
walk, stop", retargeted, at 60 fps) and the generated fast arm rotations; ``[studio] motions =
["stress"]`` adds the generated motions of :mod:`twistcap.synth.stress`. They are rendered as silhouettes in
the studio ring (with ``[studio] noise``, through a calibration and a body that may differ), and
each motion is prepared once (:func:`twistcap.prepare.prepare`, its first frames' fits; in
parallel over the motions) and then tracked from its first true pose by every model of
``[studio] models`` (in parallel over the models). ``DIR/<model>/<motion>/`` is each run folder,
``DIR/prepared/<motion>/`` each preparation, and ``DIR/summary.json`` holds, under
``runs.<model>``, the figures over both motions (``mpjpe_mm``, ``max_joint_error_mm``,
``mean_iterations``, ``mean_rounds``, ``fps``, ``frames``, ``frames_over_100mm``,
``lost_frames``, ``status`` per motion) and each motion's own summary under ``motions``.
"""

from __future__ import annotations

import multiprocessing
import sys
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from twistcap.app.session import PREPARED, begin, say_on_stderr, track_prepared
from twistcap.body.pose import Pose
from twistcap.config import RESOLVED, DemoConfig
from twistcap.prepare import is_prepared, lengths_by, load_prepared, prepare
from twistcap.prepare.options import frames_needed
from twistcap.run.tracking import Display
from twistcap.synth.stress import ARMS, CLIP, STRESS_SET
from twistcap.track.icp import usable_cores

DEFAULT_CLIP = "cmu_131_01.bvh"
TARGET_FPS = 60.0
ARMS_ALL_FRAMES = 600  # --frames all: the arm rotations' length, 10 s


def default_clip_path() -> Path:
    return Path(str(resources.files("twistcap") / "data" / "motions" / DEFAULT_CLIP))


def motion_names(cfg: DemoConfig) -> list[str]:
    """The demo's motions in ``[studio] motions`` order, the clip by its file stem."""
    from twistcap.synth.stress import STRESS

    wanted = cfg.studio.motions
    if STRESS_SET in wanted:
        wanted = (CLIP, ARMS, *STRESS)
    stem = Path(cfg.studio.motion or default_clip_path()).stem
    return [stem if m == CLIP else m for m in wanted]


def demo_motion(cfg: DemoConfig, name: str, frames: int) -> tuple[list[Pose], float]:
    """The first ``frames`` poses of the default human in motion ``name`` (all a clip has when
    it has fewer; a stress motion holds its last pose), and their rate. A clip is retargeted
    whole, so that where it stands in the studio does not depend on how many of its frames are
    used."""
    from twistcap.body import load_default_human
    from twistcap.synth.bvh import load_bvh
    from twistcap.synth.motions import fast_arm_rotations
    from twistcap.synth.retarget import retarget_bvh
    from twistcap.synth.stress import FPS, STRESS, stress_motion

    model = load_default_human("decimated")
    if name == ARMS:
        return fast_arm_rotations(model, frames, TARGET_FPS), TARGET_FPS
    if name in STRESS:
        return stress_motion(model, name, frames), FPS
    bvh = load_bvh(cfg.studio.motion or default_clip_path())
    rt = retarget_bvh(bvh, model, stride=max(1, round(bvh.fps / TARGET_FPS)))
    return rt.poses[:frames], rt.fps


def clip_frames(cfg: DemoConfig, name: str) -> int | None:
    """How many frames motion ``name`` has at the rate the demo reads it (``None``: as many as
    asked, the arm rotations)."""
    from twistcap.synth.bvh import load_bvh
    from twistcap.synth.stress import STRESS, stress_frames

    if name == ARMS:
        return None
    if name in STRESS:
        return stress_frames(name)
    bvh = load_bvh(cfg.studio.motion or default_clip_path())
    return -(-bvh.n_frames // max(1, round(bvh.fps / TARGET_FPS)))


def motion_frames(cfg: DemoConfig, name: str) -> int:
    """The frames of motion ``name`` that the demo tracks (``[studio] frames``, at most the
    motion's own; with ``"all"``, all of it)."""
    own = clip_frames(cfg, name)
    if cfg.studio.frames == "all":
        return ARMS_ALL_FRAMES if own is None else own
    return cfg.studio.frames if own is None else min(cfg.studio.frames, own)


def short_clips(cfg: DemoConfig) -> dict[str, int]:
    """The motions with fewer frames than ``[studio] frames`` asks for, and how many they have."""
    if cfg.studio.frames == "all":
        return {}
    lengths = {n: clip_frames(cfg, n) for n in motion_names(cfg)}
    return {n: f for n, f in lengths.items() if f is not None and f < cfg.studio.frames}


def _studio(cfg: DemoConfig, poses: list[Pose], fps: float) -> tuple[Any, Any, Any, Any]:
    """The studio's source of ``poses`` (with the simulated keypoints when asked), its ground
    truth, the tracker's body and the tracker's cameras (both as ``[studio] noise`` makes
    them). The studio renders ``[studio] surface``; the truth and the tracker's body are the
    decimated model's."""
    from twistcap.body import load_default_human
    from twistcap.camera import studio_ring
    from twistcap.sources.base import WithKeypoints
    from twistcap.sources.studio import SimulatedDetector, StudioSource
    from twistcap.synth.noise import NoiseSpec, apply_to_model, apply_to_rig

    noise = NoiseSpec.parse(cfg.studio.noise)
    rendered = load_default_human("decimated")
    rig = studio_ring(cfg.studio.cameras)
    surface = None
    if cfg.studio.surface == "clothed":
        from twistcap.synth.surface import ClothedSurface

        surface = ClothedSurface(load_default_human("full"), poses, fps)
    studio = StudioSource(rendered, rig, poses, noise, surface)
    source: Any = studio
    if cfg.studio.keypoints != "off":
        detector = SimulatedDetector(rendered, rig, poses, float(cfg.studio.keypoints),
                                     seed=noise.seed)  # fmt: skip
        source = WithKeypoints(studio, detector)
    return source, studio.truth(), apply_to_model(rendered, noise), apply_to_rig(rig, noise)


def _prepare_motion(
    name: str, cfg: DemoConfig, out: Path, progress: bool, threads: int = 0
) -> None:
    """Prepare motion ``name`` into ``out/prepared/<name>`` (kept there: a resume reads it).
    The fits use the motion's first frames even when fewer are tracked, so that a run resumed
    with more frames goes on with the same fits."""
    from threadpoolctl import threadpool_limits

    folder = out / PREPARED / name
    if is_prepared(folder):
        return
    with threadpool_limits(1):  # small dense algebra; BLAS threads only contend here
        need = frames_needed(cfg.preparation, cfg.studio.keypoints != "off", auto_pose=False)
        poses, fps = demo_motion(cfg, name, max(motion_frames(cfg, name), need))
        source, _, body, rig = _studio(cfg, poses, fps)
        say = say_on_stderr(progress)
        say(f"{name}: preparing (fit_lengths = {lengths_by(cfg.preparation, source)!r})")
        icp = replace(cfg.tracking, threads=threads)
        prepare(body, rig, source, poses[0], cfg.preparation, icp, folder,
                lambda m: say(f"{name}: {m}"))  # fmt: skip


def _track_model(kind: str, cfg: DemoConfig, out: Path, ctx: tuple[bool, bool],
                 threads: int = 0) -> dict[str, Any]:  # fmt: skip
    """Track every prepared motion with model ``kind``; the per-motion summaries."""
    from threadpoolctl import threadpool_limits

    resume, progress = ctx
    results = {}
    with threadpool_limits(1):
        for name in motion_names(cfg):
            prepared = load_prepared(out / PREPARED / name)
            poses, fps = demo_motion(cfg, name, motion_frames(cfg, name))
            source, truth, _, _ = _studio(cfg, poses, fps)
            results[name] = track_prepared(
                kind, prepared, source, out / kind / name, fps,
                replace(cfg.tracking, threads=threads), cfg.run,
                truth=truth,
                resume=resume, described={"motion": name, "model": kind},
                config=f"../../{RESOLVED}",
                label=f"{kind} {name}",
                display=Display(progress, cfg.studio.models.index(kind)),
            )  # fmt: skip
    return results


def _in_parallel(job: Callable[..., Any], items: Sequence[Any], workers: int,
                 *args: Any) -> list[Any]:  # fmt: skip
    """``[job(item, *args, threads) for item in items]`` in up to ``workers`` processes sharing
    the cores (in this process, with ``threads`` left at its default, for one worker)."""
    if workers < 2 or len(items) < 2:
        return [job(item, *args) for item in items]
    method = "fork" if sys.platform.startswith("linux") else "spawn"
    n = min(workers, len(items))
    threads = max(1, usable_cores() // n)  # the processes share the cores
    with ProcessPoolExecutor(n, mp_context=multiprocessing.get_context(method)) as pool:
        futures = [pool.submit(job, item, *args, threads) for item in items]
        return [f.result() for f in futures]


def run_demo(cfg: DemoConfig, out: Path, resume: bool = False,
             progress: bool = True) -> dict[str, Any]:  # fmt: skip
    """Run the demo (see the module docstring); writes and returns ``out/summary.json``."""
    import time

    from twistcap.provenance import versions
    from twistcap.textfiles import write_json

    t0 = time.perf_counter()
    names = motion_names(cfg)
    short = short_clips(cfg)
    for name, n in short.items():
        print(f"warning: {name} has {n} frames at {TARGET_FPS:g} frames/s; --frames "
              f"{cfg.studio.frames} tracks those {n}", file=sys.stderr)  # fmt: skip
    runs = [out / kind / name for kind in cfg.studio.models for name in names]
    resuming = begin(out, cfg, resume, runs)
    workers = cfg.studio.workers
    _in_parallel(_prepare_motion, names, workers, cfg, out, progress)
    per_model = _in_parallel(_track_model, list(cfg.studio.models), workers, cfg, out,
                             (resuming, progress))  # fmt: skip
    summary = {
        "demo": f"synthetic studio: default human, {', '.join(names)}",
        "config": RESOLVED,
        "versions": versions(),
        "runs": {m: combine(r) for m, r in zip(cfg.studio.models, per_model, strict=True)},
        "clips_shorter_than_frames": short,
        "wall_s": time.perf_counter() - t0,
    }
    write_json(out / "summary.json", summary)
    if cfg.run.report:
        from twistcap.run.report import write_index

        write_index(out, {f"{kind}/{name}": s for kind, r in zip(cfg.studio.models, per_model,
                                                                  strict=True)
                          for name, s in r.items()})  # fmt: skip
    return summary


def combine(per_motion: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Figures over all motions of one model (frame-weighted means, maxima)."""
    runs = [r for r in per_motion.values() if r.get("frames")]
    n = np.array([r["frames"] for r in runs], dtype=float)
    fit_s = sum(r["frames"] / r["fps"] for r in runs if r.get("fps"))

    def wmean(key: str) -> float | None:
        vals = [r.get(key) for r in runs]
        if not runs or any(v is None for v in vals):
            return None
        return float(np.dot(n, vals) / n.sum())

    return {
        "mpjpe_mm": wmean("mpjpe_mm"),
        "p99_joint_error_mm_worst_motion": max(
            (r.get("p99_joint_error_mm", np.nan) for r in runs), default=None
        ),
        "max_joint_error_mm": max(
            (r.get("max_joint_error_mm", np.nan) for r in runs), default=None
        ),
        "frames_over_50mm": int(sum(len(r.get("frames_over_50mm", [])) for r in runs)),
        "longest_run_over_100mm": max(
            (r.get("longest_run_over_100mm", 0) for r in runs), default=0
        ),
        "mean_iterations": wmean("mean_iterations"),
        "mean_rounds": wmean("mean_rounds"),
        "fps": float(n.sum() / fit_s) if fit_s > 0 else None,
        "frames": int(n.sum()),
        "frames_over_100mm": int(sum(len(r.get("frames_over_100mm", [])) for r in runs)),
        "lost_frames": int(sum(len(r.get("lost_frames", [])) for r in runs)),
        "status": {k: r["status"] for k, r in per_motion.items()},
        "motions": per_motion,
    }


def summary_table(summary: dict[str, Any]) -> str:
    """The demo's figures as a text table (one row per model and motion, one per model)."""

    def fmt(v: Any, spec: str) -> str:
        return "-" if v is None else format(v, spec)

    head = f"{'model':<10} {'motion':<20} {'frames':>6} {'MPJPE mm':>9} {'p99 mm':>7} "
    head += f"{'worst mm':>9} {'>50mm':>6} {'>100mm':>6} {'iters':>6} {'fps':>6} {'IoU':>6}"
    lines = [head, "-" * len(head)]
    for m, run in summary["runs"].items():
        for name, r in run["motions"].items():
            lines.append(
                f"{m:<10} {name:<20} {r.get('frames', 0):>6} {fmt(r.get('mpjpe_mm'), '9.1f')} "
                f"{fmt(r.get('p99_joint_error_mm'), '7.1f')} "
                f"{fmt(r.get('max_joint_error_mm'), '9.1f')} "
                f"{len(r.get('frames_over_50mm', [])):>6} "
                f"{len(r.get('frames_over_100mm', [])):>6} "
                f"{fmt(r.get('mean_iterations'), '6.1f')} {fmt(r.get('fps'), '6.2f')} "
                f"{fmt((r.get('iou') or {}).get('mean'), '6.3f')}"
            )
        lines.append(
            f"{m:<10} {'all':<20} {run['frames']:>6} {fmt(run['mpjpe_mm'], '9.1f')} "
            f"{fmt(run['p99_joint_error_mm_worst_motion'], '7.1f')} "
            f"{fmt(run['max_joint_error_mm'], '9.1f')} {run['frames_over_50mm']:>6} "
            f"{run['frames_over_100mm']:>6} "
            f"{fmt(run['mean_iterations'], '6.1f')} {fmt(run['fps'], '6.2f')}"
        )
    return "\n".join(lines)
