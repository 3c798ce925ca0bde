"""The arm's own collision geometry, alone, to ask whether a joint vector
passes the arm through itself.

The model files filter the whole arm against itself (a collision filter
group: the simulation need not test links that its controllers keep apart),
so neither the station's plant nor the controllers' control plant sees a
self-collision. This model lifts that filter: every pair of the arm's bodies
is a candidate except those joined by a joint and those welded together
(their primitives overlap by construction). Fingers are welded open, as in
the control plant, so its joint vector is the control plant's.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
from pydrake.geometry import CollisionFilterDeclaration, GeometrySet, Role
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.systems.framework import Diagram, DiagramBuilder

from showharness_drake.station.parsing import make_parser

# Kept between any two of the arm's candidate bodies: the primitives are
# rough, and 2 mm keeps the solver's tolerance on the safe side.
SELF_COLLISION_MARGIN = 0.002


@dataclasses.dataclass(frozen=True)
class ArmCollisionModel:
    diagram: Diagram              # the plant and its SceneGraph
    plant: MultibodyPlant         # continuous, the arm alone, fingers welded
    margin: float = SELF_COLLISION_MARGIN

    def closest_pair(self, context, q, within: float) -> tuple[str, str, float] | None:
        """(body, body, distance) of the closest candidate pair nearer than
        `within` at q, or None. `context`: a context of `diagram`."""
        plant_context = self.plant.GetMyMutableContextFromRoot(context)
        self.plant.SetPositions(plant_context, q)
        query = self.plant.get_geometry_query_input_port().Eval(plant_context)
        pairs = query.ComputeSignedDistancePairwiseClosestPoints(within)
        if not pairs:
            return None
        pair = min(pairs, key=lambda p: p.distance)
        inspector = query.inspector()
        names = [self.plant.GetBodyFromFrameId(inspector.GetFrameId(g)).name()
                 for g in (pair.id_A, pair.id_B)]
        return names[0], names[1], float(pair.distance)


def build_arm_collision_model(add_arm, finger_joints) -> ArmCollisionModel:
    """`add_arm(plant)`: adds the arm's model (welded to the world) and
    returns its model instance."""
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    instance = add_arm(plant)
    for name in finger_joints:
        weld_joint(plant, plant.GetJointByName(name, instance), RigidTransform())
    plant.Finalize()
    manager = scene_graph.collision_filter_manager()
    ids = scene_graph.model_inspector().GetAllGeometryIds(Role.kProximity)
    manager.Apply(CollisionFilterDeclaration().AllowWithin(GeometrySet(ids)))

    def assembly(body) -> GeometrySet:  # a body and all welded to it
        return GeometrySet([g for b in plant.GetBodiesWeldedTo(body)
                            for g in plant.GetCollisionGeometriesForBody(b)])
    for index in plant.GetBodyIndices(instance):
        manager.Apply(CollisionFilterDeclaration().ExcludeWithin(assembly(plant.get_body(index))))
    for index in plant.GetJointIndices(instance):
        joint = plant.get_joint(index)
        manager.Apply(CollisionFilterDeclaration().ExcludeBetween(
            assembly(joint.parent_body()), assembly(joint.child_body())))
    return ArmCollisionModel(builder.Build(), plant)


@functools.lru_cache(maxsize=8)
def arm_collision_model(file: str, base_frame: str, X_PC: tuple,
                        finger_joints: tuple) -> ArmCollisionModel:
    """The model of one arm file with its base at X_PC (a flattened 4x4) in
    the world; shared (each user keeps its own context)."""
    def add_arm(plant):
        parser = make_parser(plant)
        (instance,) = parser.AddModels(url=file) if "://" in file else parser.AddModels(file)
        plant.WeldFrames(plant.world_frame(), plant.GetFrameByName(base_frame, instance),
                         RigidTransform(np.reshape(X_PC, (4, 4))))
        return instance
    return build_arm_collision_model(add_arm, finger_joints)


def weld_joint(plant, joint, X_FM: RigidTransform) -> None:
    """Replace a joint (and its actuator) by a weld at the pose X_FM."""
    for index in plant.GetJointActuatorIndices():  # per-instance lists need Finalize
        if plant.get_joint_actuator(index).joint().index() == joint.index():
            plant.RemoveJointActuator(plant.get_joint_actuator(index))
    parent, child = joint.frame_on_parent(), joint.frame_on_child()
    plant.RemoveJoint(joint)
    plant.WeldFrames(parent, child, X_FM)
