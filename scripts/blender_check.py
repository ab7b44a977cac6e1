"""Import a shot with Blender (PyPI bpy) and print its shape keys and how their values move."""
import sys
import bpy
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.wm.usd_import(filepath=sys.argv[1])
scene = bpy.context.scene
for obj in bpy.data.objects:
    keys = obj.data.shape_keys if obj.type == "MESH" else None
    if not keys:
        continue
    names = [k.name for k in keys.key_blocks]
    print(obj.name, "shape keys:", len(names), names[:6], "...")
    track = {}
    for f in range(int(scene.frame_start), int(scene.frame_end) + 1):
        scene.frame_set(f)
        for k in keys.key_blocks[1:]:
            track.setdefault(k.name, []).append(k.value)
    for name in ("jawOpen", "mouthClose", "mouthFunnel", "eyeBlinkLeft"):
        v = track.get(name, [])
        if v:
            print(f"  {name}: min {min(v):.3f} max {max(v):.3f} distinct {len(set(round(x, 4) for x in v))} over frames {scene.frame_start}-{scene.frame_end}")
