"""Make the shot that ``scripts/blender_check_character.py`` opens in Blender: the stylised test
character bound, processed at the shipped defaults, and usd-core's composed points at a few frames.

    .venv/bin/python scripts/blender_character_shot.py OUT_DIR
    /path/to/bpy-python scripts/blender_check_character.py OUT_DIR/shot.usda OUT_DIR/expected.npz
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

FRAMES = (1, 30, 60, 90)


def main(out: Path) -> None:
    from pxr import Usd

    from difface_usd.characters.make import stylised
    from difface_usd.pipeline import process_stage
    from difface_usd.shipped import DATA_DIR
    from difface_usd.stage.binding import bind_prim
    from difface_usd.stage.character_asset import MESH, write_character_asset
    from difface_usd.stage.shot import write_shot

    out.mkdir(parents=True, exist_ok=True)
    asset = write_character_asset(out / "character.usda", stylised())
    _, overlay = bind_prim(asset, MESH)
    shot = write_shot(out / "shot.usda", overlay, audio=str(DATA_DIR / "demo" / "line.wav"), tcps=24, duration=5.7)
    process_stage(shot, attach=True, force=True)
    prim = "/Shot/Head/Geo"
    stage = Usd.Stage.Open(str(shot))          # held: a prim of a collected stage has expired
    attr = stage.GetPrimAtPath(prim).GetAttribute("points")
    np.savez(out / "expected.npz", prim=prim, frames=np.array(FRAMES),
             points=np.stack([np.asarray(attr.Get(f)) for f in FRAMES]))
    print(f"{shot} and {out / 'expected.npz'} written")


if __name__ == "__main__":
    main(Path(sys.argv[1]))
