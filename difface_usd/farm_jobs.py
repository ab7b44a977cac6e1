"""Open Job Description templates for render-farm managers (Deadline Cloud and anything that
speaks OpenJD): one task per shot calling ``difface process --json``, or one per chunk of shots
calling ``difface batch --manifest CHUNK --json`` (lines of a chunk are denoised together).

The job environment carries exactly what ``difface env`` prints (``launch_environment``), so the
schemas resolve on the farm node as they do in a DCC. Retries are the farm manager's setting;
every task is idempotent (the request hash), so a retried or re-queued task redoes nothing done.
"""
from __future__ import annotations

import os
import shutil
import sys
from pathlib import Path

from difface_usd.atomic import write_text
from difface_usd.errors import DiffaceError

SPEC = "jobtemplate-2023-09"


def default_difface() -> str:
    """The ``difface`` executable of this installation (the farm node must see the same path)."""
    beside = Path(sys.executable).parent / "difface"
    return str(beside) if beside.is_file() else (shutil.which("difface") or "difface")


def _override_args(overrides: dict) -> list[str]:
    args = []
    for name, value in sorted(overrides.items()):
        if value is not None:
            args += [f"--{name}", os.path.abspath(value) if name == "model" else str(value)]
    return args


def job_template(shots: list[str], *, name: str = "difface", chunks: list[str] | None = None,
                 environment: dict[str, str], overrides: dict | None = None, timeout_s: int = 3600) -> dict:
    """The template as a dict. ``chunks``: manifest files, one task each (else one task per shot)."""
    extra = _override_args(overrides or {})
    if chunks:
        task_param = {"name": "Manifest", "type": "PATH", "range": chunks}
        args = ["batch", "--manifest", "{{Task.Param.Manifest}}", "--json",
                "--log-dir", "{{Session.WorkingDirectory}}/logs"]
    else:
        task_param = {"name": "Shot", "type": "PATH", "range": shots}
        args = ["process", "{{Task.Param.Shot}}", "--json"]
    return {
        "specificationVersion": SPEC,
        "name": name,
        "parameterDefinitions": [{"name": "Difface", "type": "STRING", "default": default_difface(),
                                  "description": "The difface executable on the farm node."}],
        "jobEnvironments": [{"name": "DiffaceSchemas", "variables": dict(environment)}],
        "steps": [{
            "name": "Process",
            "parameterSpace": {"taskParameterDefinitions": [task_param]},
            "script": {"actions": {"onRun": {"command": "{{Param.Difface}}", "args": args + extra,
                                             "timeout": int(timeout_s)}}},
        }],
    }


def write_job(out: str | os.PathLike, shots: list[str], *, chunk_size: int | None = None,
              environment: dict[str, str], overrides: dict | None = None) -> Path:
    """Write ``out`` (YAML) and, with ``chunk_size``, one manifest per chunk beside it."""
    import yaml

    if not shots:
        raise DiffaceError("no shots for the job")
    out = Path(out).absolute()
    if out.suffix not in (".yaml", ".yml", ".json"):
        raise DiffaceError(f"{out}: the job template must be a .yaml or .json file")
    shots = [os.path.abspath(s) for s in shots]
    chunks = None
    if chunk_size:
        chunks = []
        for i in range(0, len(shots), chunk_size):
            path = out.with_name(f"{out.stem}.chunk{i // chunk_size:03d}.txt")
            write_text(path, "\n".join(shots[i:i + chunk_size]) + "\n")
            chunks.append(str(path))
    template = job_template(shots, name=f"difface {out.stem}", chunks=chunks, environment=environment,
                            overrides=overrides)
    check_template(template)
    write_text(out, yaml.safe_dump(template, sort_keys=False))
    return out


def check_template(template: dict) -> None:
    """Validate with ``openjd-model`` (the reference implementation of the specification)."""
    try:
        from openjd.model import DecodeValidationError, decode_job_template
    except ImportError:
        return   # openjd-model is optional at run time; the tests always validate
    try:
        decode_job_template(template=template)
    except DecodeValidationError as exc:
        raise DiffaceError(f"generated OpenJD template is invalid: {exc}") from None
