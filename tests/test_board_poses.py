"""Camera poses from a board seen by several cameras at once: the synthetic studio's eight
cameras, the board at 12 positions (the first flat on the floor at the world's origin), its
corners projected with noise into every camera that faces it, or the board drawn into their
images and found there, against the true poses."""

from __future__ import annotations

import re

import cv2
import numpy as np
import pytest

from tests.helpers import pose_errors, unposed
from twistcap.app.calibrate import board_calibration
from twistcap.calibration import load_calibration, save_calibration
from twistcap.calibration.board import parse_board
from twistcap.calibration.board_poses import board_extrinsics
from twistcap.calibration.board_views import read_board_views
from twistcap.camera import Camera, CameraRig, studio_ring
from twistcap.cli import main
from twistcap.synth.boards import board_positions, write_board_views

RIG = studio_ring(8)
BOARD = parse_board("checkerboard:6x8:100mm")


def _observations(noise_px: float, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    corners = BOARD.corners_board()
    obs = {}
    for k, T in enumerate(board_positions(12, rng)):
        world = corners @ T[:3, :3].T + T[:3, 3]
        front, centre = -T[:3, 2], world.mean(axis=0)  # the board's z points into it
        for cam in RIG:
            to_cam = cam.centre_world - centre
            if front @ to_cam / np.linalg.norm(to_cam) < 0.2:  # its back, or edge on
                continue
            uv, depth = cam.project(world)
            if not np.all(cam.in_image(uv, depth)):
                continue
            obs[(cam.name, k)] = (uv + rng.normal(0, noise_px, uv.shape), np.arange(len(uv)))
    return obs


def test_exact_corners_give_the_true_poses_in_the_board_s_world():
    got, rms = board_extrinsics(unposed(RIG), BOARD, _observations(0.0, seed=0))
    for g, t in zip(got, RIG, strict=True):
        np.testing.assert_allclose(g.R_cam_world, t.R_cam_world, atol=1e-6)
        np.testing.assert_allclose(g.t_cam_world, t.t_cam_world, atol=1e-5)
    assert max(rms.values()) < 1e-3


def test_cameras_that_share_no_board_position_are_named():
    obs = {key: v for key, v in _observations(0.0, seed=0).items() if key[0] != "cam05"}
    first = next(k for c, k in obs if c == "cam04")
    obs[("cam05", 99)] = obs[("cam04", first)]  # a position no other camera saw
    with pytest.raises(ValueError, match=r"cameras \['cam05'\] share no board position"):
        board_extrinsics(unposed(RIG), BOARD, obs)


CHECKERBOARD = "checkerboard:5x8:100mm"  # an odd number of inner corners on one side
CHARUCO = "charuco:6x9:100mm:75mm"


@pytest.fixture(scope="module")
def drawn(tmp_path_factory):
    """Each board drawn into the eight cameras' images at 12 positions (the first on the floor):
    ``DIR/<camera>/view_NN.png``."""
    folders = {}
    for spec in (CHECKERBOARD, CHARUCO):
        folders[spec] = tmp_path_factory.mktemp("views")
        write_board_views(folders[spec], RIG, parse_board(spec),
                          board_positions(12, np.random.default_rng(0)))  # fmt: skip
    return folders


@pytest.mark.parametrize("spec", [CHECKERBOARD, CHARUCO])
def test_a_board_drawn_into_the_images_gives_the_true_poses(drawn, spec, tmp_path, capsys):
    """The command on the drawn views: measured rotation 0.034 and 0.042 deg, centres 2.1 and
    3.0 mm (checkerboard, ChArUco); the views without the board named on stderr."""
    save_calibration(tmp_path / "intrinsics.toml", unposed(RIG), "toml")
    assert main(["calibration", "extrinsics", "--board", spec, "--views", str(drawn[spec]),
                 "--intrinsics", str(tmp_path / "intrinsics.toml"),
                 "--out", str(tmp_path / "posed.toml")]) == 0  # fmt: skip
    out = capsys.readouterr()
    assert re.search(r"left out cam0\d/view_\d\d\.png: no board found", out.err)
    assert re.search(r"cam03: centre .* px over \d+ board views", out.out)
    rot, centre = pose_errors(load_calibration(tmp_path / "posed.toml"), RIG)
    assert rot < 0.1 and centre < 6.0, (rot, centre)


def test_the_error_grows_with_noise_on_the_corners_found(drawn):
    """The corners found in the drawn checkerboard views, plus Gaussian noise (mean over 3
    draws): measured rotation 0.07, 0.14, 0.29 deg and centre 5.8, 11.4, 24.1 mm at 0.5, 1 and
    2 px, in proportion."""
    board = parse_board(CHECKERBOARD)
    views = read_board_views(drawn[CHECKERBOARD], RIG.names, board)
    table = {}
    for noise in (0.5, 1.0, 2.0):
        errors = []
        for seed in range(3):
            rng = np.random.default_rng(seed)
            obs = {k: (px + rng.normal(0, noise, px.shape), ids)
                   for k, (px, ids) in views.observations.items()}  # fmt: skip
            errors.append(pose_errors(board_extrinsics(unposed(RIG), board, obs)[0], RIG))
        table[noise] = np.mean(errors, axis=0)
    assert table[0.5][0] < table[1.0][0] < table[2.0][0]
    assert table[0.5][1] < table[1.0][1] < table[2.0][1]
    assert table[1.0][0] < 0.5 and table[1.0][1] < 30.0


def test_bad_board_views_are_named(drawn, tmp_path):
    folder = drawn[CHECKERBOARD]
    with pytest.raises(ValueError, match="looks the same turned half a turn"):
        read_board_views(folder, RIG.names, parse_board("checkerboard:6x8:100mm"))
    with pytest.raises(ValueError, match=r"camera 'cam00': the board checkerboard:4x7:100mm is "
                       r"found in none of its 12 views; does the spec match"):  # fmt: skip
        read_board_views(folder, RIG.names, parse_board("checkerboard:4x7:100mm"))
    board = parse_board(CHECKERBOARD)
    with pytest.raises(ValueError, match=r"no images in cam08/ and no video cam08\.mp4"):
        read_board_views(folder, [*RIG.names, "cam08"], board)
    few, two = tmp_path / "few", ["cam00", "cam01"]  # both see positions 0, 2 and 8
    blank = np.full((RIG[0].height, RIG[0].width), 128, np.uint8)
    for cam in two:
        (few / cam).mkdir(parents=True)
        for k in range(12):
            src = folder / cam / f"view_{k:02d}.png"
            cv2.imwrite(str(few / cam / src.name), cv2.imread(str(src)) if k < 3 else blank)
    with pytest.raises(ValueError, match=r"2 board position\(s\) \['view_00', 'view_02'\] are "
                       r"seen by two cameras or more at once; at least 3"):  # fmt: skip
        read_board_views(few, two, board)
    for cam in two:
        cv2.imwrite(str(few / cam / "view_00.png"), blank)
        cv2.imwrite(str(few / cam / "view_00a.png"), cv2.imread(str(folder / cam / "view_08.png")))
    with pytest.raises(
        ValueError, match=r"the first position, 'view_00', .* is found by no camera"
    ):
        read_board_views(few, two, board)
    small = CameraRig(tuple(c.scaled(0.5) for c in unposed(RIG)))
    with pytest.raises(ValueError, match=r"camera 'cam00': its board views are 1000x1000, its "
                       r"intrinsics are for 500x500"):  # fmt: skip
        board_calibration(small, CHECKERBOARD, folder)


def _turned(rig, name: str, degrees: float):
    """``rig`` with camera ``name`` turned by ``degrees`` about its optical axis."""
    R = cv2.Rodrigues(np.array([0.0, 0.0, np.radians(degrees)]))[0]
    return CameraRig(tuple(c if c.name != name else
                           Camera(c.name, c.K, c.dist, R @ c.R_cam_world, R @ c.t_cam_world,
                                  c.width, c.height) for c in rig))  # fmt: skip


def test_the_check_reprojects_the_board_corners(drawn, tmp_path, capsys):
    """``calibration check --board --views``: the true rig reprojects the corners found within
    the detection's error (measured 0.04-0.07 px); with one camera turned by half a degree about
    its axis, that camera stands out (measured 1.27 px, the others 0.12-0.55 px)."""
    per_camera = {}
    for label, rig in (("true", RIG), ("turned", _turned(RIG, "cam03", 0.5))):
        save_calibration(tmp_path / f"{label}.toml", rig, "toml")
        assert main(["calibration", "check", str(tmp_path / f"{label}.toml"), "--board",
                     CHECKERBOARD, "--views", str(drawn[CHECKERBOARD])]) == 0  # fmt: skip
        line = re.search(r"reprojection of board corners .*", capsys.readouterr().out).group(0)
        per_camera[label] = {c: float(v) for c, v in re.findall(r"(cam\d\d) ([\d.]+) px", line)}
    assert max(per_camera["true"].values()) < 0.3, per_camera
    turned = per_camera["turned"]
    assert max(turned, key=turned.get) == "cam03" and turned["cam03"] > 1.0, turned


def test_synchronised_videos_are_views_at_the_same_instants(drawn, tmp_path):
    """Two cameras' views as videos, cam00 at 1 frame/s and cam01 at 3 (each view held for 3
    frames): a frame every second is a position named by its time, alike in both, and the
    corners are those found in the images (within the codec's blur)."""
    folder, two = drawn[CHECKERBOARD], ["cam00", "cam01"]
    for cam, fps in zip(two, (1, 3), strict=True):
        vw = cv2.VideoWriter(str(tmp_path / f"{cam}.avi"), cv2.VideoWriter_fourcc(*"MJPG"), fps,
                             (RIG[0].width, RIG[0].height))  # fmt: skip
        for k in range(12):
            for _ in range(fps):
                vw.write(cv2.imread(str(folder / cam / f"view_{k:02d}.png")))
        vw.release()
    board = parse_board(CHECKERBOARD)
    videos = read_board_views(tmp_path, two, board, every_s=1.0)
    images = read_board_views(folder, two, board)
    assert videos.positions == tuple(f"{k}s" for k in range(12))
    assert set(videos.observations) == set(images.observations)
    for key, (px, _) in images.observations.items():
        assert np.abs(videos.observations[key][0] - px).max() < 0.5
    with pytest.raises(ValueError, match=r"cam00\.avi: a frame every 0\.5 s is more often than "
                       "the video's 1 frames per second"):  # fmt: skip
        read_board_views(tmp_path, two, board, every_s=0.5)


def test_checkerboard_corners_are_numbered_from_the_dark_square(drawn):
    """Every drawn checkerboard view where the board is found: its corners, given in either
    order (OpenCV may find them from either end), come back numbered from the dark first
    square, where the projection of the board's first corner is."""
    from twistcap.calibration.board import _dark_square_first, detect

    board = parse_board(CHECKERBOARD)
    positions = board_positions(12, np.random.default_rng(0))
    checked = 0
    for cam in RIG:
        for k, T in enumerate(positions):
            gray = cv2.imread(str(drawn[CHECKERBOARD] / cam.name / f"view_{k:02d}.png"), 0)
            found = detect(board, gray)
            if found is None:
                continue
            truth = cam.project(board.corners_board() @ T[:3, :3].T + T[:3, 3])[0]
            for given in (found[0], found[0][::-1]):
                got = _dark_square_first(board, gray, given)
                assert np.abs(got - truth).max() < 1.0, (cam.name, k)
            checked += 1
    assert checked >= 30


def test_a_first_position_that_cannot_be_posed_is_refused():
    """The board on the floor seen with too few corners to be posed: the world cannot be put on
    it, and the calibration says so rather than using another position."""
    obs = _observations(0.0, seed=0)
    obs = {key: (px[:5], ids[:5]) if key[1] == 0 else (px, ids) for key, (px, ids) in obs.items()}
    with pytest.raises(ValueError, match=r"the first board position \(0\), which sets the world"):
        board_extrinsics(unposed(RIG), BOARD, obs)
