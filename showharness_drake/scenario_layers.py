"""Scenario layering: robot presets under a scenario's arms, and a command
line's --scenario-text over the whole.

As Drake's hardware_sim loads a scenario (`yaml_load_typed(..., defaults=)`
over the file, then `--scenario_text` over that), each layer's mapping is laid
over the one below it, key by key; what is typed and checked is the result,
once, so every error names the field where it lands in the scenario
(`scenario.arms[0].embodiment.fine_step`) and every size limit holds.

- An arm item `preset: piper` lays the item over the robot's preset,
  `models/<robot>/<name>.arm.yaml` (or a YAML path, relative to the scenario's
  folder): the arm block of a robot is written once, a scenario gives the
  arm's name, model instance, views, box and driver.
- A mapping merges into the mapping below, key by key; a value that is not a
  mapping (a number, a list) replaces the one below. A tagged mapping
  (`!IkJointTargets {...}`) names a new value and replaces too; an untagged one
  merges into a tagged one (`controller: {move_time: 0.2}`).
- In the override, a list whose items all carry a `name` (arms, cameras)
  merges item by item onto the same-named item below, as hardware_sim's
  name-keyed maps do; an item of a new name is added.
"""

from __future__ import annotations

from pathlib import Path

from pydrake.common.yaml import yaml_dump

from showharness_drake.config_errors import ConfigError, read_tree
from showharness_drake.paths import MODELS_DIR
from showharness_drake.yaml_limits import MAX_NODES, YamlTooLarge, check_yaml_limits

PRESET_SUFFIX = ".arm.yaml"
TAG = "_tag"        # where pydrake's yaml_load keeps a mapping's tag


def layered_tree(source: Path | str, override: str = "",
                 root: str = "scenario") -> tuple[dict, str | None]:
    """The scenario's mapping with its presets and the override laid in, and
    the text to type it from (None: dump the mapping, it is more than one file's)."""
    raw, text = read_tree(source, root)
    base_dir = source.parent if isinstance(source, Path) else Path.cwd()
    layered = _expand_presets(raw, base_dir, root)
    if override.strip():
        try:
            extra, _ = read_tree(override, root)
        except ConfigError as e:   # a field keeps the scenario's name; the whole, the option's
            if e.field != root:
                raise
            raise ConfigError("--scenario-text", str(e)[len(root) + 2:]) from None
        _expand_presets(extra, Path.cwd(), root)
        raw = merge(raw, extra, named_lists=True)
        layered = True
    if not layered:
        return raw, text
    try:
        check_yaml_limits(yaml_dump(raw))
    except YamlTooLarge as e:
        raise ConfigError(root, f"with its presets and override laid in, the scenario "
                                f"{e}") from None
    return raw, None


def preset_path(name, base_dir: Path, field: str) -> Path:
    """A bare name: the packaged robot preset of that name; else a file."""
    if not isinstance(name, str) or not name:
        raise ConfigError(field, f"must name a robot preset or a YAML file, got {name!r}")
    if "/" not in name and not name.endswith((".yaml", ".yml")):
        found = sorted(MODELS_DIR.glob(f"*/{name}{PRESET_SUFFIX}"))
        if found:
            return found[0]
        known = sorted(p.name[:-len(PRESET_SUFFIX)] for p in MODELS_DIR.glob(f"*/*{PRESET_SUFFIX}"))
        raise ConfigError(field, f"no robot preset {name!r}; packaged presets: {', '.join(known)}")
    return base_dir / name


def _expand_presets(raw: dict, base_dir: Path, root: str) -> bool:
    """Lay each arm item that names a preset over it, in place; True if any did."""
    arms = raw.get("arms")
    if not isinstance(arms, list):
        return False
    nodes, cache, expanded = 0, {}, False
    for i, arm in enumerate(arms):
        if not isinstance(arm, dict) or "preset" not in arm:
            continue
        field = f"{root}.arms[{i}].preset"
        path = preset_path(arm.pop("preset"), base_dir, field)
        if path not in cache:
            preset, _ = read_tree(path, field)
            cache[path] = (preset, _count(preset))
        preset, size = cache[path]
        nodes += size     # each copy is work for the checks after: bounded as aliases are
        if nodes > MAX_NODES:
            raise ConfigError(field, f"the presets of this scenario's arms add more than "
                                     f"{MAX_NODES} values")
        arms[i] = merge(preset, arm)
        expanded = True
    return expanded


def merge(base, over, named_lists: bool = False):
    """`over` laid over `base` (neither is changed)."""
    if isinstance(over, dict) and isinstance(base, dict) and TAG not in over:
        merged = dict(base)
        for key, value in over.items():
            merged[key] = merge(base[key], value, named_lists) if key in base else value
        return merged
    if named_lists and _named(over) and _named(base):
        merged = list(base)
        index = {item["name"]: i for i, item in enumerate(base)}
        for item in over:
            if item["name"] in index:
                merged[index[item["name"]]] = merge(base[index[item["name"]]], item, named_lists)
            else:
                merged.append(item)
        return merged
    return over


def _named(value) -> bool:
    return (isinstance(value, list) and bool(value)
            and all(isinstance(item, dict) and isinstance(item.get("name"), str) for item in value))


def _count(tree) -> int:
    pending, total = [tree], 0
    while pending:
        node = pending.pop()
        total += 1
        if isinstance(node, dict):
            pending.extend(node.values())
        elif isinstance(node, list):
            pending.extend(node)
    return total
