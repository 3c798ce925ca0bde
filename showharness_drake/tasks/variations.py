"""Environment variations: a named, seeded overlay on a trial.

    default        the scenario and the task's own placement, unchanged
    background     table cover and backdrop in another colour (visual only)
    lighting       other light directions, intensities and tints (visual only)
    viewpoint      the agent-view camera moved by a few cm and degrees (visual only)
    distractors    two extra objects from the catalogue on the table
    shift_s1..s3   objects placed in the core 25 % of the workspace (S@1), the ring
                   out to 60 % (S@2), or the ring out to 90 %, near the boundary (S@3)

The three visual ones change what the cameras see and nothing in the physics
(tested). Besides these environment variations there are interface
conditions, changed through the interpreter alone (Sec. 5.3):

    diagonal_moves composite diagonals (MV_FWD+MV_LEFT) on
    step_2cm       2 cm fine / 4 cm coarse steps: the fine-grained tasks'
                   comparison arm (they play 1 / 2 cm by default)

and one prompt cue, which adds to the instruction (tasks/cues.py):

    target_bbox    the target's bounding box in the agent view

`apply_variation` returns the trial's scenario and placement for any of them
(callers take both as one Trial, tasks/trial.py).
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import os
import tempfile
from pathlib import Path

import numpy as np
from pydrake.common.schema import Rotation, Transform
from pydrake.geometry import LightParameter, Rgba
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.parsing import AddModel, AddWeld, ModelDirective

from showharness_drake.scenario import Scenario
from showharness_drake.tasks.catalogue import OBJECTS
from showharness_drake.tasks.cues import CUE_CONDITIONS
from showharness_drake.tasks.scene import scenario_for_task
from showharness_drake.tasks.task_types import PlacementRegion, TaskSpec

VISUAL_VARIATIONS = ("background", "lighting", "viewpoint")
SHIFT_LEVELS = {"shift_s1": (0.0, 0.5), "shift_s2": (0.5, 0.775), "shift_s3": (0.775, 0.95)}
VARIATIONS = ("default",) + VISUAL_VARIATIONS + ("distractors",) + tuple(SHIFT_LEVELS)
# Conditions that change the embodiment's interface, not the environment;
# like the visual ones they replay the default scenes.
INTERFACE_CONDITIONS = {"diagonal_moves": {"composite_moves": True},
                        "step_2cm": {"fine_step": 0.02, "coarse_step": 0.04}}
CONDITIONS = VARIATIONS + tuple(INTERFACE_CONDITIONS)
SAME_SCENE_CONDITIONS = VISUAL_VARIATIONS + tuple(INTERFACE_CONDITIONS)
# Prompt cues (tasks/cues.py): the instruction gains a cue, the scene is the default's.
CONDITIONS += CUE_CONDITIONS
SAME_SCENE_CONDITIONS += CUE_CONDITIONS
# The reference rectangle for the workspace-shift levels: the reachable table
# area in front of the robot (x, y in metres).
SHIFT_REFERENCE = (np.array([0.30, -0.30]), np.array([0.74, 0.30]))
# Everyday objects only: the capability scenarios' pegs, cups and letters
# would change what a distractor means.
DISTRACTOR_OBJECTS = ("block", "banana", "tennis_ball", "teddy_bear", "carrot", "chess_piece")
PALETTE = ((0.33, 0.52, 0.36), (0.55, 0.56, 0.60), (0.28, 0.38, 0.58), (0.62, 0.44, 0.30),
           (0.82, 0.80, 0.76), (0.20, 0.20, 0.22))


class UnknownVariationError(ValueError):
    pass


def _scenery_file(name: str, text: str) -> str:
    """Write a generated model once, keyed by its content; return a file:// URL."""
    folder = Path(tempfile.gettempdir()) / "showharness_scenery"
    folder.mkdir(exist_ok=True)
    path = folder / f"{name}_{hashlib.sha256(text.encode()).hexdigest()[:12]}.sdf"
    if not path.exists():
        # A private temp file per writer: parallel eval workers may race here.
        fd, tmp = tempfile.mkstemp(dir=folder, suffix=".tmp")
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.replace(tmp, path)
    return f"file://{path}"


def _visual_box_sdf(name: str, size, rgb) -> str:
    """A static, visual-only box: no collision, so physics cannot tell it is there."""
    r, g, b = rgb
    return f"""<?xml version="1.0"?>
<sdf version="1.9"><model name="{name}"><link name="{name}">
  <visual name="visual"><geometry><box><size>{size[0]} {size[1]} {size[2]}</size></box></geometry>
    <material><diffuse>{r:.3f} {g:.3f} {b:.3f} 1</diffuse></material></visual>
</link></model></sdf>
"""


def _add_fixed_visual(scenario: Scenario, name: str, size, rgb, X: RigidTransform) -> Scenario:
    file = _scenery_file(name, _visual_box_sdf(name, size, rgb))
    X_PC = Transform(X)
    directives = list(scenario.directives) + [
        ModelDirective(add_model=AddModel(name=name, file=file)),
        ModelDirective(add_weld=AddWeld(parent="world", child=f"{name}::{name}", X_PC=X_PC))]
    return dataclasses.replace(scenario, directives=directives)


def _background(scenario: Scenario, rng) -> Scenario:
    cover, backdrop = rng.choice(len(PALETTE), size=2, replace=False)
    scenario = _add_fixed_visual(scenario, "table_cover", (1.38, 1.18, 0.001), PALETTE[cover],
                                 RigidTransform([0.4, 0.0, 0.0004]))
    return _add_fixed_visual(scenario, "backdrop", (0.02, 2.4, 1.6), PALETTE[backdrop],
                             RigidTransform([-0.45, 0.0, 0.6]))


