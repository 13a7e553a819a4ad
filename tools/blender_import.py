"""Import a GLB into Blender (headless) and report what Blender made of it.

Run by `tools.blender.import_glbs` as ``blender -b --factory-startup --python
tools/blender_import.py -- FILE.glb ...``; it runs inside Blender's own Python (bpy), so it
imports nothing from the project. For each file (a fresh empty scene each) it prints one line
``S2M_BLENDER {json}`` with ``file`` and:

- ``armatures``: per armature object its bone count;
- ``meshes``: per mesh object its vertex count and shape key names;
- ``actions``: per action its name, frame range and the data it animates (``OBJECT`` for the
  armature's bones, ``KEY`` for shape keys);
- ``motion``: per armature action, how far the skinned mesh's vertices move between the
  action's first frame and its middle (the largest displacement, in metres), evaluated with the
  modifiers (armature deformation) applied.
"""

import json
import sys

import bpy  # type: ignore[import-not-found]


def _mesh_positions(obj, depsgraph):
    evaluated = obj.evaluated_get(depsgraph)
    mesh = evaluated.to_mesh()
    world = evaluated.matrix_world
    points = [world @ v.co for v in mesh.vertices]
    evaluated.to_mesh_clear()
    return points


def _largest_move(obj, armature, action, scene):
    armature.animation_data.action = action
    start, end = (int(round(f)) for f in action.frame_range)
    positions = []
    for frame in (start, (start + end) // 2):
        scene.frame_set(frame)
        positions.append(_mesh_positions(obj, bpy.context.evaluated_depsgraph_get()))
    return max(((a - b).length for a, b in zip(*positions)), default=0.0)


def main(path: str) -> None:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_scene.gltf(filepath=path)
    scene = bpy.context.scene
    armatures = [o for o in scene.objects if o.type == "ARMATURE"]
    meshes = [o for o in scene.objects if o.type == "MESH"]
    out = {
        "file": path,
        "armatures": [{"name": a.name, "bones": len(a.data.bones)} for a in armatures],
        "meshes": [{"name": m.name, "vertices": len(m.data.vertices),
                    "shape_keys": [k.name for k in m.data.shape_keys.key_blocks] if m.data.shape_keys else []}
                   for m in meshes],
        "actions": [{"name": a.name, "frame_range": [float(f) for f in a.frame_range],
                     "id_root": a.id_root} for a in bpy.data.actions],
        "fps": scene.render.fps / scene.render.fps_base,
        "motion": {},
    }
    if armatures and meshes:
        armature = armatures[0]
        if armature.animation_data is None:
            armature.animation_data_create()
        # Every track muted: the action set on the armature alone drives the pose.
        for track in armature.animation_data.nla_tracks:
            track.mute = True
        skinned = [m for m in meshes if any(mod.type == "ARMATURE" for mod in m.modifiers)] or meshes
        for action in bpy.data.actions:
            if action.id_root == "OBJECT" and any(c.data_path.startswith("pose.bones") for c in action.fcurves):
                out["motion"][action.name] = _largest_move(skinned[0], armature, action, scene)
    print("S2M_BLENDER " + json.dumps(out), flush=True)


if __name__ == "__main__":
    for glb in sys.argv[sys.argv.index("--") + 1:]:
        main(glb)
