"""YAML configuration loading whose errors name the offending field.

pydrake's yaml_load_typed does the typed loading; when it refuses a file this
module works out which field was at fault, so a user reads
``scenario.embodiment.fine_step: could not convert string to float: 'big'``
instead of a bare conversion error.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from pathlib import Path

import numpy as np
import yaml
from pydrake.common.yaml import yaml_dump, yaml_load, yaml_load_typed

from showharness_drake.yaml_limits import YamlTooLarge, check_file_size, check_yaml_limits


class ConfigError(ValueError):
    """A configuration value is missing, malformed or out of range."""

    def __init__(self, field: str, message: str):
        self.field = field
        super().__init__(f"{field}: {message}")


def load_typed(schema, source: Path | str, root: str):
    """Load `source` (a file path, or YAML text) into the dataclass `schema`.

    Refused, with the field named: unknown fields, values of the wrong type,
    duplicate keys, any float that is NaN or infinite anywhere in the loaded
    tree, and whatever a dataclass's own `validate()` rejects. Before any of
    that, a text over the size limits (yaml_limits: alias bombs, deep nesting,
    huge files) is refused, so every step below does bounded work."""
    raw, text = read_tree(source, root)
    return load_tree(schema, raw, root, text)


def read_tree(source: Path | str, root: str) -> tuple[dict, str]:
    """The checked mapping of a YAML file or text (size limits, syntax,
    duplicate keys, a mapping at the top), untyped, and its text."""
    text = _read_file(source, root) if isinstance(source, Path) else source
    try:
        check_yaml_limits(text)
    except YamlTooLarge as e:
        what = source if isinstance(source, Path) else "the YAML text"
        raise ConfigError(root, f"{what} {e}") from None
    try:
        raw = yaml_load(data=text) if text.strip() else {}
    except Exception as e:  # yaml syntax error: the parser's message has the line
        raise ConfigError(root, f"not valid YAML: {e}") from None
    duplicate = _find_duplicate_key(text, root)
    if duplicate is not None:
        raise ConfigError(*duplicate)
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise ConfigError(root, f"expected a mapping at the top level, got {type(raw).__name__}")
    return raw, text


def load_tree(schema, raw: dict, root: str, text: str | None = None):
    """`raw` (from read_tree, maybe layered) typed as `schema` and checked;
    `text` is its YAML where it is one file's, else it is dumped from `raw`."""
    located = _locate_error(schema, raw, root)
    if located is not None:
        raise ConfigError(*located)
    try:
        value = yaml_load_typed(schema=schema, data=yaml_dump(raw) if text is None else text)
    except Exception as e:
        raise ConfigError(root, str(e)) from None
    _check_finite(value, root)
    _validate(value, root)
    return value


def _read_file(path: Path, root: str) -> str:
    if not path.is_file():
        raise ConfigError(root, f"file not found: {path}")
    try:
        check_file_size(path.stat().st_size)  # before reading it all into memory
        data = path.read_bytes()
    except YamlTooLarge as e:
        raise ConfigError(root, f"{path} {e}") from None
    except OSError as e:
        raise ConfigError(root, f"cannot read {path}: {e.strerror}") from None
    if not data.strip():
        raise ConfigError(root, f"{path} is empty")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise ConfigError(root, f"{path} is not a YAML text file (byte {e.start} is not UTF-8)") from None
    if "\0" in text:
        raise ConfigError(root, f"{path} is not a YAML text file (it holds NUL bytes)")
    return text


def _find_duplicate_key(text: str, root: str) -> tuple[str, str] | None:
    """(field path, message) for the first mapping that names a key twice; the
    YAML loader would silently keep the last one."""
    if not text.strip():
        return None
    try:
        node = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError:
        return None  # yaml_load already accepted it; leave the verdict to it
    pending = [(node, root)]
    while pending:
        node, path = pending.pop()
        if isinstance(node, yaml.MappingNode):
            seen = {}
            for key, value in node.value:
                name = key.value if isinstance(key, yaml.ScalarNode) else None
                if name is not None and name in seen:
                    return (f"{path}.{name}", f"duplicate key (lines {seen[name] + 1} and "
                                              f"{key.start_mark.line + 1}); write it once")
                if name is not None:
                    seen[name] = key.start_mark.line
                pending.append((value, f"{path}.{name}"))
        elif isinstance(node, yaml.SequenceNode):
            pending.extend((item, f"{path}[{i}]") for i, item in enumerate(node.value))
    return None


