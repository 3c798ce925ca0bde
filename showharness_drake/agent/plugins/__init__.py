"""The nine harness plugins of the paper's Table 1, one module and one prompt
text file each, all toggled by name. A new plugin is its module and text
file plus one entry in PLUGIN_CLASSES (the hooks it may override: base.py)."""

from showharness_drake.agent.plugins.action_chunking import ActionChunking
from showharness_drake.agent.plugins.action_history import ActionHistory
from showharness_drake.agent.plugins.adaptive_step import AdaptiveStep
from showharness_drake.agent.plugins.failure_recovery import FailureRecovery
from showharness_drake.agent.plugins.multi_view import MultiViewGuidance
from showharness_drake.agent.plugins.proprioception import Proprioception
from showharness_drake.agent.plugins.situated_planning import SituatedPlanning
from showharness_drake.agent.plugins.subtask_planning import SubtaskPlanning
from showharness_drake.agent.plugins.visual_prompt import VisualPrompt

# In the paper's perceive -> reason -> act order.
PLUGIN_CLASSES = {cls.name: cls for cls in (
    MultiViewGuidance, Proprioception, SubtaskPlanning, SituatedPlanning, ActionChunking,
    AdaptiveStep, VisualPrompt, ActionHistory, FailureRecovery)}
PLUGIN_NAMES = tuple(PLUGIN_CLASSES)
# The paper's default: everything on except Situated Planning and Visual Prompt.
DEFAULT_ENABLED = frozenset(PLUGIN_NAMES) - {"situated_planning", "visual_prompt"}


def build_plugins(options) -> dict:
    """The enabled plugins in the registry's order, each built from `options`
    (a VlmOptions); a ValueError names any plugin that does not exist."""
    unknown = set(options.plugins) - set(PLUGIN_CLASSES)
    if unknown:
        raise ValueError(f"unknown plugins {sorted(unknown)}")
    return {name: cls.from_options(options) for name, cls in PLUGIN_CLASSES.items()
            if name in options.plugins}


class UnknownPluginError(ValueError):
    pass


def parse_plugin_list(text: str | None, base=DEFAULT_ENABLED) -> frozenset[str]:
    """'all', 'none', 'default', or a comma list where '-name' removes and
    'name' / '+name' adds, applied to the defaults: e.g. '-action_chunking'."""
    if text is None or text.strip() in ("", "default"):
        return frozenset(base)
    enabled = set(base)
    items = [t.strip() for t in text.split(",") if t.strip()]
    if items and not any(t.startswith(("+", "-")) or t in ("all", "none") for t in items):
        enabled = set()  # a plain list means exactly these
    for item in items:
        if item == "all":
            enabled = set(PLUGIN_NAMES)
            continue
        if item == "none":
            enabled = set()
            continue
        name = item.lstrip("+-")
        if name not in PLUGIN_CLASSES:
            if not name:
                raise UnknownPluginError(f"{item!r} names no plugin; plugins are "
                                         f"{', '.join(PLUGIN_NAMES)}")
            raise UnknownPluginError(
                f"unknown plugin {name!r}; plugins are {', '.join(PLUGIN_NAMES)}")
        if item.startswith("-"):
            enabled.discard(name)
        else:
            enabled.add(name)
    return frozenset(enabled)
