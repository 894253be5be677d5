"""Camera poses from a board seen by several cameras at once, as Anipose calibrates: each
camera's view of the board gives the board's pose in that camera (PnP, intrinsics known); the
cameras are chained through the board positions they share, starting from the first camera;
then one bundle adjustment refines every camera pose and every board pose together (scipy's
``least_squares``, sparse Jacobian, Huber loss).

The world frame: ``"board"`` puts it on the board at its first position, a board laid on the
floor printed side up: the origin at the board's origin (a checkerboard's first inner corner, a
ChArUco board's outer corner, as OpenCV places them), x along its columns, z up out of the
board (the board's own z points into it, as OpenCV's does); ``"camera"`` on the first camera
(OpenCV axes).
"""

from __future__ import annotations

from collections.abc import Mapping

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares
from scipy.sparse import lil_matrix

from twistcap.calibration.board import Board
from twistcap.camera import Camera, CameraRig

Array = NDArray[np.float64]
Observations = Mapping[tuple[str, int], tuple[Array, NDArray[np.int64]]]

HUBER_PX = 2.0
ROBUST_EVALUATIONS = 50  # of the robust refinement, after the least-squares solution
MIN_CORNERS = 6  # a camera's view of the board with fewer corners is not used
FLOOR_FROM_BOARD = np.diag([1.0, -1.0, -1.0, 1.0])  # a board on the floor, seen from above


def _T(rvec: Array, tvec: Array) -> Array:
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64))[0]
    T[:3, 3] = np.ravel(tvec)
    return T


def _vec(T: Array) -> Array:
    return np.r_[cv2.Rodrigues(T[:3, :3])[0].ravel(), T[:3, 3]]


def _board_in_camera(rig: CameraRig, board: Board, obs: Observations) -> dict:
    """(camera, position) -> the board's pose in that camera, ``T_cam_board`` (4, 4)."""
    corners = board.corners_board()
    out = {}
    for (cam, k), (pixels, ids) in obs.items():
        if len(ids) < MIN_CORNERS:
            continue
        c = rig[cam]
        ok, r, t = cv2.solvePnP(corners[ids], pixels, c.K, c.dist, flags=cv2.SOLVEPNP_SQPNP)
        if ok:
            out[(cam, k)] = _T(r, t)
    return out


def _chain(names: list[str], seen: dict, n_corners: dict
           ) -> tuple[dict[str, Array], dict[int, Array]]:  # fmt: skip
    """First poses: ``T_cam_world`` per camera and ``T_board_world`` per position, the first
    camera at the world's origin, by a walk over the positions the cameras share, through the
    views with most corners first (a pose from a few noisy corners may be the mirrored one)."""
    cams = {names[0]: np.eye(4)}
    boards: dict[int, Array] = {}
    order = sorted(seen.items(), key=lambda item: -n_corners[item[0]])
    grew = True
    while grew:
        grew = False
        for (cam, k), T_cb in order:
            if cam in cams and k not in boards:
                boards[k] = np.linalg.inv(cams[cam]) @ T_cb
                grew = True
            elif cam not in cams and k in boards:
                cams[cam] = T_cb @ np.linalg.inv(boards[k])
                grew = True
    lonely = [n for n in names if n not in cams]
    if lonely:
        raise ValueError(f"cameras {lonely} share no board position with {names[0]} (directly "
                         "or through other cameras): show the board to them together")  # fmt: skip
    return cams, boards


def _residuals(x: Array, rig: CameraRig, board: Board, keys: list, obs: Observations,
               names: list[str], positions: list[int]) -> Array:  # fmt: skip
    corners = board.corners_board()
    C = len(names)
    out = []
    for cam, k in keys:
        c, b = names.index(cam), positions.index(k)
        T = _T(x[6 * c : 6 * c + 3], x[6 * c + 3 : 6 * c + 6]) @ _T(
            x[6 * (C + b) : 6 * (C + b) + 3], x[6 * (C + b) + 3 : 6 * (C + b) + 6])  # fmt: skip
        pixels, ids = obs[(cam, k)]
        px, _ = cv2.projectPoints(corners[ids], cv2.Rodrigues(T[:3, :3])[0], T[:3, 3],
                                  rig[cam].K, rig[cam].dist)  # fmt: skip
        out.append((px.reshape(-1, 2) - pixels).ravel())
    return np.concatenate(out)


