"""Camera poses from the person alone: the 2D keypoints of one person moving through the volume,
seen by cameras whose intrinsics are known.

Every (frame, keypoint) seen confidently by two or more cameras is one scene point. The poses
are built incrementally, as structure from motion does: the camera pair with the most
essential-matrix inliers first (OpenCV's ``findEssentialMat`` and ``recoverPose`` on normalised
coordinates), its points triangulated; then, one at a time, the camera that sees most of the
points so far, posed by PnP with RANSAC, and the new points triangulated. One bundle adjustment
then refines every pose (the first posed camera held) and every point on the reprojection errors
in pixels: Levenberg-Marquardt with Huber weights, the points eliminated in each step by a Schur
complement (written here: scipy's generic ``least_squares`` converged slowly on it).

The result is known up to a similarity: the scale comes from the subject's height (the nose's
height when standing, the 90th percentile over the frames, against the default human's ratio of
nose height to stature), the floor from the feet (a plane through the lowest ankle, heel and
toe points, z up from it towards the head), the origin under the subject's mean position and +y
horizontal towards the first camera posed (the first of :attr:`PersonCalibration.order`).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from twistcap.camera import Camera, CameraRig

Array = NDArray[np.float64]

MIN_CONFIDENCE = 0.5  # a detection below it is not an observation
MIN_SHARED = 30  # observations two cameras must share for their essential matrix
MIN_PNP = 12  # points a camera must see to be posed by PnP
RANSAC_PX = 4.0
HUBER_PX = 3.0
BA_ITERATIONS = 50
BA_RTOL = 1e-8  # the bundle stops when a step lowers its cost by less than this share
# the feet's contacts define the floor when they spread over this share of the body's length in
# two directions, and this many times more than across the plane
FLOOR_SPREAD = 0.05
FLOOR_FLATNESS = 3.0
NOSE_TO_STATURE = 0.906  # the default human's nose height over its stature, standing
# MediaPipe Pose's names and OpenPose BODY_25's
SOLE_KEYPOINTS = ("left_heel", "right_heel", "left_foot_index", "right_foot_index",
                  "LHeel", "RHeel", "LBigToe", "RBigToe", "LSmallToe", "RSmallToe")  # fmt: skip
FOOT_KEYPOINTS = (*SOLE_KEYPOINTS, "left_ankle", "right_ankle", "LAnkle", "RAnkle")
HEAD_KEYPOINTS = ("nose", "left_eye", "right_eye", "left_ear", "right_ear", "Nose", "LEye",
                  "REye", "LEar", "REar")  # fmt: skip
NOSE = ("nose", "Nose")
MIN_POINTS = 100  # scene points the bundle needs: a person who moves through the volume


class PersonCalibrationError(ValueError):
    """The keypoints cannot pose the cameras; the message says which and why."""


@dataclass(frozen=True)
class PersonCalibration:
    """The posed ``rig``, the scene points ``(P, 3)`` in its world, per camera the median
    reprojection error (px) and the observations used, and the order the cameras were posed."""

    rig: CameraRig
    points_world: Array
    reprojection_px: dict[str, float]
    observations: dict[str, int]
    order: tuple[str, ...]


def _observations(keypoints: Array) -> Array:
    """``(C, T, 2)`` pixels per camera and track (frame x keypoint), NaN where not confident."""
    F, C, K, _ = keypoints.shape
    px = np.transpose(keypoints[..., :2], (1, 0, 2, 3)).reshape(C, F * K, 2).copy()
    conf = np.transpose(keypoints[..., 2], (1, 0, 2)).reshape(C, F * K)
    px[~(conf >= MIN_CONFIDENCE) | ~np.all(np.isfinite(px), axis=2)] = np.nan
    return px


def _normalised(cam: Camera, px: Array) -> Array:
    out = np.full_like(px, np.nan)
    ok = np.isfinite(px[:, 0])
    if ok.any():
        out[ok] = cv2.undistortPoints(px[ok].reshape(-1, 1, 2), cam.K, cam.dist).reshape(-1, 2)
    return out


def _pair(cams: list[Camera], xn: Array, a: int, b: int) -> tuple[int, Array, Array, Array]:
    """Inliers, ``R``, ``t`` (``x_b = R x_a + t``, unit ``t``) and the inlier tracks of a pair."""
    shared = np.flatnonzero(np.isfinite(xn[a, :, 0]) & np.isfinite(xn[b, :, 0]))
    if shared.size < MIN_SHARED:
        return 0, np.eye(3), np.zeros(3), shared[:0]
    f = 0.5 * (cams[a].K[0, 0] + cams[b].K[0, 0])
    E, mask = cv2.findEssentialMat(xn[a, shared], xn[b, shared], np.eye(3), cv2.RANSAC, 0.999,
                                   RANSAC_PX / f)  # fmt: skip
    if E is None or E.shape != (3, 3):
        return 0, np.eye(3), np.zeros(3), shared[:0]
    n, R, t, mask = cv2.recoverPose(E, xn[a, shared], xn[b, shared], np.eye(3), mask=mask)
    return int(n), R, t.ravel(), shared[mask.ravel() > 0]


def _triangulate(poses: dict[int, tuple[Array, Array]], xn: Array, tracks: Array) -> Array:
    """``(len(tracks), 3)`` linear triangulation from every posed camera that sees a track."""
    out = np.full((tracks.size, 3), np.nan)
    for i, tr in enumerate(tracks):
        rows = []
        for c, (R, t) in poses.items():
            x = xn[c, tr]
            if np.isfinite(x[0]):
                P = np.hstack([R, t[:, None]])
                rows += [x[0] * P[2] - P[0], x[1] * P[2] - P[1]]
        if len(rows) >= 4:
            X = np.linalg.svd(np.array(rows))[2][-1]
            if abs(X[3]) > 1e-12:
                out[i] = X[:3] / X[3]
    return out


def _in_front(poses: dict[int, tuple[Array, Array]], xn: Array, tracks: Array, X: Array) -> Array:
    """Which points lie in front of every posed camera that sees them."""
    ok = np.all(np.isfinite(X), axis=1)
    for c, (R, t) in poses.items():
        seen = np.isfinite(xn[c, tracks, 0])
        depth = (X @ R.T + t)[:, 2]
        ok &= ~seen | (depth > 0)
    return ok


def _incremental(cams: list[Camera], px: Array, xn: Array) -> tuple[dict, Array, list[int]]:
    """First poses (normalised-coordinate frame of the first pair) and points for every track."""
    C = len(cams)
    best = max(((_pair(cams, xn, a, b), a, b) for a in range(C) for b in range(a + 1, C)),
               key=lambda p: p[0][0])  # fmt: skip
    (n, R, t, inliers), a, b = best
    if n < MIN_SHARED:
        raise PersonCalibrationError(
            f"no two cameras share {MIN_SHARED} confident keypoints of the person (best "
            f"{cams[a].name}-{cams[b].name}: {n}); the person must be seen by several cameras "
            "at once"
        )
    poses = {a: (np.eye(3), np.zeros(3)), b: (R, t)}
    X = np.full((px.shape[1], 3), np.nan)
    X[inliers] = _triangulate(poses, xn, inliers)
    order = [a, b]
    while len(poses) < C:
        known = np.all(np.isfinite(X), axis=1)
        counts = {c: int(np.sum(known & np.isfinite(px[c, :, 0]))) for c in range(C)
                  if c not in poses}  # fmt: skip
        c = max(counts, key=counts.get)  # type: ignore[arg-type]
        if counts[c] < MIN_PNP:
            lonely = [cams[k].name for k in counts]
            raise PersonCalibrationError(
                f"cameras {lonely} share no view of the person with the cameras posed so far "
                f"({[cams[k].name for k in poses]}): each needs {MIN_PNP} keypoints seen by them"
            )
        tr = np.flatnonzero(known & np.isfinite(px[c, :, 0]))
        ok, rvec, tvec, _ = cv2.solvePnPRansac(X[tr], xn[c, tr], np.eye(3), None,
                                                 reprojectionError=RANSAC_PX / cams[c].K[0, 0],
                                                 flags=cv2.SOLVEPNP_SQPNP)  # fmt: skip
        if not ok:
            raise PersonCalibrationError(f"camera {cams[c].name!r}: no pose fits the person")
        poses[c] = (cv2.Rodrigues(rvec)[0], tvec.ravel())
        order.append(c)
        seen2 = np.sum([np.isfinite(xn[k, :, 0]) for k in poses], axis=0) >= 2
        new = np.flatnonzero(seen2 & ~known)
        X[new] = _triangulate(poses, xn, new)
    tracks = np.arange(px.shape[1])
    X[~_in_front(poses, xn, tracks, X)] = np.nan
    return poses, X, order


def _project(cam: Camera, rvec: Array, tvec: Array, X: Array) -> Array:
    return cv2.projectPoints(X, rvec, tvec, cam.K, cam.dist)[0].reshape(-1, 2)


def _observed(px: Array, X: Array, C: int) -> tuple[Array, list[Array]]:
    """The tracks with a point, and per camera the indices (into them) it observes."""
    tracks = np.flatnonzero(np.all(np.isfinite(X), axis=1))
    return tracks, [np.flatnonzero(np.isfinite(px[c, tracks, 0])) for c in range(C)]


def _linearise(cams: list[Camera], px: Array, poses: dict, X: Array, tracks: Array,
               seen: list[Array]) -> tuple[list, float]:  # fmt: skip
    """Per camera: the observed points' indices, residuals ``(n, 2)``, Huber weights ``(n,)``,
    Jacobians with respect to its pose ``(n, 2, 6)`` and to the points ``(n, 2, 3)``; and the
    Huber cost."""
    out, cost = [], 0.0
    for c, cam in enumerate(cams):
        R, t = poses[c]
        idx = seen[c]
        rvec = cv2.Rodrigues(R)[0]
        p, J = cv2.projectPoints(X[tracks[idx]], rvec, t, cam.K, cam.dist)
        r = p.reshape(-1, 2) - px[c, tracks[idx]]
        J = J.reshape(-1, 2, J.shape[1])
        J_pose, J_point = J[:, :, :6], J[:, :, 3:6] @ R  # d/dX = d/dt R, as X_c = R X + t
        e = np.linalg.norm(r, axis=1)
        w = np.where(e <= HUBER_PX, 1.0, HUBER_PX / np.maximum(e, 1e-12))
        cost += float(np.sum(np.where(e <= HUBER_PX, 0.5 * e**2, HUBER_PX * (e - 0.5 * HUBER_PX))))
        out.append((idx, r, w, J_pose, J_point))
    return out, cost


def _cost(cams: list[Camera], px: Array, poses: dict, X: Array, tracks: Array,
          seen: list[Array]) -> float:  # fmt: skip
    total = 0.0
    for c, cam in enumerate(cams):
        R, t = poses[c]
        p, _ = cv2.projectPoints(X[tracks[seen[c]]], cv2.Rodrigues(R)[0], t, cam.K, cam.dist)
        e = np.linalg.norm(p.reshape(-1, 2) - px[c, tracks[seen[c]]], axis=1)
        total += float(np.sum(np.where(e <= HUBER_PX, 0.5 * e**2, HUBER_PX * (e - 0.5 * HUBER_PX))))
    return total


def _step(lin: list, n_points: int, free: list[int], lam: float) -> tuple[Array, Array]:
    """The damped Gauss-Newton step of the free poses ``(len(free), 6)`` and the points
    ``(n_points, 3)``, the points eliminated first (Schur complement)."""
    F = len(free)
    U = np.zeros((F, 6, 6))
    g_pose = np.zeros((F, 6))
    V = np.zeros((n_points, 3, 3))
    g_point = np.zeros((n_points, 3))
    W = np.zeros((n_points, F, 6, 3))
    for c, (idx, r, w, Jc, Jp) in enumerate(lin):
        np.add.at(V, idx, np.einsum("n,nki,nkj->nij", w, Jp, Jp))
        np.add.at(g_point, idx, np.einsum("n,nki,nk->ni", w, Jp, r))
        if c in free:
            f = free.index(c)
            U[f] = np.einsum("n,nki,nkj->ij", w, Jc, Jc)
            g_pose[f] = np.einsum("n,nki,nk->i", w, Jc, r)
            W[idx, f] = np.einsum("n,nki,nkj->nij", w, Jc, Jp)
    U += lam * np.einsum("fii->fi", U)[:, :, None] * np.eye(6) + 1e-12 * np.eye(6)
    V += lam * np.einsum("pii->pi", V)[:, :, None] * np.eye(3) + 1e-12 * np.eye(3)
    Vinv = np.linalg.inv(V)
    S = np.zeros((F, 6, F, 6))
    for f in range(F):
        S[f, :, f, :] = U[f]
    S -= np.einsum("pfij,pjk,pglk->figl", W, Vinv, W)
    rhs = g_pose - np.einsum("pfij,pjk,pk->fi", W, Vinv, g_point)
    d_pose = np.linalg.lstsq(S.reshape(6 * F, 6 * F), -rhs.ravel(), rcond=None)[0].reshape(F, 6)
    d_point = -np.einsum("pij,pj->pi", Vinv, g_point + np.einsum("pfij,fi->pj", W, d_pose))
    return d_pose, d_point


def _moved(poses: dict, free: list[int], d_pose: Array) -> dict:
    out = dict(poses)
    for f, c in enumerate(free):
        R, t = poses[c]
        rvec = cv2.Rodrigues(R)[0].ravel() + d_pose[f, :3]
        out[c] = (cv2.Rodrigues(rvec)[0], t + d_pose[f, 3:])
    return out


def _adjust(cams: list[Camera], px: Array, poses: dict, X: Array, fixed: int) -> tuple[dict, Array]:
    """Levenberg-Marquardt on every pose but ``fixed``'s and every point, the points eliminated
    in each step (a Schur complement of 6 x 6 camera blocks): the bundle's sparse structure, which
    scipy's generic solver converges slowly on. The scale, which the gauge leaves free, is held
    by rescaling after each step so that the farthest camera stays at its distance."""
    tracks, seen = _observed(px, X, len(cams))
    free = [c for c in range(len(cams)) if c != fixed]
    far = max(free, key=lambda c: np.linalg.norm(-poses[c][0].T @ poses[c][1]
                                                 + poses[fixed][0].T @ poses[fixed][1]))  # fmt: skip

    def spacing(p: dict) -> float:
        return float(np.linalg.norm(-p[far][0].T @ p[far][1] + p[fixed][0].T @ p[fixed][1]))

    target = spacing(poses)
    P = X[tracks].copy()
    full = X.copy()
    lam = 1e-3
    for _ in range(BA_ITERATIONS):
        full[tracks] = P
        lin, cost = _linearise(cams, px, poses, full, tracks, seen)
        d_pose, d_point = _step(lin, tracks.size, free, lam)
        trial = _moved(poses, free, d_pose)
        P_new = P + d_point
        k = target / spacing(trial)  # back to the gauge's scale
        trial = {c: (R, k * t) for c, (R, t) in trial.items()}
        P_new *= k
        full[tracks] = P_new
        new_cost = _cost(cams, px, trial, full, tracks, seen)
        if new_cost < cost:
            poses, P, lam = trial, P_new, max(lam / 3, 1e-9)
            if cost - new_cost < BA_RTOL * cost:
                break
        else:
            lam *= 4
    out = np.full_like(X, np.nan)
    out[tracks] = P
    return poses, out


def _floor(X: Array, frame: Array, sole: Array, up: Array, body: float) -> tuple[Array, Array]:
    """The floor's unit normal and its contact points: per frame the lowest sole point (the
    foot on the ground), a plane fitted to them (least squares, the normal re-estimated three
    times); the body's mean axis ``up`` where the contacts do not spread over the floor in two
    directions (a subject who stays on one spot)."""
    normal = up
    for _ in range(3):
        h = X @ normal
        lows = []
        for f in np.unique(frame[sole]):
            idx = np.flatnonzero(sole & (frame == f))
            lows.append(idx[np.argmin(h[idx])])
        contacts = X[np.array(lows)]
        if contacts.shape[0] < 10:
            return up, contacts
        lam, V = np.linalg.eigh(np.cov((contacts - contacts.mean(axis=0)).T))
        thin, wide = np.sqrt(np.maximum(lam[:2], 0.0))
        if wide < FLOOR_SPREAD * body or wide < FLOOR_FLATNESS * thin:
            return up, contacts
        normal = V[:, 0] if V[:, 0] @ up > 0 else -V[:, 0]
    return normal, contacts


def _world(poses: dict, X: Array, names: tuple[str, ...], height_m: float,
           first: int) -> tuple[Array, Array, float]:  # fmt: skip
    """The similarity to the world: rotation ``M`` (rows x, y, z), origin ``o`` and scale ``s``
    with ``X_world = s M (X - o)`` (see the module docstring)."""
    K = len(names)
    kp, frame = np.arange(X.shape[0]) % K, np.arange(X.shape[0]) // K
    ok = np.all(np.isfinite(X), axis=1)

    def mask(which: tuple[str, ...]) -> Array:
        return ok & np.isin(kp, [names.index(n) for n in which if n in names])

    feet, head, nose = mask(FOOT_KEYPOINTS), mask(HEAD_KEYPOINTS), mask(NOSE)
    sole = mask(SOLE_KEYPOINTS)  # the floor: heels and toes, ankles where they are missing
    sole = sole if sole.sum() >= 10 else feet
    if feet.sum() < 10 or head.sum() < 10 or nose.sum() < 10:
        raise PersonCalibrationError(
            "the floor and the scale need the person's feet (ankles, heels or toes) and nose "
            f"in many frames; found {feet.sum()} foot and {nose.sum()} nose points"
        )
    up = X[head].mean(axis=0) - X[feet].mean(axis=0)
    body = float(np.linalg.norm(up))  # about the subject's height, in the bundle's units
    normal, contacts = _floor(X, frame, sole, up / body, body)
    h_floor = float(np.median(contacts @ normal))
    o = contacts.mean(axis=0)
    o = o - (o @ normal - h_floor) * normal
    s = NOSE_TO_STATURE * height_m / float(np.percentile(X[nose] @ normal - h_floor, 90))
    R0, t0 = poses[first]
    centre = -R0.T @ t0
    y = (centre - o) - ((centre - o) @ normal) * normal
    y /= np.linalg.norm(y)
    M = np.array([np.cross(y, normal), y, normal])
    return M, o, s


def leave_out_crowded(keypoints: Array, people: NDArray[np.int64], cameras: tuple[str, ...]
                      ) -> tuple[Array, dict[str, list[int]]]:  # fmt: skip
    """``keypoints`` ``(F, C, K, 3)`` with every view whose detector listed two or more people
    (``people`` ``(F, C)``) left out: its keypoints may be the other person's, which no robust
    loss can tell from the subject's. The frames left out per camera; a camera that sees two
    people in every frame is an error that names it."""
    crowded = np.asarray(people) > 1
    out = np.array(keypoints, dtype=np.float64)
    out[crowded] = np.where(np.arange(3) == 2, 0.0, np.nan)
    left_out = {cam: np.flatnonzero(crowded[:, c]).tolist() for c, cam in enumerate(cameras)
                if crowded[:, c].any()}  # fmt: skip
    full = [cam for cam, frames in left_out.items() if len(frames) == len(out)]
    if full:
        raise PersonCalibrationError(f"cameras {full} see two or more people in every frame: "
                                     "calibrating from the person needs one person in view")  # fmt: skip
    return out, left_out


def person_extrinsics(rig: CameraRig, keypoints: Array, names: tuple[str, ...],
                      height_m: float) -> PersonCalibration:  # fmt: skip
    """``rig``'s cameras posed from ``keypoints`` ``(F, C, K, 3)`` (pixels and confidence of the
    keypoints ``names``, e.g. MediaPipe Pose's, of one person; the intrinsics are ``rig``'s and
    kept, its poses are not read), the world fixed by the floor under the person and the scale
    by ``height_m``."""
    kp = np.asarray(keypoints, dtype=np.float64)
    cams = list(rig)
    if kp.ndim != 4 or kp.shape[1] != len(cams) or kp.shape[2] != len(names) or kp.shape[3] != 3:
        raise PersonCalibrationError(
            f"keypoints must be (frames, {len(cams)} cameras, {len(names)} keypoints, 3), got "
            f"{kp.shape}"
        )
    if not height_m > 0:
        raise PersonCalibrationError(f"the subject's height must be positive, got {height_m}")
    if len(cams) < 2:
        raise PersonCalibrationError(f"{len(cams)} camera: posing from the person needs two or "
                                     "more that see it at once")  # fmt: skip
    px = _observations(kp)
    xn = np.stack([_normalised(cam, px[c]) for c, cam in enumerate(cams)])
    poses, X, order = _incremental(cams, px, xn)
    n_points = int(np.all(np.isfinite(X), axis=1).sum())
    if n_points < MIN_POINTS:
        raise PersonCalibrationError(
            f"the keypoints of {kp.shape[0]} frames give {n_points} scene points in front of "
            f"the cameras, fewer than {MIN_POINTS}: record the person walking through the "
            "volume, over more frames"
        )
    poses, X = _adjust(cams, px, poses, X, order[0])
    M, o, s = _world(poses, X, names, height_m, order[0])
    posed, reproj, counts = [], {}, {}
    X_world = s * (X - o) @ M.T
    for c, cam in enumerate(cams):
        R, t = poses[c]
        R_w, t_w = R @ M.T, s * (R @ o + t)
        new = Camera(cam.name, cam.K, cam.dist, R_w, t_w, cam.width, cam.height)
        seen = np.flatnonzero(np.isfinite(px[c, :, 0]) & np.all(np.isfinite(X_world), axis=1))
        p, _ = new.project(X_world[seen])
        reproj[cam.name] = float(np.median(np.linalg.norm(p - px[c, seen], axis=1)))
        counts[cam.name] = int(seen.size)
        posed.append(new)
    return PersonCalibration(CameraRig(tuple(posed)), X_world, reproj, counts,
                             tuple(cams[c].name for c in order))  # fmt: skip
