"""``difface env``: the environment a DCC or farm launcher needs to see the difface schemas."""
from __future__ import annotations

import json

import click


def launch_environment() -> dict[str, str]:
    """Path-list variables to prepend. USD reads PXR_PLUGINPATH_NAME once, when pxr is first
    imported, so it must be in the environment before the DCC starts."""
    from difface_usd_schemas import PLUGIN_DIR

    return {"PXR_PLUGINPATH_NAME": str(PLUGIN_DIR)}


def _line(shell: str, name: str, value: str) -> str:
    if shell == "csh":
        return (f'if ($?{name}) then\n  setenv {name} "{value}:${{{name}}}"\nelse\n'
                f'  setenv {name} "{value}"\nendif')
    if shell == "cmd":
        return f'set "{name}={value};%{name}%"'
    return f'export {name}="{value}${{{name}:+:${{{name}}}}}"'


@click.command(name="env")
@click.option("--shell", type=click.Choice(["sh", "csh", "cmd"]), default="sh", show_default=True,
              help="Syntax: sh (bash, zsh), csh (tcsh), cmd (Windows).")
@click.option("--json", "as_json", is_flag=True, help="Print the variables as a JSON object.")
def command(shell, as_json):
    """Print the environment a DCC or farm launcher needs (eval "$(difface env)")."""
    env = launch_environment()
    if as_json:
        click.echo(json.dumps(env, indent=2, sort_keys=True))
        return
    for name, value in env.items():
        click.echo(_line(shell, name, value))
