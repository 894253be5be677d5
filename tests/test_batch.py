"""``twistcap batch``: a session of trials on a Dask LocalCluster and on a real scheduler with
its workers, against ``twistcap track`` on the same inputs; a worker killed mid-trial, a client
killed mid-batch, and bad sessions."""

from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("distributed", reason="the batch extra: pip install 'twistcap[batch]'")

from tests.helpers import EXAMPLES
from twistcap.app.batch import BatchError, _check_reach, run_batch
from twistcap.app.trials import run_trial, trial_config
from twistcap.cli import main
from twistcap.config import ConfigError

STUDIO = EXAMPLES / "studio"
BIN = Path(sys.executable).parent
# the files a run writes that hold no timing: equal byte for byte for the same inputs
DATA_FILES = ("joints.csv", "motion.bvh", "joints.trc", "joints.c3d", "motion.glb")
PREPARED_FILES = ("prepared/body.json", "prepared/body.decimated.npz", "prepared/cameras.json",
                  "prepared/start_pose.npz")  # fmt: skip


def studio_session(root: Path, trials: dict[str, str], frames: int = 6) -> Path:
    """A session of the studio example's silhouettes: ``trials`` maps a trial's name to its
    ``trial.toml`` text ('' for none)."""
    session = root / "session"
    (session / "calibration").mkdir(parents=True)
    shutil.copy(STUDIO / "cameras.json", session / "calibration")
    cams = "".join(f'[input.cameras.cam0{i}]\nmasks = "{STUDIO}/masks/cam0{i}/*.png"\n'
                   for i in range(8))  # fmt: skip
    (session / "session.toml").write_text(
        f'[initial_pose]\npose = "{STUDIO}/initial_pose.json"\n'
        f'[input]\nkind = "masks"\nfps = 60.0\nend = {frames}\n{cams}'
        f'[truth]\njoints = "{STUDIO}/truth_joints.csv"\n'
        '[preparation]\nfit_lengths = "off"\n[run]\noverlay_video = false\n'
    )
    for name, text in trials.items():
        (session / name).mkdir()
        if text:
            (session / name / "trial.toml").write_text(text)
    return session


def same_run(a: Path, b: Path) -> None:
    """Two run folders hold the same tracking: the data files, the figures and the preparation
    byte for byte, every array of poses.npz but the seconds, diagnostics.csv but its seconds
    column (summary.json and report.html hold timings; config.resolved.toml the paths)."""
    figures = sorted(p.relative_to(a) for p in a.glob("*/*.png"))
    assert figures == sorted(p.relative_to(b) for p in b.glob("*/*.png")) and figures
    for name in (*DATA_FILES, *figures, *PREPARED_FILES):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    with np.load(a / "poses.npz") as x, np.load(b / "poses.npz") as y:
        assert set(x.files) == set(y.files)
        for key in x.files:
            if key != "seconds":
                np.testing.assert_array_equal(x[key], y[key], err_msg=key)

    def rows(p: Path) -> list[dict]:
        with open(p / "diagnostics.csv", newline="") as f:
            return [{k: v for k, v in r.items() if k != "seconds"} for r in csv.DictReader(f)]

    assert rows(a) == rows(b)


def _session_rows(results: Path) -> dict[str, dict]:
    with open(results / "session.csv", newline="") as f:
        return {r["trial"]: r for r in csv.DictReader(f)}


# --- the example recording on a LocalCluster ------------------------------------------------


