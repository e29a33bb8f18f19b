"""Imports wavedb's meshes into Blender (the `bpy` module) and prints what Blender made, as JSON.

Usage: python blender_read.py usd STAGE.usda FRAMES
       python blender_read.py ply FORWARD UP FILE.ply

`usd`: imports the stage with Blender's USD importer and its defaults, then for every frame
0..FRAMES-1 evaluates the scene and reports each mesh object's vertex and face counts and its
highest world z. `ply`: imports one PLY file with the given forward and up axes (Blender's
enum names, e.g. NEGATIVE_Z and Y) and reports the same for the one frame. Both also report
the objects, their modifiers, and the scene's frame range and rate. `tests/blender.rs` runs
this and checks the figures against the PLY files.
"""

import json
import sys

import bpy


def world_mesh(obj):
    graph = bpy.context.evaluated_depsgraph_get()
    ev = obj.evaluated_get(graph)
    mesh = ev.to_mesh()
    zs = [(ev.matrix_world @ v.co).z for v in mesh.vertices]
    out = {"vertices": len(mesh.vertices), "faces": len(mesh.polygons), "z_max": max(zs, default=None)}
    ev.to_mesh_clear()
    return out


def main():
    mode = sys.argv[1]
    bpy.ops.wm.read_factory_settings(use_empty=True)
    if mode == "usd":
        path, frames = sys.argv[2], int(sys.argv[3])
        result = bpy.ops.wm.usd_import(filepath=path)
    else:
        forward, up, path = sys.argv[2], sys.argv[3], sys.argv[4]
        frames = 1
        result = bpy.ops.wm.ply_import(filepath=path, forward_axis=forward, up_axis=up)
    scene = bpy.context.scene
    meshes = [o for o in bpy.data.objects if o.type == "MESH"]
    per_frame = []
    for f in range(frames):
        scene.frame_set(f)
        per_frame.append({o.name: world_mesh(o) for o in meshes})
    print(
        json.dumps(
            {
                "result": sorted(result),
                "objects": [
                    {"name": o.name, "type": o.type, "modifiers": [m.type for m in o.modifiers]}
                    for o in bpy.data.objects
                ],
                "frame_start": scene.frame_start,
                "frame_end": scene.frame_end,
                "fps": scene.render.fps / scene.render.fps_base,
                "frames": per_frame,
            }
        )
    )


if __name__ == "__main__":
    main()
