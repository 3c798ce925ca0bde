"""The robot's safety envelope: the widest box its tool may be given, a fact
of the robot kept beside its model, so a simulated and a hardware scenario of
the same arm cannot be given different boxes.

`<model>.envelope.yaml` next to an arm's model file (models/agilex/piper.sdf
-> models/agilex/piper.envelope.yaml) holds the box in the frame the
scenario welds to the world (the arm's base). A scenario's workspace box,
brought into that frame through the base weld, must lie inside it: narrower
on any side is allowed, wider on any side is refused at load, naming the
field. A hardware scenario needs an envelope for each arm; a simulated arm
of a model without one (a test's own model) has nothing to keep to.
"""

import dataclasses
import itertools
from pathlib import Path

import numpy as np
from pydrake.math import RigidTransform

from showharness_drake.config_errors import ConfigError, load_typed
from showharness_drake.embodiment import WorkspaceBox
from showharness_drake.paths import MODELS_DIR

ENVELOPE_SUFFIX = ".envelope.yaml"
MODELS_PACKAGE = "package://showharness_models/"
_TOLERANCE = 1e-9   # m: a box written to the envelope's own figures passes
_AXES = "xyz"


@dataclasses.dataclass
class SafetyEnvelope:
    # The model's frame the box is written in: the one a scenario welds.
    frame: str = ""
    workspace: WorkspaceBox = dataclasses.field(default_factory=WorkspaceBox)

    def validate(self):
        if not self.frame:
            raise ConfigError("envelope.frame", "is required (the model's base frame)")
        lo, hi = np.asarray(self.workspace.min, float), np.asarray(self.workspace.max, float)
        if lo.shape != (3,) or hi.shape != (3,) or np.any(lo >= hi):
            raise ConfigError("envelope.workspace", "needs 3-vectors min below max on every axis")


def envelope_path(model_file: str) -> Path | None:
    """The envelope file beside an arm's model file (a path, or a URL into
    this project's models), whether or not it exists; None for a model
    elsewhere."""
    if model_file.startswith(MODELS_PACKAGE):
        model = MODELS_DIR / model_file[len(MODELS_PACKAGE):]
    elif "://" in model_file:
        return None
    else:
        model = Path(model_file)
    return model.with_name(model.stem + ENVELOPE_SUFFIX)


def check_scenario_envelopes(scenario) -> None:
    """ConfigError naming the first workspace side of any arm that reaches
    past its robot's envelope (or an arm of a hardware scenario that has no
    envelope to keep to)."""
    for i, arm in enumerate(scenario.arms):
        model = next((d.add_model for d in scenario.directives
                      if d.add_model and d.add_model.name == arm.model_instance), None)
        weld = next((d.add_weld for d in scenario.directives
                     if d.add_weld and d.add_weld.child.startswith(arm.model_instance + "::")), None)
        if model is None or weld is None:
            continue   # the station build names what is missing
        where = f"scenario.arms[{i}]"
        path = envelope_path(model.file)
        if path is None or not path.is_file():
            if scenario.is_hardware:
                raise ConfigError(f"{where}.model_instance",
                                  f"the model {model.file} has no safety envelope "
                                  f"({path.name if path else '<model>' + ENVELOPE_SUFFIX} beside "
                                  f"it): a hardware arm keeps to the box its simulation is "
                                  f"checked in, so it needs one")
            continue
        envelope = load_typed(SafetyEnvelope, path, root="envelope")
        frame = weld.child.split("::", 1)[1]
        if weld.parent != "world" or frame != envelope.frame:
            raise ConfigError(f"{where}.model_instance",
                              f"the base weld ({weld.parent} -> {weld.child}) must fix "
                              f"{arm.model_instance}::{envelope.frame} to world: the safety "
                              f"envelope {path.name} is written in that frame")
        X_WB = weld.X_PC.GetDeterministicValue() if weld.X_PC else RigidTransform()
        _check_box(arm.embodiment.workspace, envelope.workspace, X_WB,
                   f"{where}.embodiment.workspace", f"{path.name} beside {model.file}")


def _check_box(box: WorkspaceBox, envelope: WorkspaceBox, X_WB: RigidTransform,
               field: str, source: str) -> None:
    lo, hi = np.asarray(box.min, float), np.asarray(box.max, float)
    corners = [X_WB @ np.array(c) for c in itertools.product(*zip(envelope.min, envelope.max))]
    R = X_WB.rotation().matrix()
    if np.allclose(np.abs(R), np.round(np.abs(R)), atol=1e-9):
        # The base's axes are the world's (up to quarter turns): the envelope
        # is a world box, and each side of the scenario's is held to its own.
        e_lo, e_hi = np.min(corners, axis=0), np.max(corners, axis=0)
        for side, axis in itertools.product(("min", "max"), range(3)):
            value, bound = (lo[axis], e_lo[axis]) if side == "min" else (hi[axis], e_hi[axis])
            if (value < bound - _TOLERANCE) if side == "min" else (value > bound + _TOLERANCE):
                raise ConfigError(
                    f"{field}.{side}[{axis}]",
                    f"{value:g} m takes the tool past the arm's safety envelope "
                    f"({_AXES[axis]} {'>=' if side == 'min' else '<='} {bound:.3f} m with this "
                    f"base weld; {source}): a scenario may narrow the envelope, never widen it")
        return
    X_BW, e_lo, e_hi = X_WB.inverse(), np.asarray(envelope.min), np.asarray(envelope.max)
    for c in itertools.product(*zip(lo, hi)):
        p = X_BW @ np.array(c)
        if np.any(p < e_lo - _TOLERANCE) or np.any(p > e_hi + _TOLERANCE):
            raise ConfigError(field, f"its corner {[float(v) for v in c]} m lies past the arm's safety envelope "
                                     f"(turned with the base weld; {source}): a scenario may "
                                     f"narrow the envelope, never widen it")
