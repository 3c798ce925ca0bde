"""Size limits checked on a YAML text before anything loads it.

An alias makes the loaders do the work of a copy of its anchor: the
duplicate-key walk, the typed load and every check after it visit the
expanded tree, so 550 bytes of nested aliases (a "billion laughs") or merge
keys (`<<: [*a, *a]`) are billions of nodes of work, and an alias inside its
own anchor (`&a [*a]`) never ends. Deep nesting exhausts the recursive
composer instead. One pass over the parser's events (linear in the text, no
recursion) measures the tree as if every alias were copied and refuses it
past the limits; the packaged files are far inside them (at most ~550 nodes,
7 levels, 9 kB).
"""

from __future__ import annotations

import yaml

MAX_BYTES = 1 << 20     # 1 MiB
MAX_NODES = 10_000      # scalars and collections, aliases expanded
MAX_DEPTH = 32          # nesting levels, aliases expanded


class YamlTooLarge(ValueError):
    """The text is over one of the limits; the message says which."""


def check_file_size(size: int) -> None:
    if size > MAX_BYTES:
        raise YamlTooLarge(f"is {size} bytes; a configuration file may have at most {MAX_BYTES}")


# libyaml's parser first: it refuses a bomb in milliseconds. Then the pure
# Python one that the loaders use, so what is measured is what they will see
# (a text within the limits costs it no more than the loading after it).
_PARSERS = tuple(dict.fromkeys(
    loader for loader in (getattr(yaml, "CSafeLoader", None), yaml.SafeLoader) if loader))


def check_yaml_limits(text: str) -> None:
    """Raise YamlTooLarge if `text` is over a limit; a syntax error is left to
    the loader, which names its line."""
    check_file_size(len(text.encode("utf-8", "surrogatepass")))
    for parser in _PARSERS:
        _measure(text, parser)


def _measure(text: str, parser) -> None:
    open_nodes: list[list] = []          # [expanded size, expanded height, anchor]
    finished: dict[str, tuple[int, int]] = {}
    total = 0

    def add(size: int, height: int) -> None:
        nonlocal total
        total += size
        if total > MAX_NODES:
            raise YamlTooLarge(f"has more than {MAX_NODES} values once its aliases are expanded "
                               "(an alias counts as a copy of its anchor)")
        if len(open_nodes) + height > MAX_DEPTH:
            raise YamlTooLarge(f"nests deeper than {MAX_DEPTH} levels"
                               + (" once its aliases are expanded" if height > 1 else ""))
        if open_nodes:
            open_nodes[-1][1] = max(open_nodes[-1][1], height + 1)

    try:
        for event in yaml.parse(text, Loader=parser):
            if isinstance(event, yaml.CollectionStartEvent):
                add(1, 1)
                open_nodes.append([total, 1, event.anchor])
            elif isinstance(event, yaml.CollectionEndEvent):
                start, height, anchor = open_nodes.pop()
                if open_nodes:
                    open_nodes[-1][1] = max(open_nodes[-1][1], height + 1)
                if anchor is not None:
                    finished[anchor] = (total - start + 1, height)
            elif isinstance(event, yaml.ScalarEvent):
                add(1, 1)
                if event.anchor is not None:
                    finished[event.anchor] = (1, 1)
            elif isinstance(event, yaml.AliasEvent):
                if event.anchor in finished:
                    add(*finished[event.anchor])
                elif any(node[2] == event.anchor for node in open_nodes):
                    line = event.start_mark.line + 1
                    raise YamlTooLarge(f"holds alias *{event.anchor} (line {line}) inside its own "
                                       "anchor, a tree without end")
                # else an undefined alias: the loader reports it with its line
    except yaml.YAMLError:
        return
