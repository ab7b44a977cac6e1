"""``difface edit add|list|disable|enable|remove SHOT``: author edits, each in its own layer.

Thin: parsing and printing only; the work is in ``difface_usd.stage.edit_authoring``.
"""
from __future__ import annotations

import json

import click

from difface_usd.stage.edit_authoring import PARTS


def _echo(payload, as_json: bool, lines) -> None:
    if as_json:
        click.echo(json.dumps(payload, indent=2, sort_keys=True))
    else:
        for line in lines:
            click.echo(line)


@click.group(name="edit")
def command() -> None:
    """Author edits on a shot: keyframes and in-betweens, each its own edit layer.

    After adding one, run `difface process SHOT --attach` to apply it.
    """


@command.command(name="add")
@click.argument("stage", type=click.Path(dir_okay=False))
@click.option("--name", required=True, help="Edit name (the DiffaceEditAPI instance).")
@click.option("--prim", metavar="PATH", help="The target's face mesh or head prim (default: the only target).")
@click.option("--part", type=click.Choice(PARTS), default="both", show_default=True,
              help="What the ranges regenerate.")
@click.option("--range", "ranges", multiple=True, metavar="A:B",
              help="Stage frames A..B (inclusive) to regenerate (repeatable; none: the whole shot).")
@click.option("--key", "keys", multiple=True, metavar="FRAME[=SOURCE]",
              help="Keyframe at FRAME from the composed pose there, at another frame (40=12), or from a "
                   "sculpted mesh (40=pose.usda[:/Mesh][@TIME]). Repeatable.")
@click.option("--layer", type=click.Path(dir_okay=False), help="Edit layer to create (default: STAGE.edit.NAME.usda).")
@click.option("--json", "as_json", is_flag=True, help="Print one machine-readable summary.")
def add(stage, name, prim, part, ranges, keys, layer, as_json):
    """Write a new edit layer and insert it above the result it edits."""
    from difface_usd.stage.edit_authoring import EditRequest, add_edit, parse_key, parse_range

    request = EditRequest(name=name, part=part, ranges=[parse_range(r) for r in ranges],
                          keys=[parse_key(k) for k in keys], prim=prim, layer=layer)
    added = add_edit(stage, request)
    _echo(added.as_dict(), as_json, [
        f"wrote edit layer {added.layer}",
        f"  on {', '.join(added.prims)}; ranges {', '.join(f'{a:g}-{b:g}' for a, b in added.ranges) or 'whole shot'}; "
        f"keys {', '.join(f'{k:g}' for k in added.face_keys or added.head_keys) or 'none'}",
        f"inserted into {added.inserted_into}",
        f"apply it with `difface process {stage} --attach`"])


@command.command(name="list")
@click.argument("stage", type=click.Path(dir_okay=False))
@click.option("--json", "as_json", is_flag=True, help="Print one machine-readable summary.")
def list_(stage, as_json):
    """The edits on STAGE: their layers, whether enabled and applied, and by which result."""
    from difface_usd.stage.edit_manage import list_edits

    infos = list_edits(stage)
    lines = []
    for info in infos:
        state = "disabled" if not info.enabled else ("applied" if info.applied_by else "pending")
        keys = info.face_keys or info.head_keys
        lines.append(f"{info.prim}:{info.name}  {state}  part={info.part}  "
                     f"ranges={' '.join(f'{a:g}-{b:g}' for a, b in info.ranges) or 'whole shot'}  "
                     f"keys={' '.join(f'{k:g}' for k in keys) or '-'}")
        lines.append(f"    layer {info.layer}")
        lines += [f"    applied by {layer}" for layer in info.applied_by]
        lines += [f"    stale in {layer} (the edit changed since)" for layer in info.stale_in]
    _echo({"edits": [i.as_dict() for i in infos]}, as_json, lines or ["no edits"])


def _change_command(action: str, doc: str):
    @command.command(name=action, help=doc)
    @click.argument("stage", type=click.Path(dir_okay=False))
    @click.argument("name")
    @click.option("--prim", metavar="PATH", help="Only the edit on this prim.")
    @click.option("--json", "as_json", is_flag=True, help="Print one machine-readable summary.")
    def change(stage, name, prim, as_json):
        from difface_usd.stage.edit_manage import remove_edit, set_enabled

        if action == "remove":
            result = remove_edit(stage, name, prim)
        else:
            result = set_enabled(stage, name, action == "enable", prim)
        _echo(result.as_dict(), as_json, [f"{result.action} {name} on {', '.join(result.prims)}"]
              + [f"  wrote {p}" for p in result.layers_written]
              + [f"  detached {p}" for p in result.detached]
              + ([f"run `difface process {stage} --attach` to re-apply the remaining edits"]
                 if result.detached or action == "enable" else []))

    return change


_change_command("disable", "Disable edit NAME; the results that applied it are detached.")
_change_command("enable", "Enable edit NAME again (pending for `difface process`).")
_change_command("remove", "Take edit NAME's layer and the results that applied it out of the stack (files stay).")
