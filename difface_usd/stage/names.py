"""Schema, property and op names shared by the reader, the writer and the validators."""
from __future__ import annotations

FACE_API = "DiffaceFaceAPI"
HEAD_API = "DiffaceHeadAPI"
EDIT_API = "DiffaceEditAPI"
SAMPLING_API = "DiffaceSamplingAPI"   # the sampling properties both Face and Head APIs carry
BINDING_API = "DiffaceBindingAPI"
BINDING_PREFIX = "difface:binding"
EDIT_PREFIX = "difface:edit"

AUDIO_REL = "difface:audio"
MODEL = "difface:model"
GUIDANCE = "difface:guidanceScale"
SEED = "difface:seed"
SAMPLES = "difface:samples"
STEPS = "difface:steps"
SAMPLER = "difface:sampler"
CONDITIONING = "difface:conditioning"
STYLE = "difface:style"
OUTPUT_LAYER = "difface:outputLayer"
PIVOT = "difface:pivot"
OUTPUT = "difface:output"                      # points | blendShapes | both (DiffaceFaceAPI)
NAME_MAP = "difface:blendShapeNameMap"

# Ops the result layer appends to the head's own xformOpOrder (turn about the neck pivot).
PIVOT_OP = "xformOp:translate:diffacePivot"
ORIENT_OP = "xformOp:orient:difface"
INVERSE_PIVOT_OP = "!invert!xformOp:translate:diffacePivot"
RESULT_OPS = (PIVOT_OP, ORIENT_OP, INVERSE_PIVOT_OP)

VARIANT_SET = "diffaceSample"
PROVENANCE_KEY = "difface"   # customLayerData key of a result layer

# The blendshape rig difface authors (difface rig) and the animation a result binds to it.
RIG_SKELETON = "DiffaceSkel"
RIG_JOINT = "root"
ANIMATION = "DiffaceAnimation"


def edit_attr(name: str, prop: str) -> str:
    return f"{EDIT_PREFIX}:{name}:{prop}"


def variant_name(sample: int) -> str:
    return f"sample{sample}"
