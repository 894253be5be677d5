"""``twistcap batch SESSION_DIR``: every trial of a session folder (:mod:`twistcap.app.trials`)
as one Dask task, on a ``LocalCluster`` of one single-threaded worker process per core, or on a
running cluster by its scheduler's address; then ``results/session.csv``, ``index.html`` and
``session.json`` (the scheduler, each worker's peak memory in MiB, the wall time).

A trial that fails is a row with its error; the others go on. A task whose worker dies is run
again by Dask (up to ``distributed.scheduler.allowed-failures`` times) into the same run folder,
from its start, so the result is that of an uninterrupted run. ``--resume`` keeps the trials
that are complete (same configuration) and resumes the others from their last frame. On a
cluster, the workers read the inputs and write the results at the paths the client gives:
the session folder must be on a file system every worker mounts at the same path, which the
batch checks before it submits anything.
"""

from __future__ import annotations

import asyncio
import csv
import json
import os
import sys
import time
import uuid
from pathlib import Path
from typing import Any

from twistcap.app.trials import (
    RESULTS_DIR,
    ROW_COLUMNS,
    failed_row,
    find_trials,
    run_trial,
    shared_caches,
)
from twistcap.config import ConfigError

CONNECT_TIMEOUT_S = 5  # a scheduler that does not answer within this is an error
WORKERS_TIMEOUT_S = 30  # a scheduler without workers for this long is an error
PROGRESS_EVERY_S = 5.0
# Dask's nanny sets this in its workers by default; any value also fixes glibc's mmap threshold,
# so that every image-sized array is mapped and unmapped again (trials then spend much of their
# time in the system). Local clusters start without it; a running cluster's workers are checked
# and warned about.
TRIM_VARIABLE = "MALLOC_TRIM_THRESHOLD_"
TRIM_KEY = f"distributed.nanny.pre-spawn-environ.{TRIM_VARIABLE}"


class BatchError(ConfigError):
    """A batch that cannot start: its message names the scheduler, worker or folder."""


def _can_reach(session: str, results: str) -> tuple[bool, bool, str | None]:
    """On a worker: whether it sees the session folder and can write the results folder, and
    its :data:`TRIM_VARIABLE`."""
    writable = os.path.isdir(results) and os.access(results, os.W_OK)
    return os.path.isdir(session), writable, os.environ.get(TRIM_VARIABLE)


def _connect(client_type: type, scheduler: str) -> Any:
    """A client of the scheduler at ``scheduler``, within :data:`CONNECT_TIMEOUT_S`. Dask's own
    timeout does not cover a peer that accepts the connection and never answers (a web server
    on that port waits for the client to speak first), so the connection is made in a daemon
    thread that is left behind if it does not return in time."""
    import threading

    result: dict[str, Any] = {}

    def connect() -> None:
        try:
            result["client"] = client_type(scheduler, timeout=CONNECT_TIMEOUT_S)
        except BaseException as e:  # whatever the peer's answer made of the handshake
            result["error"] = e

    thread = threading.Thread(target=connect, daemon=True, name="twistcap-connect")
    thread.start()
    thread.join(CONNECT_TIMEOUT_S + 1)
    if "client" in result:
        return result["client"]
    error = result.get("error")
    why = f"{type(error).__name__}: {error}" if error else "it took the connection, said nothing"
    raise BatchError(f"--scheduler {scheduler}: no Dask scheduler answered within "
                     f"{CONNECT_TIMEOUT_S} s ({why})")  # fmt: skip


def _client(scheduler: str | None, workers: int | None) -> tuple[Any, Any]:
    """A Dask client and the cluster it owns (``None`` for a running cluster's)."""
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise BatchError("twistcap batch needs the batch extra: pip install "
                         "'twistcap[batch]' (dask and distributed)") from None  # fmt: skip
    if scheduler:
        client = _connect(Client, scheduler)
        try:
            client.wait_for_workers(1, timeout=WORKERS_TIMEOUT_S)
        except (OSError, TimeoutError, asyncio.TimeoutError):
            client.close()
            raise BatchError(f"--scheduler {scheduler}: no worker joined within "
                             f"{WORKERS_TIMEOUT_S} s") from None  # fmt: skip
        return client, None
    import dask

    from twistcap.track.icp import usable_cores

    environ = dict(os.environ)  # the nannies set their workers' variables here too: undo it
    try:
        with dask.config.set({TRIM_KEY: None}):  # see TRIM_VARIABLE
            cluster = LocalCluster(n_workers=workers or usable_cores(), threads_per_worker=1,
                                   processes=True, dashboard_address=None)  # fmt: skip
    finally:
        os.environ.clear()
        os.environ.update(environ)
    try:
        return Client(cluster), cluster
    except BaseException:
        cluster.close()
        raise


def _peak_rss_mib() -> float:
    """On a worker: its process's peak resident memory, MiB (Linux reports KiB)."""
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _workers_memory(client: Any) -> dict[str, float]:
    """Each worker's peak memory, MiB; empty when a worker cannot answer (the rows are kept)."""
    try:
        return {w: round(mib, 1) for w, mib in client.run(_peak_rss_mib).items()}
    except Exception:  # a worker gone at the end: the session's rows matter more
        return {}


