"""The path of a unit on the simulated Piper, not only its end: the tool
centre point stays in the workspace box at every plant step while a unit
executes, no joint turns past the embodiment's per-unit bound (no wrist flip),
and an arm that starts outside the box is only brought back
(station/unit_motion.py, interpreter.ground)."""

import copy

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, settings, strategies as st
from pydrake.systems.framework import EventStatus

from showharness_drake.agent.policies import ScriptedPolicy
from showharness_drake.data.episodes import read_episode
from showharness_drake.episode import EpisodeSession
from showharness_drake.scenario import load_scenario
from showharness_drake.tasks import get_task
from showharness_drake.tasks.trial import prepare_trial

# The servos' static error at a setpoint on the box's face is ~0.25 mm.
BOX_SLACK = 1e-3
# While a unit runs the servos lag the ramp (they get no velocity target), and
# the joints lag unequally: a 15 deg tilt that starts on the box's face swings
# the tool centre up to ~2.5 mm off the planned joint line (which keeps 0.5 mm).
LAG_SLACK = 3e-3
# No joint turns further in one unit (embodiment.max_joint_step_deg on piper_sim).
MAX_TURN_DEG = 60.0


@pytest.fixture(scope="module")
def piper():
    scenario = copy.deepcopy(load_scenario("piper_sim"))
    for camera in scenario.cameras:      # the path is under test, not the pictures
        camera.width = camera.height = 32
    return scenario


def trace(scenario, tokens, out):
    """Run `tokens`; (the steps.jsonl rows, [(time, tcp xyz, arm q)] at every plant step)."""
    session = EpisodeSession(prepare_trial(scenario, get_task("block_to_plate")), ScriptedPolicy(tokens), out)
    plant, arm = session.harness.station.plant, scenario.arms[0]
    tcp = plant.GetFrameByName(arm.tcp_frame)
    joints = [plant.GetJointByName(j).position_start() for j in arm.arm_joints]
    log = []

    def record(root):
        context = plant.GetMyContextFromRoot(root)
        log.append((root.get_time(), tcp.CalcPoseInWorld(context).translation().copy(),
                    plant.GetPositions(context)[joints].copy()))
        return EventStatus.Succeeded()

    session.simulator.set_monitor(record)
    with session:
        session.advance()
        session.finish()
    rows = read_episode(out).steps
    return rows, log


def per_unit(rows, log):
    """For each row: its plant steps (tcp positions, joint positions) until the next unit."""
    times = [r["time"] for r in rows] + [np.inf]
    for k, row in enumerate(rows):
        steps = [(p, q) for t, p, q in log if times[k] <= t < times[k + 1]]
        yield row, np.array([p for p, _ in steps]), np.array([q for _, q in steps])


def outside_mm(scenario, P) -> float:
    lo, hi = scenario.arms[0].embodiment.workspace_bounds()
    return 1000 * float(np.max(np.maximum(lo - P, P - hi)))


def assert_path_kept(scenario, rows, log, box_slack=BOX_SLACK):
    for row, P, Q in per_unit(rows, log):
        what = (row["step"], row["token"], row["status"])
        assert outside_mm(scenario, P) <= 1000 * box_slack, (what, outside_mm(scenario, P))
        turn = np.degrees(np.max(np.abs(Q - Q[0]), axis=0))
        assert turn.max() <= MAX_TURN_DEG + 1.0, (what, turn.round(1).tolist())


# Found by a search over random unit sequences: the last unit's IK answered
# with another branch of the arm. Before the path rules, A turned piper_joint4
# 146 deg (and joint6 141 deg) in one 4 cm MV_DOWN; B turned joint6 106 deg
# and carried the tool centre 5.7 mm past the workspace's x min.
REPRODUCING = {
    "A": ["ROTATE_CW", "ROTATE_CW:y", "MV_LEFT@fine", "ROTATE_CW", "MV_RIGHT@coarse",
          "MV_BACK@fine", "ROTATE_CCW:x", "MV_FWD@coarse", "MV_BACK@coarse", "ROTATE_CW:y",
          "MV_BACK@coarse", "MV_FWD@coarse", "MV_DOWN@coarse"],
    "B": ["MV_DOWN@coarse", "MV_DOWN@coarse", "ROTATE_CCW", "MV_RIGHT@coarse", "ROTATE_CW",
          "ROTATE_CW:x", "ROTATE_CW:y", "ROTATE_CW:x", "ROTATE_CW:y", "MV_BACK@coarse",
          "ROTATE_CW:x", "ROTATE_CW:y", "MV_FWD@coarse", "ROTATE_CCW:x", "ROTATE_CCW:x",
          "MV_DOWN@fine"],
}


@pytest.mark.parametrize("case", sorted(REPRODUCING))
def test_a_unit_whose_ik_flips_the_wrist_is_blocked_and_the_path_stays_in_the_box(
        piper, tmp_path, case):
    tokens = REPRODUCING[case]
    rows, log = trace(piper, tokens, tmp_path / "ep")
    assert_path_kept(piper, rows, log)
    last = rows[len(tokens) - 1]
    assert last["status"] == "blocked", last["token"]
    assert last["reason"].startswith("the arm cannot reach it: "), last["reason"]


UNITS = ["MV_FWD", "MV_BACK", "MV_LEFT", "MV_RIGHT", "MV_UP", "MV_DOWN", "ROTATE_CW", "ROTATE_CCW",
         "ROTATE_CW:x", "ROTATE_CCW:x", "ROTATE_CW:y", "ROTATE_CCW:y"]


