"""The two-arm rig's bowl (models/objects/rig_bowl.sdf): an octagonal wall
and point-contact feet in place of the catalogue bowl's 24 wall boxes and
compliant feet. It must still hold what tidy_the_table puts into it."""

import math

import numpy as np
import pytest
from pydrake.geometry import Box, Role
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from showharness_drake.scenario import SupportSurface
from showharness_drake.station.parsing import make_parser
from showharness_drake.station.sim_station import add_support_surface
from showharness_drake.tasks.catalogue import OBJECTS, RECEPTACLES
from showharness_drake.tasks import get_task
from showharness_drake.tasks.dual import BOWL_SPOTS, RIG_BOWL


def rig_bowl_plant(objects=()):
    """A plant with the rig's contact settings: the table's half-space, the
    rig bowl at the origin and `objects` [(name, xyz)] above it."""
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(MultibodyPlantConfig(
        time_step=1 / 150, contact_model="hydroelastic_with_fallback",
        discrete_contact_approximation="lagged"), builder)
    parser = make_parser(plant)
    parser.AddModels(url=RIG_BOWL.file)
    for name, _ in objects:
        parser.AddModels(url=OBJECTS[name].file)
    add_support_surface(plant, SupportSurface(height=0.0, friction=0.7, hunt_crossley_dissipation=3.0))
    plant.Finalize()
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    plant.SetFreeBodyPose(plant_context, plant.GetBodyByName("rig_bowl"), RigidTransform())
    for name, xyz in objects:
        plant.SetFreeBodyPose(plant_context, plant.GetBodyByName(name),
                              RigidTransform(RollPitchYaw(0, 0, 0.3), xyz))
    return diagram, plant, scene_graph, context


def test_the_rig_uses_the_rig_bowl_with_the_catalogue_bowls_geometry():
    task = get_task("tidy_the_table")
    assert {"bowl_left::rig_bowl", "bowl_right::rig_bowl"} <= set(task.bodies)
    assert task.models["bowl_left"].endswith("/rig_bowl.sdf")
    bowl = RECEPTACLES["bowl"]
    assert (RIG_BOWL.surface, RIG_BOWL.rim, RIG_BOWL.radius, RIG_BOWL.footprint) == (
        bowl.surface, bowl.rim, bowl.radius, bowl.footprint)
    assert bowl.model in ("", "bowl")   # the Franka's bowl tasks keep the 24-box bowl


def test_the_octagonal_wall_is_closed_all_round():
    _, plant, scene_graph, context = rig_bowl_plant()
    inspector = scene_graph.model_inspector()
    frame = plant.GetBodyFrameIdOrThrow(plant.GetBodyByName("rig_bowl").index())
    walls = [(inspector.GetPoseInFrame(g).inverse(), inspector.GetShape(g))
             for g in inspector.GetGeometries(frame, Role.kProximity)
             if "wall" in inspector.GetName(g)]
    assert len(walls) == 8 and all(isinstance(shape, Box) for _, shape in walls)

    def in_wall(p):
        return any(np.all(np.abs(X_GB @ p) <= shape.size() / 2 + 1e-9) for X_GB, shape in walls)

    # Every ray out from the centre, at mid-wall height, meets the wall
    # between the inside's radius (0.09 m) and the outer corners.
    z = 0.03
    for deg in np.arange(0.0, 360.0, 0.25):
        a = math.radians(deg)
        assert any(in_wall(np.array([r * math.cos(a), r * math.sin(a), z]))
                   for r in np.arange(0.0900, 0.1050, 0.0005)), f"a gap at {deg} deg"
        # ... and nothing of the wall reaches inside 0.09 m.
        assert not in_wall(np.array([0.0895 * math.cos(a), 0.0895 * math.sin(a), z]))


@pytest.mark.parametrize("names", [("block", "chess_piece"), ("tennis_ball", "letter_h")])
def test_objects_dropped_into_the_rig_bowl_come_to_rest_inside_it(names):
    drops = [(name, (*spot, 0.08)) for name, spot in zip(names, BOWL_SPOTS)]
    diagram, plant, _, context = rig_bowl_plant(drops)
    simulator = Simulator(diagram, context)
    simulator.AdvanceTo(2.0)
    plant_context = plant.GetMyContextFromRoot(context)
    bowl = plant.EvalBodyPoseInWorld(plant_context, plant.GetBodyByName("rig_bowl"))
    assert np.linalg.norm(bowl.translation()[:2]) < 0.005 and abs(bowl.translation()[2]) < 0.001
    for name, _ in drops:
        body = plant.GetBodyByName(name)
        p = plant.EvalBodyPoseInWorld(plant_context, body) @ np.asarray(OBJECTS[name].centre)
        v = plant.EvalBodySpatialVelocityInWorld(plant_context, body).translational()
        assert np.hypot(p[0], p[1]) < RIG_BOWL.radius, name
        assert p[2] - RIG_BOWL.surface < 2 * OBJECTS[name].half_height + 0.01, name
        assert np.linalg.norm(v) < 0.03, name
    # The bowl stands on its three feet, each one point contact on the table.
    results = plant.get_contact_results_output_port().Eval(plant_context)
    bowl_index = plant.GetBodyByName("rig_bowl").index()
    on_table = [results.point_pair_contact_info(i) for i in range(results.num_point_pair_contacts())
                if {results.point_pair_contact_info(i).bodyA_index(),
                    results.point_pair_contact_info(i).bodyB_index()}
                == {bowl_index, plant.world_body().index()}]
    assert len(on_table) == 3
