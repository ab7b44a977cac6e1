"""The schema plugin: generated files up to date, registered at import, fallbacks and restrictions."""
import subprocess
import sys

import difface_usd.stage  # noqa: F401  registers the plugin before the registry is touched
from difface_usd.engine.diffusion import SCHEDULERS   # numpy only, no torch
from difface_usd_schemas import PLUGIN_DIR, SCHEMA_SOURCE
from pxr import Usd, UsdGeom


def test_generated_files_match_schema_source():
    run = subprocess.run([sys.executable, "-m", "pxr.Usd.usdGenSchema", "--validate", str(SCHEMA_SOURCE),
                          str(PLUGIN_DIR)], capture_output=True, text=True)
    assert run.returncode == 0, run.stdout + run.stderr


def test_plug_info_has_no_placeholders():
    text = (PLUGIN_DIR / "plugInfo.json").read_text()
    assert "@PLUG_INFO" not in text and '"LibraryPath"' not in text


def test_schemas_registered_with_fallbacks():
    assert difface_usd.stage.schemas_registered()
    stage = Usd.Stage.CreateInMemory()
    head = UsdGeom.Xform.Define(stage, "/Head").GetPrim()
    face = UsdGeom.Mesh.Define(stage, "/Head/Face").GetPrim()
    face.ApplyAPI("DiffaceFaceAPI")
    head.ApplyAPI("DiffaceHeadAPI")
    face.ApplyAPI("DiffaceEditAPI", "fix")
    assert face.HasAPI("DiffaceSamplingAPI")            # built in: one property set for face and head
    assert face.GetAttribute("difface:sampler").Get() == "default"
    # the schema's tokens are the engine's scheduler registry (a drift test: the schema is generated)
    assert face.GetAttribute("difface:sampler").GetMetadata("allowedTokens") == ["default", *sorted(SCHEDULERS)]
    assert face.GetAttribute("difface:samples").Get() == 1
    assert face.GetAttribute("difface:guidanceScale").Get() == -1
    assert tuple(head.GetAttribute("difface:pivot").Get()) == (0, 0, 0)
    assert face.GetAttribute("difface:edit:fix:enabled").Get() is True
    assert face.GetAttribute("difface:edit:fix:part").Get() == "both"
    assert str(face.GetAttribute("difface:edit:fix:points").GetTypeName()) == "point3f[]"


def test_api_restricted_to_prim_types():
    stage = Usd.Stage.CreateInMemory()
    xform = UsdGeom.Xform.Define(stage, "/X").GetPrim()
    scope = stage.DefinePrim("/S", "Scope")
    assert not xform.CanApplyAPI("DiffaceFaceAPI")
    assert xform.CanApplyAPI("DiffaceHeadAPI")
    assert not scope.CanApplyAPI("DiffaceHeadAPI")


def test_every_property_documented():
    from pxr import Sdf

    layer = Sdf.Layer.FindOrOpen(str(SCHEMA_SOURCE))
    for cls in layer.rootPrims:
        if cls.name == "GLOBAL":
            continue
        assert cls.documentation, cls.name
        for prop in cls.properties:
            assert prop.documentation, f"{cls.name}.{prop.name}"


def test_late_registration_is_reported_not_silent():
    code = ("import warnings; warnings.simplefilter('error')\n"
            "from pxr import Usd; Usd.SchemaRegistry()\n"
            "try:\n    import difface_usd.stage\nexcept RuntimeWarning as w:\n    print('warned:', w)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env={
        k: v for k, v in __import__("os").environ.items() if k != "PXR_PLUGINPATH_NAME"}).stdout
    assert out.startswith("warned: the difface schemas are not registered")
