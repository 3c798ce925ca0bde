"""An object a task sets on the table stays where it was set until something
touches it. The tennis ball's contact mesh (a 128-facet polyhedron) used to
stand on one of its vertices: it balanced for ~2.5 s and then tipped over in a
direction set by rounding, so the same seed gave other oracle episodes on
CPUs where Drake picks another SIMD path (cross_task tennis_ball_to_bowl
seed 1653985148: 40 units and a miss here, 43 and a success with
DRAKE_DISABLE_CPU_FEATURES=AVX2, 42 and a success in the recorded table)."""

from __future__ import annotations

import os
import subprocess
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from pydrake.geometry import Role
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
from pydrake.systems.framework import DiagramBuilder

from showharness_drake.data.episodes import read_episode
from showharness_drake.episode import EpisodeSession
from showharness_drake.paths import DEFAULT_SCENARIO
from showharness_drake.policy_registry import make_policy
from showharness_drake.scenario import load_scenario
from showharness_drake.station.parsing import make_parser
from showharness_drake.tasks.pick_place import CROSS_TASK_OBJECTS
from showharness_drake.tasks.registry import get_task
from showharness_drake.tasks.trial import prepare_trial

ROOT = Path(__file__).resolve().parents[1]


def _surface_facets(mesh):
    """The boundary triangles of a tetrahedral mesh: faces of one tetrahedron only."""
    faces = Counter()
    for e in range(mesh.num_elements()):
        t = [mesh.element(e).vertex(k) for k in range(4)]
        for f in ((t[0], t[1], t[2]), (t[0], t[1], t[3]), (t[0], t[2], t[3]), (t[1], t[2], t[3])):
            faces[tuple(sorted(f))] += 1
    return [f for f, n in faces.items() if n == 1]


def test_tennis_ball_contact_mesh_stands_on_a_facet_with_margin():
    # The mesh Drake builds from the model, in the ball's link frame: its
    # lowest boundary points are a whole level facet, and the centre of mass
    # stands well inside it (not over a vertex, nor over an edge).
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(MultibodyPlantConfig(time_step=0.001), builder)
    make_parser(plant).AddModels(url="package://showharness_models/objects/tennis_ball.sdf")
    plant.Finalize()
    inspector = scene_graph.model_inspector()
    (geometry,) = inspector.GetAllGeometryIds(Role.kProximity)
    mesh = inspector.maybe_get_hydroelastic_mesh(geometry)
    X_link_geometry = inspector.GetPoseInFrame(geometry)
    V = np.array([X_link_geometry.multiply(mesh.vertex(i)) for i in range(mesh.num_vertices())])
    com = plant.GetBodyByName("tennis_ball").default_com()
    facets = _surface_facets(mesh)
    lowest = min(facets, key=lambda f: V[list(f), 2].mean())
    corners = V[list(lowest)]
    assert np.ptp(corners[:, 2]) < 1e-6, f"the lowest facet is not level: corner heights {corners[:, 2]}"
    others = np.setdiff1d(np.arange(len(V)), lowest)
    assert V[others, 2].min() > corners[:, 2].max() + 1e-3, "a vertex reaches as low as the facet"
    foot = np.array([com[0], com[1]])
    for i in range(3):
        a, b = corners[i, :2], corners[(i + 1) % 3, :2]
        edge = b - a
        inside = abs(edge[0] * (foot - a)[1] - edge[1] * (foot - a)[0]) / np.linalg.norm(edge)
        assert inside > 0.004, f"the centre of mass stands {inside * 1000:.2f} mm from an edge"


def _idle_drift(task_name: str, seed: int, seconds: float = 4.0) -> dict[str, float]:
    """Largest horizontal drift (m) of each placed body over `seconds` with
    the arm standing still (only its gripper closes and opens)."""
    scenario = load_scenario(DEFAULT_SCENARIO)
    task = get_task(task_name)
    trial = prepare_trial(scenario, task, seed=seed)
    policy = make_policy("scripted", trial, tokens=["GRASP", "RELEASE"] * 8)
    drift = {}
    with EpisodeSession(trial, policy) as session:
        plant = session.harness.station.plant
        context = plant.GetMyContextFromRoot(session.context)
        bodies = {plant.GetModelInstanceName(plant.get_body(i).model_instance()): plant.get_body(i)
                  for i in plant.GetFloatingBaseBodies()}
        start = {n: plant.EvalBodyPoseInWorld(context, b).multiply(b.default_com()) for n, b in bodies.items()}
        for t in np.arange(0.5, seconds + 1e-9, 0.5):
            session.advance(until=float(t))
            for name, body in bodies.items():
                now = plant.EvalBodyPoseInWorld(context, body).multiply(body.default_com())
                drift[name] = max(drift.get(name, 0.0), float(np.linalg.norm((now - start[name])[:2])))
    return drift


@pytest.mark.slow
@pytest.mark.parametrize("task_name,seed", [("tennis_ball_to_bowl", 1653985148),
                                            ("tennis_ball_to_bowl", 361955306),
                                            ("tennis_ball_to_plate", 237112061)]
                         + [(f"{o}_to_plate", 7) for o in CROSS_TASK_OBJECTS if o != "tennis_ball"])
def test_a_placed_object_stays_put_until_touched(task_name, seed):
    drift = _idle_drift(task_name, seed)
    assert drift, "no free body was placed"
    for name, moved in drift.items():
        assert moved < 0.0005, f"{name} moved {moved * 1000:.1f} mm with nothing touching it"


@pytest.mark.slow
def test_the_oracle_episode_is_the_same_on_another_simd_path(tmp_path):
    # The seed that tipped the ball differently per CPU: the same units with
    # Drake's AVX2/AVX-512 kernels and without them (DRAKE_DISABLE_CPU_FEATURES).
    def units(env_extra: dict, out: Path) -> list[str]:
        env = dict(os.environ, **env_extra)
        subprocess.run([sys.executable, "-m", "showharness_drake.cli", "sim", "--task",
                        "tennis_ball_to_bowl", "--seed", "1653985148", "--policy", "oracle",
                        "--out", str(out)], cwd=ROOT, env=env, capture_output=True)
        return [row["token"] for row in read_episode(out).steps]
    default = units({}, tmp_path / "default")
    portable = units({"DRAKE_DISABLE_CPU_FEATURES": "AVX2"}, tmp_path / "portable")
    assert default == portable