def _fields_of(value) -> list[str]:
    """Field names of one of our dataclasses or of a pydrake schema struct."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return [f.name for f in dataclasses.fields(value)]
    return [f.name for f in getattr(type(value), "__fields__", ())]


def _check_finite(value, path: str) -> None:
    """Every float in the tree must be finite: range checks compare with `<`,
    and every comparison with NaN is false, so a NaN limit would pass them all
    and then switch the limit off."""
    if isinstance(value, bool) or value is None or isinstance(value, (str, int)):
        return
    if isinstance(value, (float, np.floating)):
        if not math.isfinite(value):
            raise ConfigError(path, f"must be a finite number, got {value}")
    elif isinstance(value, np.ndarray):
        if value.dtype.kind == "f":
            for index, item in np.ndenumerate(value):
                if not math.isfinite(item):
                    where = "".join(f"[{i}]" for i in index)
                    raise ConfigError(f"{path}{where}", f"must be a finite number, got {item}")
    elif isinstance(value, dict):
        for key, item in value.items():
            _check_finite(item, f"{path}.{key}")
    elif isinstance(value, (list, tuple)):
        for i, item in enumerate(value):
            _check_finite(item, f"{path}[{i}]")
    else:
        for name in _fields_of(value):
            _check_finite(getattr(value, name), f"{path}.{name}")


def _locate_error(schema, node, path: str) -> tuple[str, str] | None:
    """Return (field path, message) for the first field that fails to load."""
    if not dataclasses.is_dataclass(schema):
        return None
    if not isinstance(node, dict):
        return path, f"expected a mapping of {schema.__name__} fields, got {node!r}"
    types = typing.get_type_hints(schema)
    fields = {f.name: f for f in dataclasses.fields(schema)}
    unknown = sorted(set(node) - set(types))
    if unknown:
        return path, f"unknown field(s) {unknown}; known fields are {sorted(types)}"
    for key, value in node.items():
        field_type = types[key]
        where = f"{path}.{key}"
        if dataclasses.is_dataclass(field_type):
            found = _locate_error(field_type, value, where)
            if found:
                return found
            continue
        item = _list_item_type(field_type)
        if item is not None and isinstance(value, list):
            for index, element in enumerate(value):
                found = _locate_error(item, element, f"{where}[{index}]")
                if found:
                    return found
            continue
        original = fields[key]
        default = (dataclasses.field(default_factory=original.default_factory)
                   if original.default_factory is not dataclasses.MISSING
                   else dataclasses.field(default=original.default))
        probe = dataclasses.make_dataclass("Probe", [(key, field_type, default)])
        try:
            yaml_load_typed(schema=probe, data=yaml_dump({key: value}))
        except Exception as e:
            return where, str(e)
    return None


def _list_item_type(field_type):
    """The dataclass T of a list[T] field, else None."""
    if typing.get_origin(field_type) is list:
        (item,) = typing.get_args(field_type)
        if dataclasses.is_dataclass(item):
            return item
    return None


def _validate(value, path: str) -> None:
    """Run `validate()` on every dataclass in the tree (yaml_load_typed sets
    attributes after construction, so __post_init__ alone saw only defaults).
    A class names its fields from its own root ("embodiment.fine_step"); the
    error names them from the file's ("scenario.arms[0].embodiment.fine_step")."""
    if dataclasses.is_dataclass(value):
        for f in dataclasses.fields(value):
            _validate(getattr(value, f.name), f"{path}.{f.name}")
        if hasattr(value, "validate"):
            try:
                value.validate()
            except ConfigError as e:
                field = e.field
                if not field.startswith(path.split(".", 1)[0] + "."):
                    _, dot, rest = field.partition(".")
                    field = path + dot + rest
                raise ConfigError(field, str(e)[len(e.field) + 2:]) from None
    elif isinstance(value, dict):
        for k, v in value.items():
            _validate(v, f"{path}.{k}")
    elif isinstance(value, list):
        for i, v in enumerate(value):
            _validate(v, f"{path}[{i}]")


def check_range(field: str, value, *, above=None, at_least=None, below=None, at_most=None) -> None:
    """Raise ConfigError naming `field` unless `value` is a finite number in the
    range; written as `not (value > bound)` so that NaN fails every rule."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ConfigError(field, f"must be a number, got {value!r}") from None
    if not math.isfinite(number):
        raise ConfigError(field, f"must be a finite number, got {value}")
    for bound, holds, words in ((above, lambda b: number > b, "greater than"),
                                (at_least, lambda b: number >= b, "at least"),
                                (below, lambda b: number < b, "less than"),
                                (at_most, lambda b: number <= b, "at most")):
        if bound is not None and not holds(bound):
            raise ConfigError(field, f"must be {words} {bound}, got {value}")
