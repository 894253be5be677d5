"""The programs users open a run with, as the tests drive them: the Khronos glTF validator
(npm, installed by make into tools/js), a glTF reader that evaluates the file's node
hierarchy and skin itself (pygltflib only parses), and headless Chromium (Debian's chromium and
chromium-driver) through selenium. Each ``need_*`` skips with what to install."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

TOOLS_JS = Path(__file__).parents[1] / "tools" / "js"
# .ci/run sets it: there the programs are installed, and a missing one fails instead of skipping
REQUIRED = os.environ.get("TWISTCAP_REQUIRE_VIEWERS") == "1"
CHROMIUM, CHROMEDRIVER = "/usr/bin/chromium", "/usr/bin/chromedriver"
# glTF (y up) to ours (z up): the inverse of (x, y, z) -> (x, z, -y)
OURS_FROM_GLTF = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def _missing(why: str) -> None:
    if REQUIRED:
        pytest.fail(f"TWISTCAP_REQUIRE_VIEWERS=1 but {why}")
    pytest.skip(why)


def validate_gltf(path: Path) -> dict:
    """The Khronos validator's report of ``path`` (skips where it is not installed)."""
    if shutil.which("node") is None or not (TOOLS_JS / "node_modules" / "gltf-validator").is_dir():
        _missing("the glTF validator is not installed: make install (npm ci in tools/js)")
    done = subprocess.run(["node", str(TOOLS_JS / "validate_gltf.mjs"), str(path)],
                          cwd=TOOLS_JS, check=True, capture_output=True, text=True)  # fmt: skip
    return json.loads(done.stdout)


class Glb:
    """A .glb read with pygltflib and evaluated here: node transforms, animation samples (at
    their key times only: no interpolation needed) and linear blend skinning."""

    def __init__(self, path: Path) -> None:
        import pygltflib

        self.doc = pygltflib.GLTF2().load_binary(str(path))
        self.blob = self.doc.binary_blob()
        self.names = [n.name for n in self.doc.nodes]

    def accessor(self, i: int) -> np.ndarray:
        a = self.doc.accessors[i]
        view = self.doc.bufferViews[a.bufferView]
        dtype = {5126: np.float32, 5121: np.uint8, 5123: np.uint16, 5125: np.uint32}
        width = {"SCALAR": 1, "VEC3": 3, "VEC4": 4, "MAT4": 16}[a.type]
        start = (view.byteOffset or 0) + (a.byteOffset or 0)
        flat = np.frombuffer(self.blob, dtype[a.componentType], a.count * width, start)
        return flat.reshape(a.count, width).astype(np.float64)

    @property
    def times(self) -> np.ndarray:
        return self.accessor(self.doc.animations[0].samplers[0].input)[:, 0]

    def _local(self, k: int) -> list[np.ndarray]:
        """Every node's local matrix at animation sample ``k``."""
        trs = [{"t": np.array(n.translation or [0, 0, 0], float),
                "r": np.array(n.rotation or [0, 0, 0, 1], float)} for n in self.doc.nodes]  # fmt: skip
        anim = self.doc.animations[0]
        for ch in anim.channels:
            out = self.accessor(anim.samplers[ch.sampler].output)[k]
            trs[ch.target.node]["t" if ch.target.path == "translation" else "r"] = out
        mats = []
        for x in trs:
            m = np.eye(4)
            m[:3, :3] = Rotation.from_quat(x["r"]).as_matrix()  # (x, y, z, w), as glTF
            m[:3, 3] = x["t"]
            mats.append(m)
        return mats

    def world(self, k: int) -> list[np.ndarray]:
        """Every node's world matrix at sample ``k`` (glTF axes)."""
        local = self._local(k)
        world: list[np.ndarray | None] = [None] * len(local)

        def visit(i: int, parent: np.ndarray) -> None:
            world[i] = parent @ local[i]
            for c in self.doc.nodes[i].children or []:
                visit(c, world[i])

        for i in self.doc.scenes[self.doc.scene].nodes:
            visit(i, np.eye(4))
        return world  # type: ignore[return-value]

    def joints_world(self, k: int, names: list[str]) -> np.ndarray:
        """``(J, 3)`` the named joint nodes' positions at sample ``k``, in our axes."""
        w = self.world(k)
        return np.array([w[self.names.index(n)][:3, 3] for n in names]) @ OURS_FROM_GLTF.T

    def skinned_vertices(self, k: int) -> np.ndarray:
        """``(V, 3)`` the mesh skinned at sample ``k`` as a glTF viewer does, in our axes."""
        skin = self.doc.skins[0]
        prim = self.doc.meshes[0].primitives[0]
        ibm = self.accessor(skin.inverseBindMatrices).reshape(-1, 4, 4).transpose(0, 2, 1)
        w = self.world(k)
        M = np.array([w[j] @ ibm[i] for i, j in enumerate(skin.joints)])
        X = self.accessor(prim.attributes.POSITION)
        J = self.accessor(prim.attributes.JOINTS_0).astype(int)
        W = self.accessor(prim.attributes.WEIGHTS_0)
        blend = np.einsum("vi,vixy->vxy", W, M[J])
        return (np.einsum("vxy,vy->vx", blend[:, :3, :3], X) + blend[:, :3, 3]) @ OURS_FROM_GLTF.T


