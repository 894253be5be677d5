"""twistcap benchmarks: ``make bench``.

Each line reports the best and median wall time over repeats, with the goal beside it, and, where
one exists, a baseline measured in the same run (so that machine noise affects both alike).
Results are also written to ``twistcap-out/bench.json``. Timings are never asserted in tests.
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


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", default="twistcap-out/bench.json")
    args = ap.parse_args()
    print(
        f"twistcap benchmarks on {platform.machine()}, Python {platform.python_version()}, "
        f"numpy {np.__version__}"
    )
    bench_lie()
    bench_model_load()
    bench_body()
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"results": RESULTS}, indent=2))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