@pytest.fixture(scope="module")
def recording_session(tmp_path_factory):
    """The example recording as a session: two trials of 4 frames (frames 0-3 and 4-7), each
    with the four videos in its folder, and one whose cam02 video is corrupt."""
    pytest.importorskip("mediapipe", reason="the video extra: pip install 'twistcap[video]'")
    demo = EXAMPLES / "pose2sim-demo"
    session = tmp_path_factory.mktemp("recording") / "session"
    (session / "calibration").mkdir(parents=True)
    shutil.copy(demo / "Calib.qca.txt", session / "calibration")
    text = (demo / "track.toml").read_text()
    (session / "session.toml").write_text(text.replace('file = "Calib.qca.txt"', "")
                                          .replace("overlay_every = 25", "overlay_every = 2"))  # fmt: skip
    for name, first in (("t1", 0), ("t2", 4), ("corrupt", 0)):
        folder = session / name
        folder.mkdir()
        for c in ("cam01", "cam02", "cam03", "cam04"):
            shutil.copy(demo / f"{c}.mp4", folder)
        (folder / "trial.toml").write_text(f"[input]\nfirst = {first}\nend = {first + 4}\n"
                                           "[run]\noverlay_video = false\n")  # fmt: skip
    (session / "corrupt" / "cam02.mp4").write_bytes(b"\0" * 4096)
    rows = run_batch(session, workers=2, progress=False)
    return session, {r["trial"]: r for r in rows}


def test_a_session_on_a_local_cluster_gives_what_track_gives(recording_session, tmp_path):
    session, rows = recording_session
    results = session / "results"
    assert [rows[t]["status"] for t in ("corrupt", "t1", "t2")] == ["failed", "complete",
                                                                   "complete"]  # fmt: skip
    assert "cam02" in rows["corrupt"]["error"] and "corrupt" not in rows["t1"]["error"]
    assert rows["t1"]["frames"] == 4 and rows["t2"]["frames"] == 4
    # the summary lists every trial, the failed one with its message
    listed = _session_rows(results)
    assert sorted(listed) == ["corrupt", "t1", "t2"]
    assert listed["corrupt"]["error"] == rows["corrupt"]["error"]
    assert float(listed["t1"]["iou_mean"]) == pytest.approx(rows["t1"]["iou_mean"])
    index = (results / "index.html").read_text()
    assert 'href="t1/report.html"' in index and "failed: " in index
    # twistcap track on one trial's inputs (its videos and frames)
    demo_text = (EXAMPLES / "pose2sim-demo" / "track.toml").read_text()
    for trial, first in (("t1", 0), ("t2", 4)):
        folder = session / trial
        calibration = session / "calibration" / "Calib.qca.txt"
        standalone = demo_text.replace('"Calib.qca.txt"', f'"{calibration}"')
        for c in ("cam01", "cam02", "cam03", "cam04"):
            standalone = standalone.replace(f'"{c}.mp4"', f'"{folder}/{c}.mp4"')
        standalone = standalone.replace("overlay_every = 25", "overlay_every = 2")
        frames = f"first = {first}\nend = {first + 4}\n"  # segmented anew, in its own folder
        standalone = standalone.replace("[input]\n", f"[input]\n{frames}")
        (tmp_path / f"{trial}.toml").write_text(standalone)
        assert main(["track", str(tmp_path / f"{trial}.toml"), "--out", str(tmp_path / trial),
                     "--quiet", "--no-overlay-video"]) == 0  # fmt: skip
        same_run(results / trial, tmp_path / trial)


# --- a real scheduler and its workers ----------------------------------------------------------


