"""Import a BVH file with Blender's own importer and write where Blender puts each bone's head,
per frame, as JSON: a check of ``twistcap.export.bvh`` against the tool it writes for.

Run with a Python that has Blender as a module (``pip install bpy``; bpy 5.0 wheels are for
CPython 3.11, and bpy pins its own numpy, so use a virtual environment of its own, not the
project's): ``python tools/blender_bvh_heads.py motion.bvh heads.json``; or with Blender
itself, ``blender --background --factory-startup --python tools/blender_bvh_heads.py --
motion.bvh heads.json``. The importer runs with
its defaults (forward -Z, up Y, scale 1, native Euler order), as a user's File > Import would.
``tests/test_bvh_blender.py`` runs this (see ``tests.viewers.blender_command``).
"""

from __future__ import annotations

import json
import sys


def _open_without_universal_newlines() -> None:
    """Debian's Blender 3.4 importer opens the file in mode 'rU', which its Python (3.11) no
    longer accepts; give the importer an ``open`` that drops the 'U'."""
    import builtins

    try:
        import io_anim_bvh.import_bvh as importer
    except ImportError:  # a Blender whose importer lives elsewhere has no such problem
        return
    importer.open = lambda file, mode="r", *a, **k: builtins.open(file, mode.replace("U", ""),
                                                                   *a, **k)  # fmt: skip


def main(bvh: str, out: str) -> None:
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    _open_without_universal_newlines()
    scene = bpy.context.scene
    bpy.ops.import_anim.bvh(filepath=bvh, frame_start=1)  # the defaults otherwise
    arm = next(o for o in scene.objects if o.type == "ARMATURE")
    first, last = (round(f) for f in arm.animation_data.action.frame_range)
    heads: dict[str, list[list[float]]] = {b.name: [] for b in arm.pose.bones}
    for frame in range(first, last + 1):  # the BVH's frame k is Blender's frame 1 + k
        scene.frame_set(frame)
        for b in arm.pose.bones:
            heads[b.name].append(list(arm.matrix_world @ b.head))
    rest = {b.name: list(arm.matrix_world @ b.head_local) for b in arm.data.bones}
    with open(out, "w") as f:
        json.dump({"bpy": bpy.app.version_string, "heads": heads, "rest_heads": rest}, f)


if __name__ == "__main__":
    # `python this.py BVH OUT` (bpy as a module) or `blender -b --python this.py -- BVH OUT`
    args = sys.argv[sys.argv.index("--") + 1 :] if "--" in sys.argv else sys.argv[1:]
    main(*args)
