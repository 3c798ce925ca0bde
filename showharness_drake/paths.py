"""Where the packaged data lives: robot and object models, scenarios, backend profiles.

They ship inside the wheel as packages of their own (pyproject.toml maps
models/ onto `showharness_models` and diagrams/ onto `showharness_diagrams`)
and are found through importlib.resources, so they are there from any working
directory and any install mode: a wheel, an sdist, an editable checkout.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from showharness_drake.config_errors import ConfigError

SCENARIO_SUFFIXES = (".yaml", ".yml")


def package_dir(package: str) -> Path:
    """The folder of an installed package on disk. Drake's parser and the
    renderers open model and mesh files by path, so a package must be
    installed as files (every pip install is; a zipped one is not)."""
    root = resources.files(package)
    if not isinstance(root, Path):
        raise RuntimeError(f"package {package!r} is not installed as files on disk "
                           f"({root!r}); install showharness-drake with pip")
    return root


# package.xml in here names the `showharness_models` ROS package, which makes
# package://showharness_models/... URIs resolve (station/parsing.py).
MODELS_DIR = package_dir("showharness_models")
DIAGRAMS_DIR = package_dir("showharness_diagrams")
BACKENDS_DIR = DIAGRAMS_DIR / "backends"
DEFAULT_SCENARIO_NAME = "franka_sim"
DEFAULT_SCENARIO = DIAGRAMS_DIR / f"{DEFAULT_SCENARIO_NAME}.yaml"
# The packaged rig two-arm tasks play on when no scenario is named.
DEFAULT_TWO_ARM_SCENARIO_NAME = "agilex_dual_sim"


def packaged_scenarios() -> list[str]:
    return sorted(p.stem for p in DIAGRAMS_DIR.iterdir() if p.suffix in SCENARIO_SUFFIXES)


def resolve_scenario(name_or_path: str | Path) -> Path:
    """A scenario file: an existing path as given, else a bare name
    (e.g. "piper_sim" or "piper_sim.yaml") of a packaged scenario."""
    path = Path(name_or_path)
    if path.is_file():
        return path
    if path.parent == Path(".") and path.name:
        stem = path.stem if path.suffix in SCENARIO_SUFFIXES else path.name
        packaged = DIAGRAMS_DIR / f"{stem}.yaml"
        if packaged.is_file():
            return packaged
    raise ConfigError("scenario", f"file not found: {name_or_path} (give a path to a YAML "
                                  f"file, or a packaged scenario: {', '.join(packaged_scenarios())})")
