"""EasyMocap calibrations: ``intri.yml`` and ``extri.yml`` (OpenCV FileStorage YAML) side by
side. ``intri.yml`` lists the camera ``names`` and holds ``K_<name>`` (3x3) and ``dist_<name>``
(1x5); ``extri.yml`` holds ``Rot_<name>`` (3x3) or ``R_<name>`` (Rodrigues) and ``T_<name>``
(3x1), world to camera, metres. The files carry no image size: it comes from ``H_<name>`` /
``W_<name>`` when present, else from ``image_sizes`` (name -> (width, height)), else it is an
error naming the camera.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import cv2
import numpy as np

from twistcap import lie
from twistcap.camera import Camera, CameraRig


def _open(path: Path) -> cv2.FileStorage:
    if not path.exists():
        raise ValueError(f"{path}: calibration file not found")
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError):
        raise ValueError(f"{path}: not an OpenCV YAML file") from None
    if not fs.isOpened():
        raise ValueError(f"{path}: not an OpenCV YAML file")
    return fs


def _mat(fs: cv2.FileStorage, key: str, where: str) -> np.ndarray | None:
    node = fs.getNode(key)
    if node.empty():
        return None
    if node.isInt() or node.isReal():
        return np.array([[node.real()]])
    m = node.mat() if node.isMap() else None
    if m is None:
        raise ValueError(f"{where}: {key} is not a matrix")
    return np.asarray(m, dtype=np.float64)


def load_easymocap(
    folder_or_intri: str | Path, image_sizes: Mapping[str, tuple[int, int]] | None = None
) -> CameraRig:
    """The rig of an EasyMocap ``intri.yml`` / ``extri.yml`` pair (give either the folder or
    the path of ``intri.yml``)."""
    p = Path(folder_or_intri)
    if p.exists() and not p.is_dir() and p.name != "intri.yml":
        raise ValueError(
            f"{p}: an EasyMocap calibration is a folder with intri.yml and extri.yml (or the path "
            "of its intri.yml); give that, or the file's own format"
        )
    intri = p / "intri.yml" if p.is_dir() else p
    extri = intri.with_name("extri.yml")
    fi, fe = _open(intri), _open(extri)
    names_node = fi.getNode("names")
    if names_node.empty() or not names_node.isSeq():
        raise ValueError(f"{intri}: missing the list 'names'")
    names = [names_node.at(i).string() for i in range(names_node.size())]
    cams = []
    for n in names:
        where = f"{intri.parent}: camera {n!r}"
        K = _mat(fi, f"K_{n}", where)
        if K is None or K.shape != (3, 3):
            raise ValueError(f"{where}: missing K_{n} (3x3) in intri.yml")
        dist = _mat(fi, f"dist_{n}", where)
        dist = np.zeros(5) if dist is None else dist.ravel()
        R = _mat(fe, f"Rot_{n}", where)
        if R is None:
            rvec = _mat(fe, f"R_{n}", where)
            if rvec is None or rvec.size != 3:
                raise ValueError(f"{where}: needs Rot_{n} (3x3) or R_{n} (3x1) in extri.yml")
            R = lie.so3_exp(rvec.ravel())
        T = _mat(fe, f"T_{n}", where)
        if T is None or T.size != 3:
            raise ValueError(f"{where}: missing T_{n} (3x1) in extri.yml")
        H, W = _mat(fi, f"H_{n}", where), _mat(fi, f"W_{n}", where)
        if H is not None and W is not None:
            size = (int(W.ravel()[0]), int(H.ravel()[0]))
        elif image_sizes and n in image_sizes:
            size = tuple(image_sizes[n])
        else:
            raise ValueError(
                f"{where}: EasyMocap files carry no image size; give image_sizes[{n!r}]"
            )
        try:
            cams.append(Camera(n, K, dist, R, T.ravel(), size[0], size[1]))
        except ValueError as e:
            raise ValueError(f"{intri.parent}: {e}") from None
    fi.release()
    fe.release()
    return CameraRig(tuple(cams))


def save_easymocap(folder: str | Path, rig: CameraRig) -> None:
    """Write ``intri.yml`` and ``extri.yml`` (with ``H_``/``W_`` sizes) into ``folder``."""
    d = Path(folder)
    d.mkdir(parents=True, exist_ok=True)
    fi = cv2.FileStorage(str(d / "intri.yml"), cv2.FILE_STORAGE_WRITE)
    fe = cv2.FileStorage(str(d / "extri.yml"), cv2.FILE_STORAGE_WRITE)
    fi.write("names", list(rig.names))
    fe.write("names", list(rig.names))
    for c in rig:
        fi.write(f"K_{c.name}", c.K)
        fi.write(f"dist_{c.name}", c.dist.reshape(1, 5))
        fi.write(f"H_{c.name}", c.height)
        fi.write(f"W_{c.name}", c.width)
        fe.write(f"R_{c.name}", lie.so3_log(c.R_cam_world).reshape(3, 1))
        fe.write(f"Rot_{c.name}", c.R_cam_world)
        fe.write(f"T_{c.name}", c.t_cam_world.reshape(3, 1))
    fi.release()
    fe.release()