def joints_csv(path: Path) -> tuple[list[str], np.ndarray]:
    """``joints.csv`` as joint names and ``(N, J, 3)``."""
    rows = [r.split(",") for r in path.read_text().splitlines()[1:]]
    names = list(dict.fromkeys(r[1] for r in rows))
    xyz = np.array([[float(v) for v in r[2:5]] for r in rows])
    return names, xyz.reshape(-1, len(names), 3)


def blender_command(tool: Path, *args: str) -> list[str]:
    """The command that runs a Blender script ``tool`` with ``args``: with the Python that
    ``TWISTCAP_BLENDER_PYTHON`` names (bpy as a module), else with ``blender`` on the PATH
    (Debian's package; .ci/run installs it); skips without either."""
    python = os.environ.get("TWISTCAP_BLENDER_PYTHON")
    if python:
        return [python, str(tool), *args]
    blender = shutil.which("blender")
    if blender is None:
        _missing("no Blender: apt-get install blender python3-numpy, or set "
                 "TWISTCAP_BLENDER_PYTHON to a Python with bpy")  # fmt: skip
    return [blender, "--background", "--factory-startup", "--python", str(tool), "--", *args]


def browser():
    """A headless Chromium driven by selenium (skips where it is not installed). WebGL runs on
    SwiftShader, the CPU renderer, as on a machine without a GPU."""
    webdriver = pytest.importorskip("selenium.webdriver", reason="pip install selenium")
    from selenium.webdriver.chrome.service import Service

    if not (Path(CHROMIUM).exists() and Path(CHROMEDRIVER).exists()):
        _missing("no Chromium: apt-get install chromium chromium-driver (.ci/run does)")
    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    for flag in ("--headless=new", "--no-sandbox", "--use-angle=swiftshader",
                 "--enable-unsafe-swiftshader", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run",
                 "--window-size=1400,1000"):  # fmt: skip
        options.add_argument(flag)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    return webdriver.Chrome(service=Service(CHROMEDRIVER), options=options)


def open_report(driver, path: Path, timeout_s: float = 30.0) -> None:
    """Open ``path`` and wait until its viewer says it is ready."""
    driver.get(path.resolve().as_uri())
    t_end = time.monotonic() + timeout_s
    while not driver.execute_script("return !!(window.twistcap && window.twistcap.ready)"):
        if time.monotonic() > t_end:
            raise AssertionError(f"{path}: the viewer was not ready within {timeout_s} s")
        time.sleep(0.05)


def need_opensim():
    """OpenSim's Python package (the extra ``twistcap[opensim]``; skips without it)."""
    try:
        import opensim
    except ImportError:
        _missing("OpenSim's Python package is not installed: pip install -e '.[opensim]'")
    return opensim
