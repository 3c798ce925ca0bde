"""The two-arm drawer task (tasks/drawer.py, models/objects/drawer.sdf): the
articulated model, the success predicate, and one closed-loop episode of the
joint oracle (one arm pulls the drawer open and holds it, the other places)."""

import numpy as np
import pytest
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import Simulator

from showharness_drake.tasks.trial import prepare_trial
from showharness_drake.data.episodes import read_episode, read_metadata
from showharness_drake.episode import run_episode
from showharness_drake.eval.suites import suite_cells
from showharness_drake.paths import MODELS_DIR
from showharness_drake.policy_registry import make_policy
from showharness_drake.scenario import load_scenario
from showharness_drake.tasks import get_task
from showharness_drake.tasks.drawer import CABINET_BODY, DRAWER_BODY, drawer_opening
from showharness_drake.tasks.task_types import HandState, WorldState


def test_the_drawer_slides_out_and_stays_where_it_is_left():
    plant = MultibodyPlant(0.005)
    Parser(plant).AddModels(str(MODELS_DIR / "objects" / "drawer.sdf"))
    plant.Finalize()
    assert plant.num_positions() == 1            # the cabinet is welded: one slide joint
    slide = plant.GetJointByName("slide")
    assert (slide.position_lower_limits()[0], slide.position_upper_limits()[0]) == (0.0, 0.12)
    simulator = Simulator(plant)
    context = plant.GetMyMutableContextFromRoot(simulator.get_mutable_context())
    slide.set_translation(context, 0.05)
    slide.set_translation_rate(context, 0.3)     # a push, then let go
    simulator.AdvanceTo(0.5)
    q = slide.get_translation(context)
    assert 0.05 < q < 0.07 and abs(slide.get_translation_rate(context)) < 1e-3
    drawer = plant.EvalBodyPoseInWorld(context, plant.GetBodyByName("drawer")).translation()
    assert np.allclose(drawer, [0.63 - q, 0.03, 0.01])   # out toward the robots (-x)


def _state(block_xyz, opening, width=0.07, tcp=(0.44, 0.22, 0.18)):
    cabinet = RigidTransform([0.54, 0.03, 0.0])
    drawer = RigidTransform([0.63 - opening, 0.03, 0.01])
    hand = HandState(RigidTransform(list(tcp)), width, 0.07)
    return WorldState(
        poses={"block::block": RigidTransform(list(block_xyz)), DRAWER_BODY: drawer,
               CABINET_BODY: cabinet},
        speeds={"block::block": 0.0, DRAWER_BODY: 0.0, CABINET_BODY: 0.0},
        tcp=hand.tcp, gripper_width=width, gripper_open_width=0.07,
        hands={"left": hand, "right": hand})


@pytest.mark.parametrize("block,opening,width,ok", [
    ((0.50, 0.0, 0.04), 0.10, 0.07, True),       # in the open drawer, hands open and away
    ((0.50, 0.0, 0.04), 0.06, 0.07, False),      # the drawer not open far enough
    ((0.40, 0.0, 0.02), 0.10, 0.07, False),      # on the table in front of it
    ((0.50, 0.0, 0.09), 0.10, 0.07, False),      # held above it
    ((0.50, 0.0, 0.04), 0.10, 0.03, False),      # a hand still closed
])
def test_success_wants_the_block_in_the_open_drawer(block, opening, width, ok):
    state = _state(block, opening, width)
    assert drawer_opening(state) == pytest.approx(opening)
    assert bool(get_task("open_drawer_place").success(state)) is ok


def test_the_drawer_task_is_a_suite_for_the_rig():
    assert [(c.task, c.scenario) for c in suite_cells("bimanual_demo")] == [
        ("open_drawer_place", "agilex_dual_sim")]


@pytest.mark.slow
def test_the_joint_oracle_opens_the_drawer_holds_it_and_places_the_block(tmp_path):
    rig = load_scenario("agilex_dual_sim")
    task = get_task("open_drawer_place")
    result = run_episode(trial := prepare_trial(rig, task), make_policy("oracle", trial), tmp_path / "e")
    assert result.success, result.detail
    rows = read_episode(tmp_path / "e").steps
    left = [r for r in rows if r["arm"] == "left"]
    right = [r for r in rows if r["arm"] == "right"]
    pulls = [r["step"] for r in left if r["reasoning"] == "pull the drawer open"]
    holds = [r["step"] for r in left if r["reasoning"].startswith("hold the drawer open")]
    assert len(pulls) >= 2 and holds and min(holds) > max(pulls)
    # The placing arm waits until the drawer is held open, then works while it is held.
    first_move = min(r["step"] for r in right if r["token"] != "STILL")
    assert first_move == min(holds)
    assert all(r["token"] == "STILL" for r in right if r["step"] < first_move)
    done = min(r["step"] for r in right if r["token"] == "DONE")
    release = min(r["step"] for r in left if r["token"] == "RELEASE")
    assert release > done and set(range(first_move, done + 1)) <= set(holds)
    assert read_metadata(tmp_path / "e")["result"]["final_state"]["bodies"][DRAWER_BODY]["xyz"][0] < 0.55
