"""Import a .glb with Blender's own glTF importer (its defaults) and write the armature's bone
heads at every animation key, in Blender's world frame, as JSON.

Run: blender --background --factory-startup --python tools/blender_glb_heads.py -- IN.glb OUT.json FPS
(or `python tools/blender_glb_heads.py IN.glb OUT.json FPS` with bpy as a module)
(FPS: the scene's frame rate during the import, so that the keys fall on whole frames).
"""

import json
import sys

import bpy
import numpy

# Debian's Blender 3.4 importer still says np.bool, which its NumPy (1.24) no longer has
if not hasattr(numpy, "bool"):
    numpy.bool = bool

glb, out, fps = sys.argv[sys.argv.index("--") + 1 :] if "--" in sys.argv else sys.argv[1:]
bpy.ops.wm.read_factory_settings(use_empty=True)
scene = bpy.context.scene
scene.render.fps = round(float(fps))
bpy.ops.import_scene.gltf(filepath=glb)
arm = next(o for o in scene.objects if o.type == "ARMATURE")
action = arm.animation_data.action
keys = sorted({round(k.co[0], 4) for fc in action.fcurves for k in fc.keyframe_points})
heads = {b.name: [] for b in arm.pose.bones}
for key in keys:
    scene.frame_set(int(key), subframe=key - int(key))
    for b in arm.pose.bones:
        heads[b.name].append(list(arm.matrix_world @ b.head))
with open(out, "w") as f:
    json.dump({"keys": keys, "heads": heads, "blender": bpy.app.version_string}, f)
