"""``difface validate STAGE``: UsdValidation plus the difface contract; exit 1 on errors."""
from __future__ import annotations

import json
import sys

import click


@click.command(name="validate")
@click.argument("stage", type=click.Path(dir_okay=False))
@click.option("--model", type=click.Path(exists=True), help="Check topology against this model (default: shipped).")
@click.option("--json", "as_json", is_flag=True, help="Print the problems as JSON.")
def command(stage, model, as_json):
    """Check STAGE: USD's validators, audio resolves and decodes, API prim types, keyframes, topology."""
    from difface_usd.stage.stage_io import open_stage
    from difface_usd.stage.validate import validate_stage

    problems = validate_stage(open_stage(stage), model)
    errors = [p for p in problems if p.severity == "error"]
    if as_json:
        click.echo(json.dumps({"stage": stage, "errors": len(errors), "problems": [p.as_dict() for p in problems]},
                              indent=2))
    else:
        for problem in problems:
            click.echo(str(problem))
        click.echo(f"{stage}: {len(errors)} error(s), {len(problems) - len(errors)} warning(s)")
    sys.exit(1 if errors else 0)