def board_extrinsics(rig: CameraRig, board: Board, obs: Observations,
                     world: str = "board") -> tuple[CameraRig, dict[str, float]]:  # fmt: skip
    """``rig``'s cameras posed from ``obs`` ((camera, board position) -> corner pixels and
    their ids), intrinsics kept; and each camera's reprojection RMS, pixels."""
    names = list(rig.names)
    seen = _board_in_camera(rig, board, obs)
    cams, boards = _chain(names, seen, {key: len(obs[key][1]) for key in seen})
    positions = sorted(boards)
    if world == "board" and positions[0] != min(k for _, k in obs):
        raise ValueError(f"the first board position ({min(k for _, k in obs)}), which sets the "
                         "world, could not be posed in any camera")  # fmt: skip
    keys = [key for key in seen if key[1] in boards]
    x0 = np.concatenate([*(_vec(cams[n]) for n in names), *(_vec(boards[k]) for k in positions)])
    # camera 0 stays at the origin (the gauge); every residual depends on one camera, one board
    C = len(names)
    rows = sum(2 * len(obs[key][1]) for key in keys)
    sparsity = lil_matrix((rows, len(x0)), dtype=int)
    r = 0
    for cam, k in keys:
        n = 2 * len(obs[(cam, k)][1])
        c, b = names.index(cam), positions.index(k)
        sparsity[r : r + n, 6 * c : 6 * c + 6] = 1
        sparsity[r : r + n, 6 * (C + b) : 6 * (C + b) + 6] = 1
        r += n
    free = np.r_[np.zeros(6, bool), np.ones(len(x0) - 6, bool)]

    def fun(z: Array) -> Array:
        x = x0.copy()
        x[free] = z
        return _residuals(x, rig, board, keys, obs, names, positions)

    # least squares first, then the robust loss from there: started far away, the Huber loss
    # creeps (hundreds of evaluations where plain least squares needs ten)
    fit = least_squares(fun, x0[free], jac_sparsity=sparsity[:, free], x_scale="jac")
    fit = least_squares(fun, fit.x, jac_sparsity=sparsity[:, free], loss="huber",
                        f_scale=HUBER_PX, x_scale="jac", max_nfev=ROBUST_EVALUATIONS)  # fmt: skip
    x = x0.copy()
    x[free] = fit.x
    T_cw = {n: _T(x[6 * c : 6 * c + 3], x[6 * c + 3 : 6 * c + 6]) for c, n in enumerate(names)}
    if world == "board":  # the world on the first board position, z up out of the board
        b0 = _T(x[6 * C : 6 * C + 3], x[6 * C + 3 : 6 * C + 6]) @ FLOOR_FROM_BOARD
        T_cw = {n: T @ b0 for n, T in T_cw.items()}
    elif world != "camera":
        raise ValueError(f"world must be 'board' or 'camera', got {world!r}")
    res = _residuals(x, rig, board, keys, obs, names, positions).reshape(-1, 2)
    rms, start = {}, 0
    for cam, k in keys:
        n = len(obs[(cam, k)][1])
        rms.setdefault(cam, []).append(np.sum(res[start : start + n] ** 2, axis=1))
        start += n
    posed = CameraRig(tuple(Camera(c.name, c.K, c.dist, T_cw[c.name][:3, :3], T_cw[c.name][:3, 3],
                                   c.width, c.height) for c in rig))  # fmt: skip
    return posed, {cam: float(np.sqrt(np.concatenate(v).mean())) for cam, v in rms.items()}
