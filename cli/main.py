"""The ``difface`` command: a thin front over the library.

Sub-commands live in ``difface_cli.commands.<name>`` and are imported only when used, so
``difface env`` or ``difface validate`` never pay for importing torch.
"""
from __future__ import annotations

import importlib
import sys

import click

# name -> (module under difface_cli.commands, one-line help). Each module defines `command`.
COMMANDS: dict[str, tuple[str, str]] = {
    "synth": ("synth", "Make a new shot from an audio file and process it."),
    "process": ("process", "Run face and head diffusion on a stage and write a result layer."),
    "edit": ("edit", "Author edits on a shot: keyframes and in-betweens, each its own layer."),
    "batch": ("batch", "Process many shots (one idempotent task each), locally or on Dask."),
    "farm": ("farm", "Write render-farm job templates (OpenJD) for shots."),
    "validate": ("validate", "Check a stage against the difface contract."),
    "preview": ("preview", "Render the composed stage to EXR frames, proxies and a movie."),
    "demo": ("demo", "Synthesize, process and render the bundled clip."),
    "env": ("env", "Print the environment a DCC or farm launcher needs."),
    "train": ("train", "Train a face or head model."),
    "personalize": ("personalize", "Fine-tune the face and head models on an actor's takes (USD)."),
    "eval": ("evaluate", "Compute metrics for a model on a dataset split."),
    "corpus": ("corpus", "Build the synthetic speech-to-motion corpus."),
    "asset": ("asset", "Build the default head asset from anny's CC0 data."),
    "bind": ("bind", "Bind a character head mesh of any topology to the face model."),
    "character": ("character", "Make a test character from the default head (remeshed, stylised)."),
    "rig": ("rig", "Write an asset's ARKit blendshape rig (UsdSkel) into an overlay layer."),
    "export": ("export", "Write a take's ARKit curves as a Live Link Face CSV or JSON."),
}


class LazyGroup(click.Group):
    def list_commands(self, ctx):
        return sorted(COMMANDS)

    def get_command(self, ctx, name):
        if name not in COMMANDS:
            return None
        module_name, _ = COMMANDS[name]
        return importlib.import_module(f"difface_cli.commands.{module_name}").command

    def format_commands(self, ctx, formatter):
        rows = [(name, COMMANDS[name][1]) for name in self.list_commands(ctx)]
        with formatter.section("Commands"):
            formatter.write_dl(rows)


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="difface-usd")
def cli() -> None:
    """difface: dialogue to holistic 3D facial animation, as USD layers."""


def main() -> None:
    from difface_usd.errors import DiffaceError

    try:
        cli.main(prog_name="difface", standalone_mode=False)
    except click.exceptions.Abort:
        click.echo("aborted", err=True)
        sys.exit(130)
    except click.ClickException as exc:
        # One line, like every other user error (click's own usage block takes several).
        ctx = getattr(exc, "ctx", None)
        hint = f" (see '{ctx.command_path} --help')" if ctx is not None else ""
        click.echo(f"difface: error: {exc.format_message()}{hint}", err=True)
        sys.exit(exc.exit_code)
    except DiffaceError as exc:
        click.echo(f"difface: error: {exc}", err=True)
        sys.exit(exc.exit_code)


if __name__ == "__main__":
    main()
