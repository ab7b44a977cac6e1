"""Package discovery for the wheel; everything else is in pyproject.toml.

setuptools finds every package and subpackage (data folders included, as namespace packages),
so a new module ships without touching a list. Two folders install under specific names, since
generic top-level names would collide: ``cli/`` as ``difface_cli`` and ``usd_schemas/`` as
``difface_usd_schemas``. pyproject's static ``packages.find`` cannot rename, hence this file.
"""
from setuptools import find_namespace_packages, setup

INSTALLED_AS = {"cli": "difface_cli", "usd_schemas": "difface_usd_schemas"}
ROOTS = ["difface_usd", "hydra_preview", *INSTALLED_AS]


def installed_name(package: str) -> str:
    top, _, rest = package.partition(".")
    return ".".join(part for part in (INSTALLED_AS.get(top, top), rest) if part)


def packages() -> list[str]:
    found = find_namespace_packages(include=[p for root in ROOTS for p in (root, f"{root}.*")],
                                    exclude=["*.__pycache__"])
    return sorted(installed_name(p) for p in found)


setup(packages=packages(), package_dir={name: folder for folder, name in INSTALLED_AS.items()})
