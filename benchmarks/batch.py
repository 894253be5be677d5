"""``twistcap batch`` on 1 and on 2 workers: the wall time of a 4-trial session of the example
recording (frames 0-19, 20-39, 40-59 and 60-79, each trial with its four videos, segmented from
scratch: each batch writes to a results folder of its own), the 2-worker time against the
1-worker time of the same run (goal: ratio <= 0.6), and each worker's peak memory. Beside it,
the trials' own mean wall time on 2 workers against 1: what two workers on the machine's cores do
to each other (the batch's ratio is at least half of it).

The batches run in the order 1, 2, 2, 1 workers and each figure is the mean of its two runs, so
that a machine whose speed drifts during the minutes this takes (a shared host) slows both
alike."""

from __future__ import annotations

import json
import shutil
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from twistcap.app.batch import run_batch

DEMO = Path(__file__).parents[1] / "examples" / "pose2sim-demo"
CAMERAS = ("cam01", "cam02", "cam03", "cam04")
TRIAL_FRAMES = 20
TRIALS = 4
ORDER = (1, 2, 2, 1)  # workers per batch, in turn: see the docstring


def _session(root: Path) -> Path:
    session = root / "session"
    (session / "calibration").mkdir(parents=True)
    shutil.copy(DEMO / "Calib.qca.txt", session / "calibration")
    text = (DEMO / "track.toml").read_text().replace('file = "Calib.qca.txt"', "")
    (session / "session.toml").write_text(text)
    for t in range(TRIALS):
        folder = session / f"trial{t + 1}"
        folder.mkdir()
        for c in CAMERAS:
            shutil.copy(DEMO / f"{c}.mp4", folder)
        first = t * TRIAL_FRAMES
        (folder / "trial.toml").write_text(f"[input]\nfirst = {first}\n"
                                           f"end = {first + TRIAL_FRAMES}\n")  # fmt: skip
    return session


def bench_batch(report: Callable[..., None]) -> None:
    times: dict[int, list[float]] = {1: [], 2: []}
    memory: dict[int, float] = {}
    trial_s: dict[int, list[float]] = {1: [], 2: []}  # each trial's own wall time
    frames = 0
    with tempfile.TemporaryDirectory() as tmp:
        session = _session(Path(tmp))
        for run, workers in enumerate(ORDER):
            out = Path(tmp) / f"results-{run}"
            t0 = time.perf_counter()
            rows = run_batch(session, out, workers=workers, progress=False)
            times[workers].append(time.perf_counter() - t0)
            failed = [r["trial"] for r in rows if r["status"] != "complete"]
            if failed:
                raise RuntimeError(f"the benchmark's trials {failed} did not complete: {rows}")
            frames = sum(r["frames"] for r in rows)
            trial_s[workers] += [r["wall_s"] for r in rows]
            peaks = json.loads((out / "session.json").read_text())["workers_peak_rss_mib"]
            memory[workers] = max(memory.get(workers, 0.0), *peaks.values())
    mean = {w: sum(t) / len(t) for w, t in times.items()}
    per_trial = {w: sum(t) / len(t) for w, t in trial_s.items()}
    for workers in (1, 2):
        report(f"twistcap batch, recording, {TRIALS} trials x {frames // TRIALS} frames, "
               f"{workers} worker(s)", mean[workers], mean[workers],
               goal="goal: 2 workers / 1 worker <= 0.6 (ratio of the means)" if workers == 2
               else "", baseline=mean[1] if workers == 2 else None,
               note=f"runs {', '.join(f'{t:.1f}' for t in times[workers])} s (order "
               f"{ORDER}), best and median their mean; peak memory per worker "
               f"{memory[workers]:.0f} MiB; a trial's own wall time {per_trial[workers]:.1f} s"
               + (f" ({per_trial[2] / per_trial[1]:.2f} x its time on 1 worker: the workers "
                  "slow each other)" if workers == 2 else ""))  # fmt: skip