def _check_reach(client: Any, session: Path, results: Path) -> None:
    seen = client.run(_can_reach, str(session), str(results))
    blind = sorted(w for w, (s, _, _) in seen.items() if not s)
    if blind:
        raise BatchError(f"{session}: the worker(s) {blind} cannot see the session folder; on a "
                         "cluster it must be on a file system every worker mounts at this "
                         "path")  # fmt: skip
    readonly = sorted(w for w, (_, r, _) in seen.items() if not r)
    if readonly:
        raise BatchError(f"{results}: the worker(s) {readonly} cannot write the results")
    trimmed = sorted(w for w, (_, _, t) in seen.items() if t is not None)
    if trimmed:
        print(f"warning: the worker(s) {trimmed} run with {TRIM_VARIABLE} set (Dask's default), "
              "which slows twistcap's trials markedly; unset it in the workers' Dask "
              f"configuration ({TRIM_KEY}: null; see docs/sessions.md)", file=sys.stderr)  # fmt: skip


def _state(out: Path, t_start: float) -> tuple[str, str]:
    """A pending trial's state from its run folder: running (with its frames), preparing or
    waiting."""
    summary = out / "summary.json"
    try:
        if summary.stat().st_mtime >= t_start:
            total = json.loads(summary.read_text()).get("frames_total")
            with open(out / "diagnostics.csv") as f:
                done = sum(1 for _ in f) - 1
            return "running", f"{out.name} {done}/{total}"
    except (OSError, ValueError):
        pass
    resolved = out / "config.resolved.toml"
    if resolved.exists() and resolved.stat().st_mtime >= t_start:
        return "preparing", out.name
    return "waiting", out.name


def _wait(futures: dict[str, Any], results: Path, progress: bool) -> dict[str, dict[str, Any]]:
    """Each trial's row as its task ends, with a progress line on stderr now and then."""
    from distributed import wait

    rows: dict[str, dict[str, Any]] = {}
    t_start, last = time.time() - 1.0, 0.0
    while len(rows) < len(futures):
        pending = [f for n, f in futures.items() if n not in rows]
        try:
            wait(pending, timeout=1.0, return_when="FIRST_COMPLETED")
        except (TimeoutError, asyncio.TimeoutError):  # none ended within the second
            pass
        for name, fut in futures.items():
            if name not in rows and fut.done():
                try:
                    rows[name] = fut.result()
                except Exception as e:  # the task itself failed, e.g. its workers kept dying
                    rows[name] = failed_row(name, str(results / name), e)
        if progress and (time.time() - last >= PROGRESS_EVERY_S or len(rows) == len(futures)):
            last = time.time()
            print(_progress_line(futures, rows, results, t_start), file=sys.stderr)
    return rows


def _progress_line(futures: dict[str, Any], rows: dict[str, dict], results: Path,
                   t_start: float) -> str:  # fmt: skip
    failed = sum(1 for r in rows.values() if r["status"] == "failed")
    states: dict[str, list[str]] = {"running": [], "preparing": [], "waiting": []}
    for name in futures:
        if name not in rows:
            state, text = _state(results / name, t_start)
            states[state].append(text)
    running = f" ({', '.join(states['running'])} frames)" if states["running"] else ""
    return (f"batch: {len(rows) - failed} done, {failed} failed, {len(states['running'])} "
            f"running{running}, {len(states['preparing'])} preparing, "
            f"{len(states['waiting'])} waiting")  # fmt: skip


def run_batch(session: Path, out: Path | None = None, scheduler: str | None = None,
              workers: int | None = None, resume: bool = False, only: list[str] | None = None,
              progress: bool = True) -> list[dict[str, Any]]:  # fmt: skip
    """Run the session's trials (see the module docstring); the rows of ``session.csv``."""
    t0 = time.perf_counter()
    session = session.absolute()
    results = (out or session / RESULTS_DIR).absolute()
    names = find_trials(session, only, results)
    shared = shared_caches(session, names)
    if shared:
        raise BatchError("trials may not share a detection cache ([input] cache): they would "
                         f"overwrite each other's: {shared}")  # fmt: skip
    results.mkdir(parents=True, exist_ok=True)
    client, cluster = _client(scheduler, workers)
    try:
        _check_reach(client, session, results)
        batch = uuid.uuid4().hex[:8]  # task keys unique to this batch
        futures = {n: client.submit(run_trial, str(session), n, str(results / n), resume,
                                    key=f"twistcap-trial-{n}-{batch}") for n in names}  # fmt: skip
        rows = _wait(futures, results, progress)
        memory = _workers_memory(client)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    ordered = [rows[n] for n in names]
    write_session_summary(results, ordered)
    _write_session_json(results, scheduler, memory, time.perf_counter() - t0)
    return ordered


def _write_session_json(results: Path, scheduler: str | None, memory: dict[str, float],
                        wall_s: float) -> None:  # fmt: skip
    from twistcap.provenance import versions
    from twistcap.textfiles import write_json

    write_json(results / "session.json", {
        "scheduler": scheduler or "local cluster", "workers_peak_rss_mib": memory,
        "wall_s": wall_s, "versions": versions()})  # fmt: skip


def write_session_summary(results: Path, rows: list[dict[str, Any]]) -> None:
    """``session.csv`` (one row per trial) and ``index.html`` (each trial's report)."""
    from twistcap.run.report import write_index

    with open(results / "session.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(ROW_COLUMNS))
        w.writeheader()
        w.writerows(rows)
    summaries = {}
    for r in rows:
        try:
            summaries[r["trial"]] = json.loads((results / r["trial"] / "summary.json").read_text())
        except (OSError, ValueError):
            summaries[r["trial"]] = {}
        if r["status"] == "failed":
            summaries[r["trial"]]["status"] = f"failed: {r['error']}"
    write_index(results, summaries)