def start_scheduler(tmp_path: Path) -> tuple[subprocess.Popen, str]:
    """``dask scheduler`` on localhost, once it has written its address; the process and the
    address."""
    file = tmp_path / "scheduler.json"
    proc = subprocess.Popen([str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port",
                             "0", "--scheduler-file", str(file), "--no-dashboard"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    t_end = time.monotonic() + 60
    while not file.exists():
        if time.monotonic() > t_end:
            proc.kill()
            raise AssertionError("the scheduler did not start")
        time.sleep(0.1)
    return proc, json.loads(file.read_text())["address"]


def stop(procs: list[subprocess.Popen]) -> None:
    for p in reversed(procs):
        p.terminate()
    for p in procs:
        try:
            p.wait(timeout=20)
        except subprocess.TimeoutExpired:
            p.kill()


@pytest.fixture
def dask_cluster(tmp_path):
    """``dask scheduler`` and two ``dask worker`` processes on localhost; the address."""
    config = tmp_path / "dask-config"  # the workers' configuration docs/sessions.md gives
    config.mkdir()
    (config / "twistcap.yaml").write_text("distributed:\n  nanny:\n    pre-spawn-environ:\n"
                                          "      MALLOC_TRIM_THRESHOLD_: null\n")  # fmt: skip
    env = {**os.environ, "DASK_CONFIG": str(config)}
    scheduler, address = start_scheduler(tmp_path)
    procs = [scheduler]
    try:
        for _ in range(2):
            procs.append(subprocess.Popen(
                [str(BIN / "dask"), "worker", address, "--nthreads", "1", "--nworkers", "1",
                 "--no-dashboard"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                env=env))  # fmt: skip
        yield address
    finally:
        stop(procs)


def _kill_a_worker_mid_trial(address: str, results: Path) -> str:
    """SIGKILL the worker process running a trial once that trial has tracked a frame; the
    trial's name."""
    from distributed import Client

    with Client(address, timeout=10) as client:
        t_end = time.monotonic() + 120
        while time.monotonic() < t_end:
            for worker, keys in client.processing().items():
                for key in keys:
                    trial = str(key).removeprefix("twistcap-trial-").rsplit("-", 1)[0]
                    diag = results / trial / "diagnostics.csv"
                    if diag.exists() and len(diag.read_text().splitlines()) >= 3:
                        pid = client.run(os.getpid, workers=[worker])[worker]
                        os.kill(pid, signal.SIGKILL)
                        return trial
            time.sleep(0.02)
    raise AssertionError("no trial was seen running")


def test_a_running_scheduler_and_a_killed_worker(dask_cluster, tmp_path):
    session = studio_session(tmp_path, {"ball": "", "rev": '[model]\nkind = "revolute3"\n'},
                             frames=24)  # fmt: skip
    results = session / "results"
    batch = subprocess.Popen([str(BIN / "twistcap"), "batch", str(session), "--scheduler",
                              dask_cluster, "--quiet"], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)  # fmt: skip
    try:
        killed = _kill_a_worker_mid_trial(dask_cluster, results)
        _, err = batch.communicate(timeout=300)
    finally:
        if batch.poll() is None:
            batch.kill()
    assert batch.returncode == 0, err
    assert "MALLOC_TRIM_THRESHOLD_" not in err  # the documented configuration unsets it
    rows = _session_rows(results)
    assert [rows[t]["status"] for t in ("ball", "rev")] == ["complete", "complete"]
    # the killed trial, run again by Dask, is the trial run alone
    alone = tmp_path / "alone"
    row = run_trial(str(session), killed, str(alone), resume=False)
    assert row["status"] == "complete" and row["frames"] == 24
    same_run(results / killed, alone)
    memory = json.loads((results / "session.json").read_text())["workers_peak_rss_mib"]
    assert len(memory) == 2 and all(mb > 50 for mb in memory.values())


# --- a client killed, then --resume --------------------------------------------------------------


def test_resume_after_the_client_was_killed_redoes_no_complete_trial(tmp_path):
    session = studio_session(tmp_path, {"a": "", "b": '[model]\nkind = "revolute3"\n'},
                             frames=24)  # fmt: skip
    results = session / "results"
    batch = subprocess.Popen([str(BIN / "twistcap"), "batch", str(session), "--workers", "1",
                              "--quiet"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                             start_new_session=True)  # fmt: skip
    try:
        t_end = time.monotonic() + 180
        while True:  # until trial a is complete and b has begun
            try:
                a = json.loads((results / "a" / "summary.json").read_text())["status"]
            except (OSError, ValueError, KeyError):
                a = None
            if a == "complete" and _frames_saved(results / "b") >= 2:
                break  # a done, b two frames in (kept in poses.npz, what a resume reads)
            assert time.monotonic() < t_end and batch.poll() is None, "the batch did not get on"
            time.sleep(0.05)
    finally:
        os.killpg(batch.pid, signal.SIGKILL)  # the client and its local cluster, as a Ctrl-\
        batch.wait()
    stamps = {p.name: p.stat().st_mtime_ns for p in (results / "a").iterdir() if p.is_file()}
    rows = {r["trial"]: r for r in run_batch(session, workers=1, resume=True, progress=False)}
    assert rows["a"]["kept"] and rows["a"]["status"] == "complete"
    assert not rows["b"]["kept"] and rows["b"]["status"] == "complete"
    assert {p.name: p.stat().st_mtime_ns for p in (results / "a").iterdir()
            if p.is_file()} == stamps  # fmt: skip
    resumed_from = json.loads((results / "b" / "summary.json").read_text())["resumed_from_frame"]
    assert 2 <= resumed_from < 24  # b went on from its frames
    assert (results / "a" / "report.html").is_file() and list((results / "a").glob("plots/*"))
    same_run(results / "b", _alone(session, "b", tmp_path / "alone"))


def _frames_saved(run: Path) -> int:
    """The frames ``run``'s poses.npz holds (0 while there is none)."""
    try:
        with np.load(run / "poses.npz") as z:
            return int(z["frame"].size)
    except (OSError, ValueError, KeyError, EOFError):
        return 0


def _alone(session: Path, trial: str, out: Path) -> Path:
    assert run_trial(str(session), trial, str(out), resume=False)["status"] == "complete"
    return out


# --- bad sessions ------------------------------------------------------------------------------


def test_bad_sessions_are_named(tmp_path, capsys):
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(ConfigError, match="not a session folder"):
        run_batch(empty, progress=False)
    (empty / "session.toml").write_text("")
    (empty / "calibration").mkdir()
    with pytest.raises(ConfigError, match="the session has no trials"):
        run_batch(empty, progress=False)
    session = studio_session(tmp_path, {"typo": "[tracking]\nmax_roundz = 3\n", "ok": ""})
    with pytest.raises(ConfigError, match=r"typo/trial\.toml:2: \[tracking\] max_roundz: "
                       r"unknown key; did you mean 'max_rounds'\?"):  # fmt: skip
        trial_config(session, "typo")
    with pytest.raises(ConfigError, match=r"--only: no trial \['nope'\]"):
        run_batch(session, only=["nope"], progress=False)
    t0 = time.monotonic()
    assert main(["batch", str(session), "--scheduler", "tcp://127.0.0.1:9", "--quiet"]) == 2
    assert time.monotonic() - t0 < 15
    assert "tcp://127.0.0.1:9: no Dask scheduler answered within" in capsys.readouterr().err
    shared = studio_session(tmp_path / "shared", {"x": "", "y": ""})
    text = (shared / "session.toml").read_text().replace("[input]\n", '[input]\ncache = "../c"\n')
    (shared / "session.toml").write_text(text)
    with pytest.raises(ConfigError, match=r"may not share a detection cache.*\['x', 'y'\]"):
        run_batch(shared, progress=False)


def test_a_peer_that_takes_the_connection_and_says_nothing(tmp_path):
    """A web server on the scheduler's port (e.g. the dashboard's by mistake): an error within
    seconds, not a hang."""
    import socket

    from twistcap.app.batch import CONNECT_TIMEOUT_S

    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        server.listen()
        port = server.getsockname()[1]
        session = studio_session(tmp_path, {"t": ""})
        t0 = time.monotonic()
        with pytest.raises(BatchError, match="no Dask scheduler answered"):
            run_batch(session, scheduler=f"tcp://127.0.0.1:{port}", progress=False)
        assert time.monotonic() - t0 < CONNECT_TIMEOUT_S + 5


def test_a_scheduler_without_workers(tmp_path, monkeypatch):
    import twistcap.app.batch as batch

    scheduler, address = start_scheduler(tmp_path)
    try:
        monkeypatch.setattr(batch, "WORKERS_TIMEOUT_S", 2)
        session = studio_session(tmp_path, {"t": ""})
        with pytest.raises(BatchError, match="no worker joined within 2 s"):
            run_batch(session, scheduler=address, progress=False)
    finally:
        stop([scheduler])


def test_a_bad_trial_fails_and_the_others_run(tmp_path):
    """Through the batch: the trial with an unknown key is a failed row naming its file and
    key; the other trial is tracked; a calibration named in session.toml needs no tidy
    calibration/ folder."""
    session = studio_session(tmp_path, {"typo": "[tracking]\nmax_roundz = 3\n", "ok": ""})
    (session / "calibration" / "notes.txt").write_text("calibration/ alone would be ambiguous")
    text = (session / "session.toml").read_text()
    (session / "session.toml").write_text(f'[calibration]\nfile = "calibration/cameras.json"\n'
                                          f"{text}")  # fmt: skip
    rows = {r["trial"]: r for r in run_batch(session, workers=1, progress=False)}
    assert rows["ok"]["status"] == "complete" and rows["ok"]["frames"] == 6
    assert rows["typo"]["status"] == "failed"
    assert "typo/trial.toml:2: [tracking] max_roundz: unknown key" in rows["typo"]["error"]
    assert _session_rows(session / "results")["typo"]["status"] == "failed"


def test_a_worker_that_cannot_see_the_session_folder(tmp_path):
    """A real worker in a mount namespace of its own, where a tmpfs hides the folder that holds
    the session (as a machine without the shared file system would): the batch refuses to
    start and names that worker."""
    from distributed import Client

    if os.geteuid() != 0 or shutil.which("unshare") is None:
        pytest.skip("needs root and unshare (util-linux) for a mount namespace")
    hidden = tmp_path / "shared"
    session = studio_session(hidden, {"t": ""})
    dask = str(BIN / "dask")
    scheduler, address = start_scheduler(tmp_path)
    procs = [scheduler]
    try:
        worker = [dask, "worker", address, "--nthreads", "1", "--no-dashboard", "--name"]
        procs.append(subprocess.Popen([*worker, "sees"], stdout=subprocess.DEVNULL,
                                      stderr=subprocess.DEVNULL))  # fmt: skip
        blind = f"mount -t tmpfs none {hidden} && exec {' '.join(worker)} blind"
        procs.append(subprocess.Popen(["unshare", "--mount", "sh", "-c", blind],
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))  # fmt: skip
        with Client(address, timeout=10) as client:
            client.wait_for_workers(2, timeout=60)
            names = {w["name"]: a for a, w in client.scheduler_info()["workers"].items()}
        with pytest.raises(BatchError, match="cannot see the session folder") as e:
            run_batch(session, scheduler=address, progress=False)
        assert names["blind"] in str(e.value) and names["sees"] not in str(e.value)
    finally:
        stop(procs)


def test_a_session_folder_a_worker_cannot_see_is_refused(tmp_path):
    class Client:  # what client.run gives when one machine lacks the shared file system
        def run(self, fn, *args):
            return {
                "tcp://10.0.0.1:1": (True, True, None),
                "tcp://10.0.0.2:1": (False, False, None),
            }

    with pytest.raises(BatchError, match=r"tcp://10\.0\.0\.2:1.*cannot see the session folder"):
        _check_reach(Client(), tmp_path, tmp_path / "results")


def test_trial_overrides_merge_key_by_key(tmp_path):
    """trial.toml's keys over session.toml's, tables merged: one camera's masks replaced, the
    other cameras and the other sections kept; [input] paths of session.toml in the trial."""
    session = studio_session(tmp_path, {"t": '[input.cameras.cam02]\nmasks = "own/*.png"\n'
                                             "[input]\nend = 3\n"})  # fmt: skip
    (session / "t" / "own").mkdir()
    (session / "t" / "own" / "f_0.png").write_bytes(b"")
    cfg = trial_config(session, "t")
    assert cfg.input.end == 3 and cfg.input.kind == "masks"
    assert cfg.input.cameras["cam02"].masks == str(session / "t" / "own" / "*.png")
    assert cfg.input.cameras["cam01"].masks == f"{STUDIO}/masks/cam01/*.png"
    assert cfg.calibration.file == str(session / "calibration" / "cameras.json")
    assert cfg.preparation.fit_lengths == "off" and cfg.run.overlay_video is False