def _lighting(scenario: Scenario, rng) -> Scenario:
    lights = []
    for _ in range(2):
        azimuth, elevation = rng.uniform(-np.pi, np.pi), rng.uniform(np.radians(25), np.radians(75))
        direction = -np.array([np.cos(elevation) * np.cos(azimuth),
                               np.cos(elevation) * np.sin(azimuth), np.sin(elevation)])
        tint = np.clip(1.0 + rng.uniform(-0.25, 0.25, 3), 0.6, 1.0)
        lights.append(LightParameter(type="directional", frame="world", direction=direction,
                                     intensity=float(rng.uniform(0.3, 0.9)),
                                     color=Rgba(*tint, 1.0)))
    lights.append(LightParameter(type="directional", frame="camera", direction=[0, 0, 1],
                                 intensity=float(rng.uniform(0.3, 0.8))))
    engine = copy.copy(scenario.render_engine)
    engine.lights = lights
    return dataclasses.replace(scenario, render_engine=engine)


def _viewpoint(scenario: Scenario, rng) -> Scenario:
    cameras = []
    for camera in scenario.cameras:
        camera = copy.deepcopy(camera)
        if camera.name == scenario.reference_view:
            X = camera.X_PB.GetDeterministicValue()
            jitter = RollPitchYaw(*np.radians(rng.uniform(-4.0, 4.0, 3))).ToRotationMatrix()
            camera.X_PB.translation = X.translation() + rng.uniform(-0.05, 0.05, 3)
            camera.X_PB.rotation = Rotation(X.rotation() @ jitter)
        cameras.append(camera)
    return dataclasses.replace(scenario, cameras=cameras)


def _distractors(scenario: Scenario, task: TaskSpec, placement: dict, rng):
    candidates = [OBJECTS[name] for name in DISTRACTOR_OBJECTS if name not in task.models]
    chosen = [candidates[i] for i in rng.choice(len(candidates), size=min(2, len(candidates)),
                                                replace=False)]
    occupied = [(X.translation()[:2], 0.10) for X in placement.values()]
    extra = {}
    lo, hi = SHIFT_REFERENCE
    for obj in chosen:
        for _ in range(200):
            xy = rng.uniform(lo, hi)
            if all(np.linalg.norm(xy - c) >= r + obj.footprint + 0.02 for c, r in occupied):
                break
        else:
            raise RuntimeError("could not place the distractors away from the task objects")
        occupied.append((xy, obj.footprint))
        extra[obj.body] = RigidTransform(RollPitchYaw(0, 0, rng.uniform(-np.pi, np.pi)),
                                         [*xy, obj.half_height - obj.centre[2] + 1e-4])
    directives = list(scenario.directives) + [
        ModelDirective(add_model=AddModel(name=o.name, file=o.file)) for o in chosen]
    return dataclasses.replace(scenario, directives=directives), extra


def with_interface(scenario: Scenario, condition: str) -> Scenario:
    """The scenario with an interface condition's embodiment (unchanged for
    any other condition). The trial carries it to the policy too, so that an
    oracle plays the diagonals the interpreter now grounds."""
    if condition not in INTERFACE_CONDITIONS:
        return scenario
    return scenario.with_embodiments(**INTERFACE_CONDITIONS[condition])


def task_under(task: TaskSpec, condition: str) -> TaskSpec:
    """The task as `condition` plays it: an interface condition's embodiment
    fields laid over the task's own overrides, so that step_2cm undoes a
    fine-grained task's 1 cm step wherever the task fits a scenario (the
    episode's and the policy's alike)."""
    changes = INTERFACE_CONDITIONS.get(condition)
    if not changes:
        return task
    return dataclasses.replace(task, embodiment_overrides={**task.embodiment_overrides, **changes})


def trial_scenario(scenario: Scenario, task: TaskSpec, condition: str) -> Scenario:
    """What every trial of `task` under `condition` shares: the interface
    condition's embodiment, then the task's scene and embodiment overrides.
    A trial (tasks/trial.py) adds its seed's variation and placement."""
    return scenario_for_task(with_interface(scenario, condition), task)


def apply_variation(scenario: Scenario, task: TaskSpec, variation: str,
                    seed: int) -> tuple[Scenario, dict[str, RigidTransform]]:
    """The trial's scenario (with the task's scene) and object placement."""
    if variation not in CONDITIONS:
        raise UnknownVariationError(
            f"unknown condition {variation!r}; choose one of {', '.join(CONDITIONS)}")
    scenario = trial_scenario(scenario, task, variation)
    # The placement always comes from the trial seed alone, so a visual
    # variation shows the very same scene.
    region = None
    if variation in SHIFT_LEVELS:
        inner, outer = SHIFT_LEVELS[variation]
        region = PlacementRegion(*SHIFT_REFERENCE, inner=inner, outer=outer)
    placement = task.sample_placement(np.random.default_rng(seed), region)
    rng = np.random.default_rng([seed, CONDITIONS.index(variation)])
    if variation == "background":
        scenario = _background(scenario, rng)
    elif variation == "lighting":
        scenario = _lighting(scenario, rng)
    elif variation == "viewpoint":
        scenario = _viewpoint(scenario, rng)
    elif variation == "distractors":
        scenario, extra = _distractors(scenario, task, placement, rng)
        placement = {**placement, **extra}
    return scenario, placement