@settings(max_examples=5, deadline=None, derandomize=True, phases=[Phase.generate],
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.tuples(st.sampled_from(UNITS), st.sampled_from(["fine", "coarse"])),
                min_size=16, max_size=16))
def test_random_units_keep_the_tool_in_the_box_at_every_plant_step(piper, tmp_path_factory, units):
    tokens = [f"{u}@{s}" if u.startswith("MV_") else u for u, s in units]
    rows, log = trace(piper, tokens, tmp_path_factory.mktemp("random") / "ep")
    assert_path_kept(piper, rows, log, box_slack=LAG_SLACK)


def test_an_arm_that_starts_outside_the_box_is_only_driven_back(piper, tmp_path):
    # The box's x min moved past home (x 0.44): the arm starts 60 mm outside.
    # Semantic back is +x on this view, toward the box.
    scenario = copy.deepcopy(piper)
    scenario.arms[0].embodiment.workspace.min[0] = 0.50
    tokens = ["MV_LEFT", "ROTATE_CW", "MV_FWD", "MV_BACK@coarse", "MV_UP", "ROTATE_CW:y",
              "MV_BACK", "MV_LEFT", "ROTATE_CW"]
    rows, log = trace(scenario, tokens, tmp_path / "ep")
    assert [r["status"] for r in rows[:len(tokens)]] == [
        "blocked", "blocked", "blocked", "ok", "blocked", "blocked", "ok", "ok", "ok"]
    assert "x 0.440 m is 60.0 mm below the workspace x min 0.500 m" in rows[0]["reason"]
    assert "x 0.480 m is 20.0 mm below" in rows[4]["reason"]
    # At every plant step: never further out on x than it started, inside on y and z.
    lo, hi = scenario.arms[0].embodiment.workspace_bounds()
    P = np.array([p for _, p, _ in log])
    start_x = rows[0]["ee_pose"][0]
    assert P[:, 0].min() >= start_x - BOX_SLACK
    assert np.all(P[:, 1:] >= lo[1:] - BOX_SLACK) and np.all(P[:, 1:] <= hi[1:] + BOX_SLACK)
    # Back inside from the seventh unit on, and kept there.
    inside_from = rows[7]["time"]
    assert outside_mm(scenario, np.array([p for t, p, _ in log if t >= inside_from])) <= 1000 * BOX_SLACK


# -- the plan itself, on the arm's control plant -----------------------------

@pytest.fixture(scope="module")
def motion(piper):
    from showharness_drake.station.arm_models import make_control_plant
    from showharness_drake.station.unit_motion import UnitMotion
    arm = piper.arms[0]
    return UnitMotion.for_arm(make_control_plant(piper, arm), arm.tcp_frame, arm.home,
                              arm.embodiment), arm


def _turned(X, axis, deg):
    from pydrake.common.eigen_geometry import AngleAxis
    from pydrake.math import RigidTransform, RotationMatrix
    return RigidTransform(RotationMatrix(AngleAxis(np.radians(deg), np.asarray(axis, float)))
                          @ X.rotation(), X.translation())


def test_a_wrist_roll_past_its_limit_is_refused_not_taken_the_long_way_round(motion):
    # Home with joint 6 turned to 110 deg of its 120: a further 30 deg about
    # the tool axis is past the limit; the other way round would be 330 deg.
    plan, arm = motion
    q = np.array(arm.home, float)
    q[5] = np.radians(110.0)
    X = plan.ik.tool_pose(q)
    for deg in (30.0, -30.0):
        r = plan.plan(_turned(X, X.rotation().matrix()[:, 2], deg), q)
        if r.ok:
            assert np.degrees(np.max(np.abs(r.q - q))) <= arm.embodiment.max_joint_step_deg
        else:
            assert "piper_joint6" in r.reason, r.reason
    assert not plan.plan(_turned(X, X.rotation().matrix()[:, 2], 30.0), q).ok
    assert plan.plan(_turned(X, X.rotation().matrix()[:, 2], -30.0), q).ok


def test_every_admitted_joint_line_keeps_the_tool_in_the_box(motion):
    # Tilts and turns that start on the box's faces: the joint line bows out
    # of the box for some; those are refused by their path, the rest keep it
    # at every one of 200 samples.
    plan, arm = motion
    lo, hi = arm.embodiment.workspace_bounds()
    q_home = np.array(arm.home, float)
    X_home = plan.ik.tool_pose(q_home)
    refused_by_path = admitted = 0
    for corner in ([lo[0], 0.0, 0.18], [hi[0] - 0.1, 0.0, lo[2]], [lo[0], hi[1] - 0.1, 0.18]):
        q = plan.ik.solution(type(X_home)(X_home.rotation(), corner), q_home)
        assert q is not None, corner
        X = plan.ik.tool_pose(q)
        for axis in ([1, 0, 0], [0, 1, 0], [0, 0, 1]):
            for deg in (15.0, -15.0, 30.0, -30.0):
                r = plan.plan(_turned(X, axis, deg), q)
                if not r.ok:
                    refused_by_path += r.reason.startswith("path: ")
                    continue
                admitted += 1
                for s in np.linspace(0.0, 1.0, 201):
                    p = plan.ik.tool_pose(q + s * (r.q - q)).translation()
                    assert np.all(p >= lo - 5e-4) and np.all(p <= hi + 5e-4), (corner, axis, deg, s)
    assert admitted >= 10 and refused_by_path >= 1
