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
    "validate": ("validate", "Check a stage against the difface contract."),
    "preview": ("preview", "Render the composed stage to EXR frames, proxies and a movie."),
    "demo": ("demo", "Synthesize, process and render the bundled clip."),
    "env": ("env", "Print the environment a DCC or farm launcher needs."),
    "train": ("train", "Train a face or head model."),
    "eval": ("evaluate", "Compute metrics for a model on a dataset split."),
    "corpus": ("corpus", "Build the synthetic speech-to-motion corpus."),
    "asset": ("asset", "Build the default head asset from anny's CC0 data."),
    "bind": ("bind", "Bind a character head mesh of any topology to the face model."),
    "character": ("character", "Make a test character from the default head (remeshed, stylised)."),
}


class LazyGroup(click.Group):
    def list_commands(self, ctx):
        return sorted(COMMANDS)

    def get_command(self, ctx, name):
        if name not in COMMANDS:
            return None
        module_name, _ = COMMANDS[name]
        try:
            module = importlib.import_module(f"difface_cli.commands.{module_name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"difface_cli.commands.{module_name}":
                return _not_yet(name)
            raise
        return module.command

    def format_commands(self, ctx, formatter):
        rows = [(name, COMMANDS[name][1]) for name in self.list_commands(ctx)]
        with formatter.section("Commands"):
            formatter.write_dl(rows)


def _not_yet(name: str) -> click.Command:
    @click.command(name=name, help=COMMANDS[name][1])
    def missing():
        raise click.ClickException(f"'difface {name}' is not available in this build yet")

    return missing


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="difface-usd")
def cli() -> None:
    """difface: dialogue to holistic 3D facial animation, as USD layers."""


def main() -> None:
    from difface_usd.errors import DifaceError

    try:
        cli.main(standalone_mode=False)
    except click.exceptions.Abort:
        click.echo("aborted", err=True)
        sys.exit(130)
    except click.ClickException as exc:
        exc.show()
        sys.exit(exc.exit_code)
    except DifaceError as exc:
        click.echo(f"difface: error: {exc}", err=True)
        sys.exit(exc.exit_code)


if __name__ == "__main__":
    main()
