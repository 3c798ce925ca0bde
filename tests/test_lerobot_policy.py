"""`--policy lerobot:PATH` end to end: a policy process speaking the real
protocol (tests/lerobot_policy_server.py, scripted targets in place of a
trained network's) drives real Drake episodes through the safety
projection; a process that crashes, hangs or answers garbage ends the
episode with its own reason, and is gone afterwards."""

import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw

from showharness_drake.agent.lerobot.policy import LeRobotOptions, LeRobotPolicy
from showharness_drake.data.episodes import read_episode, read_metadata
from showharness_drake.episode import run_episode
from showharness_drake.eval.results import read_results
from showharness_drake.interpreter import (
    STATUS_BLOCKED, STATUS_CLIPPED, STATUS_OK, project_target)
from showharness_drake.policy_registry import make_policy
from showharness_drake.targets import Target
from showharness_drake.tasks import get_task
from showharness_drake.tasks.trial import prepare_trial

SERVER = str(Path(__file__).with_name("lerobot_policy_server.py"))
REPO = Path(__file__).resolve().parents[1]


def checkpoint(tmp_path, **script) -> Path:
    folder = tmp_path / "checkpoint"
    folder.mkdir()
    (folder / "script.json").write_text(json.dumps(script))
    return folder


def play(scenario, tmp_path, steps=20, timeout=3.0, startup=20.0, **script):
    folder = checkpoint(tmp_path, **script)
    trial = prepare_trial(scenario, get_task("block_to_plate"), seed=0)
    options = LeRobotOptions(path=str(folder), python=sys.executable, server=SERVER,
                             max_steps=steps, call_timeout=timeout, startup_timeout=startup)
    policy = make_policy("lerobot", trial, options)
    start = time.monotonic()
    result = run_episode(trial, policy, tmp_path / "episode")
    # Ended with the episode, not left to the policy's collection.
    assert not servers_of(folder), servers_of(folder)
    return result, time.monotonic() - start, folder


def rows(tmp_path):
    return read_episode(tmp_path / "episode").steps


def servers_of(folder: Path) -> list[str]:
    """Live (not zombie) processes started for this checkpoint folder."""
    found = []
    for proc in Path("/proc").iterdir():
        try:
            args = (proc / "cmdline").read_bytes().decode(errors="replace").split("\0")
            state = (proc / "stat").read_text().rsplit(")", 1)[1].split()[0]
        except (OSError, IndexError):
            continue
        if str(folder) in args and any("lerobot_policy_server" in a for a in args) and state != "Z":
            found.append(f"{proc.name} {' '.join(args)}")
    return found


@pytest.mark.slow
@pytest.mark.parametrize("space", ["ee_pose", "ee_delta"])
def test_a_policy_process_drives_a_drake_episode_up_then_to_a_point(scenario, tmp_path, space):
    point = [0.50, 0.10, 0.25]
    result, _, folder = play(scenario, tmp_path, steps=25, space=space,
                             images=["observation.images.agentview"],
                             up=[0, 0, 0.06], up_steps=4, to=point)
    assert result.reason == "step_cap" and result.steps == 25, result
    assert np.allclose(result.final_state["tcp_xyz"], point, atol=0.01), result.final_state
    steps = rows(tmp_path)
    assert [r["token"] for r in steps] == ["TARGET"] * 25
    # One control step each 0.1 s (10 Hz), whatever the tool did.
    assert np.allclose(np.diff([r["time"] for r in steps]), 0.1, atol=1e-6)
    rising = [r["ee_target"][2] for r in steps[:4]]
    assert all(b > a for a, b in zip(rising, rising[1:]))
    assert {r["status"] for r in steps} <= {STATUS_OK, STATUS_CLIPPED}
    assert any(r["status"] == STATUS_CLIPPED and "per-step limit" in r["reason"] for r in steps)
    first = steps[0]
    assert first["info"]["target"]["space"] == space and len(first["info"]["target"]["raw"]) == 7
    assert first["result"]["measured_translation"] is not None
    # What the process was sent: the measured state (pose, width, 7 joints) and the view it asked for.
    got = [json.loads(line) for line in (folder / "received.jsonl").read_text().splitlines()]
    assert len(got) == 25 and len(got[0]["state"]) == 6 + 1 + 7
    assert np.allclose(got[0]["state"][:3], first["ee_pose"][:3])
    assert got[0]["images"] == {"observation.images.agentview": [256, 256, 3]}
    assert got[0]["bytes"] == {"observation.images.agentview": 256 * 256 * 3}
    # The one reader reads the rows back.
    episode = read_episode(tmp_path / "episode")
    assert [s.token for s in episode.records] == ["TARGET"] * 25
    assert episode.records[0].extra == {} and episode.records[0].status in (STATUS_OK, STATUS_CLIPPED)
    assert not servers_of(folder)


@pytest.mark.slow
def test_a_target_outside_the_workspace_is_clipped_into_it(scenario, tmp_path):
    lo, hi = scenario.arms[0].embodiment.workspace_bounds()
    result, _, _ = play(scenario, tmp_path, steps=30, to=[hi[0] + 0.3, 0.0, lo[2] - 0.4])
    steps = rows(tmp_path)
    assert all(r["ee_target"][2] >= lo[2] - 1e-9 and r["ee_target"][0] <= hi[0] + 1e-9
               for r in steps)
    assert all(r["ee_pose_after"][2] >= lo[2] - 0.005 for r in steps)
    late = steps[-1]
    assert late["status"] == STATUS_BLOCKED, late
    assert "clipped to the table floor" in late["reason"] and "workspace x max" in late["reason"]
    assert any(r["status"] == STATUS_CLIPPED for r in steps)
    assert np.allclose(result.final_state["tcp_xyz"][::2], [hi[0], lo[2]], atol=0.01)


FAILURES = [
    ("crash", "closed the connection (exit code 3); its stderr ends: scripted crash"),
    ("hang", "did not answer within 1.5 s"),
    ("garbage", "answered garbage: the header is not JSON"),
    ("bad_action", "answered the action [0.1, 'up'], not 7 numbers"),
    ("error", "the policy process failed: RuntimeError: CUDA out of memory"),
    ("no_connect", "did not connect within 3 s"),
]


@pytest.mark.slow
@pytest.mark.parametrize("how,says", FAILURES, ids=[f[0] for f in FAILURES])
def test_a_failing_policy_process_ends_the_episode_with_its_reason(scenario, tmp_path, how, says):
    result, wall, folder = play(scenario, tmp_path, timeout=1.5, startup=3.0,
                                fail={"at": 3, "how": how})
    assert result.reason == "policy_error" and says in result.detail, result.detail
    assert result.steps == (0 if how == "no_connect" else 2)
    assert wall < 30
    assert not servers_of(folder), servers_of(folder)
    metadata = read_metadata(tmp_path / "episode")
    assert says in metadata["result"]["detail"]


# -- the projection of one target (no process) -------------------------------------------

@pytest.fixture
def spec(scenario):
    return scenario.arms[0].embodiment


def at(x, rpy=(math.pi, 0.0, 0.0)):
    return RigidTransform(RollPitchYaw(rpy), x)


def target(position, rpy=(math.pi, 0.0, 0.0), width=0.04):
    return Target(tuple(position), tuple(rpy), width, period=0.1, raw=(*position, *rpy, width))


def project(spec, setpoint, t, width=0.08, unreachable=None):
    return project_target(spec, setpoint, t, np.array([0.0, 0.0, -1.0]), width,
                          unreachable=unreachable)


def test_each_side_of_the_box_clips_a_target(spec):
    lo, hi = spec.workspace_bounds()
    middle = (lo + hi) / 2
    for axis in range(3):
        for side, bound in (("min", lo), ("max", hi)):
            goal = middle.copy()
            goal[axis] = bound[axis] + (-0.02 if side == "min" else 0.02)
            start = middle.copy()
            start[axis] = bound[axis] + (0.01 if side == "min" else -0.01)
            X, result, _ = project(spec, at(start), target(goal))
            assert result.status == STATUS_CLIPPED, (axis, side, result)
            assert abs(X.translation()[axis] - bound[axis]) < 1e-9
            assert "xyz"[axis] in result.reason and "clipped to the" in result.reason


def test_a_target_in_the_box_is_applied_and_a_far_one_clipped_to_the_step(spec):
    lo, hi = spec.workspace_bounds()
    x = (lo + hi) / 2
    X, result, width = project(spec, at(x), target(x + [0.01, 0.0, 0.0]))
    assert result.status == STATUS_OK and np.allclose(X.translation(), x + [0.01, 0, 0])
    assert width == 0.04 and result.applied_gripper_width == 0.04
    X, result, _ = project(spec, at(x), target(x + [0.0, 0.0, 0.2]))
    assert result.status == STATUS_CLIPPED and "per-step limit" in result.reason
    assert np.isclose(np.linalg.norm(X.translation() - x), spec.max_translation_per_step)


def test_from_outside_the_box_a_target_only_brings_the_hand_back(spec):
    lo, hi = spec.workspace_bounds()
    x = (lo + hi) / 2
    x[0] = hi[0] + 0.03          # started past the x max
    X, result, _ = project(spec, at(x), target(x + [0.05, 0.0, 0.0]))
    assert X.translation()[0] < x[0] and result.status == STATUS_CLIPPED


def test_tilt_non_finite_width_and_reach(spec):
    lo, hi = spec.workspace_bounds()
    x = (lo + hi) / 2
    tilted = (math.pi - math.radians(min(spec.max_tilt_deg + 10, 179)), 0.0, 0.0)
    # Many steps of the per-step turn toward a tilt past the limit: held at the limit.
    X = at(x)
    for _ in range(20):
        X, result, _ = project(spec, X, target(x, rpy=tilted))
    axis = X.rotation().matrix()[:, 2]
    assert np.degrees(np.arccos(np.clip(-axis[2], -1, 1))) <= spec.max_tilt_deg + 1e-6
    assert result.status == STATUS_BLOCKED and "orientation held" in result.reason
    X, result, _ = project(spec, at(x), target([float("nan"), 0.0, 0.3]))
    assert result.status == STATUS_BLOCKED and "not finite" in result.reason
    assert np.allclose(X.translation(), x)
    _, result, width = project(spec, at(x), target(x, width=0.5))
    assert width == spec.gripper_open_width and "gripper width" in result.reason
    X, result, _ = project(spec, at(x), target(x + [0.01, 0, 0]), unreachable=lambda X: "joint 5 limit")
    assert result.status == STATUS_BLOCKED and "cannot reach it: joint 5 limit" in result.reason
    assert np.allclose(X.translation(), x)


def test_a_lerobot_policy_without_a_checkpoint_is_refused(scenario):
    """`lerobot` alone (gumi's or run's policy list) names what is missing, not the folder '.'."""
    from showharness_drake.policy_registry import UnknownPolicyError
    trial = prepare_trial(scenario, get_task("block_to_plate"), seed=0)
    with pytest.raises(UnknownPolicyError, match="name the checkpoint folder"):
        make_policy("lerobot", trial, LeRobotOptions(python=sys.executable))


def test_an_ee_delta_answer_is_taken_from_the_setpoint():
    policy = LeRobotPolicy(LeRobotOptions())
    policy.space, policy.fps = "ee_delta", 5.0
    setpoint = at([0.4, 0.0, 0.3])
    # The turn is a rotation vector in world axes (the export's dr*): 0.1 rad about z.
    t = policy._target([0.01, -0.02, 0.0, 0.0, 0.0, 0.1, 0.03], setpoint, 7)
    assert np.allclose(t.position, [0.41, -0.02, 0.3]) and t.period == 0.2
    turned = RollPitchYaw(t.rpy).ToRotationMatrix() @ setpoint.rotation().inverse()
    assert np.allclose(turned.matrix(), RollPitchYaw(0, 0, 0.1).ToRotationMatrix().matrix())
    assert t.gripper_width == 0.03


def franka_kinematics(scenario):
    from showharness_drake.station.arm_models import tool_pose_function
    return tool_pose_function(scenario, scenario.arms[0])


def test_a_joint_answer_is_the_tool_pose_its_joints_give_and_the_box_still_holds(scenario):
    arm = scenario.arms[0]
    tool_pose = franka_kinematics(scenario)
    policy = LeRobotPolicy(LeRobotOptions(), kinematics=lambda: tool_pose)
    policy.space, policy.fps, policy._tool_pose = "joint", 10.0, tool_pose
    home = np.asarray(arm.home, float)
    X_home = tool_pose(home)
    turned = home + [0.3, 0.1, 0, 0, 0, 0, 0]          # base and shoulder: the tool moves
    t = policy._target([*turned, 0.05], X_home, 7)
    X = tool_pose(turned)
    assert np.allclose(t.position, X.translation()) and t.space == "joint"
    assert np.linalg.norm(X.translation() - X_home.translation()) > 0.05
    assert np.allclose(RollPitchYaw(t.rpy).ToRotationMatrix().matrix(), X.rotation().matrix())
    assert t.raw == (*turned, 0.05) and t.gripper_width == 0.05
    # Joints that put the tool under the table: the projection clips it to the floor.
    spec = arm.embodiment
    lo, _ = spec.workspace_bounds()
    down = home + [0, 1.5, 0, 0.5, 0, 0, 0]
    assert tool_pose(down).translation()[2] < lo[2]
    start = RigidTransform(X_home.rotation(), [X_home.translation()[0], 0.0, lo[2] + 0.01])
    new, result, _ = project_target(spec, start, policy._target([*down, 0.08], start, 7),
                                    np.array([0.0, 0.0, -1.0]), 0.08)
    assert new.translation()[2] >= lo[2] - 1e-9 and "table floor" in result.reason
    with pytest.raises(Exception, match=r"not 8 numbers \(joint: 7 joint positions and the gripper"):
        policy._target([0.0] * 7, X_home, 7)
    nan = policy._target([float("nan")] * 8, X_home, 7)
    _, result, _ = project_target(spec, X_home, nan, np.array([0.0, 0.0, -1.0]), 0.08)
    assert result.status == STATUS_BLOCKED and "not finite" in result.reason


@pytest.mark.slow
def test_a_joint_space_policy_drives_the_tool_where_its_joints_would(scenario, tmp_path):
    home = np.asarray(scenario.arms[0].home, float)
    joints = (home + [0.25, 0.15, 0, 0.2, 0, 0, 0]).tolist()
    goal = franka_kinematics(scenario)(joints).translation()
    result, _, folder = play(scenario, tmp_path, steps=30, space="joint", joints=joints, width=0.05)
    assert result.reason == "step_cap" and result.steps == 30, result
    assert np.allclose(result.final_state["tcp_xyz"], goal, atol=0.01), (result.final_state, goal)
    steps = rows(tmp_path)
    assert steps[0]["info"]["target"]["space"] == "joint"
    assert steps[0]["info"]["target"]["raw"] == [*joints, 0.05]
    assert steps[-1]["gripper_width"] == pytest.approx(0.05, abs=0.002)
    # The process was sent the joint export's state: the 7 joints, then the width.
    got = [json.loads(line) for line in (folder / "received.jsonl").read_text().splitlines()]
    assert len(got[0]["state"]) == 8
    assert np.allclose(got[0]["state"][:7], steps[0]["joint_positions"])
    assert got[0]["state"][7] == pytest.approx(steps[0]["gripper_width"])


# -- the command line --------------------------------------------------------------------

def cli(*args, env=None):
    environment = {k: v for k, v in os.environ.items() if k != "SHOWHARNESS_LEROBOT_PYTHON"}
    environment.update(env or {})
    return subprocess.run([sys.executable, "-m", "showharness_drake.cli", *args],
                          capture_output=True, text=True, env=environment, cwd=REPO, timeout=120)


SIM = ["sim", "--out", "{tmp}/sim"]
EVAL = ["eval", "--suite", "smoke", "--trials", "1", "--out", "{tmp}/ev"]
HAS = {"SHOWHARNESS_LEROBOT_PYTHON": sys.executable}


@pytest.mark.slow   # a command-line start each (~5 s)
@pytest.mark.parametrize("command,args,env,says", [
    (SIM, ["--policy", "lerobot:{ck}"], {}, "name it with --lerobot-python PATH"),
    (EVAL, ["--policy", "lerobot:{ck}"], {}, "name it with --lerobot-python PATH"),
    (SIM, ["--policy", "lerobot:{ck}", "--lerobot-python", "/no/python"], {}, "no such executable"),
    (EVAL, ["--policy", "lerobot:/no/checkpoint"], HAS, "no such checkpoint folder"),
    (SIM, ["--policy", "lerobot:{ck},space=joints"], HAS, "choose one of ee_pose, ee_delta, joint"),
    (SIM, ["--policy", "lerobot:{ck},speed=3"], HAS, "is not one of"),
])
def test_bad_lerobot_options_are_one_error_line(tmp_path, command, args, env, says):
    ck = checkpoint(tmp_path)
    args = [a.format(ck=ck, tmp=tmp_path) for a in command + args]
    done = cli(*args, env=env)
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and says in lines[0], done.stderr
    assert "Traceback" not in done.stderr


@pytest.mark.slow
def test_eval_has_a_lerobot_column(tmp_path):
    ck = checkpoint(tmp_path, to=[0.45, 0.0, 0.3])
    out = tmp_path / "run"
    done = cli("eval", "--suite", "smoke", "--trials", "1", "--stop-on-success", "--out", str(out),
               "--policy", f"lerobot:{ck},server={SERVER},max_steps=6", "--policy", "scripted:DONE",
               "--lerobot-python", sys.executable)
    assert done.returncode == 0, done.stderr
    results = read_results(out / "results.jsonl")
    mine = [r for r in results if r["policy"].startswith("lerobot:")]
    assert len(mine) == 1 and mine[0]["steps"] == 6 and mine[0]["reason"] == "step_cap", mine
    summary = (out / "summary.md").read_text()
    assert "lerobot" in summary and "scripted" in summary


@pytest.mark.slow
def test_ctrl_c_ends_the_policy_process_with_the_episode(tmp_path):
    """SIGINT to the harness alone (not the process group), while it waits on a
    process that will never answer nor notice the socket closing: the harness ends it."""
    import signal
    ck = checkpoint(tmp_path, to=[0.45, 0.0, 0.3], fail={"at": 3, "how": "hang"})
    environment = {k: v for k, v in os.environ.items() if k != "SHOWHARNESS_LEROBOT_PYTHON"}
    log = tmp_path / "sim.log"
    with open(log, "w") as sink:
        sim = subprocess.Popen([sys.executable, "-m", "showharness_drake.cli", "sim", "--out",
                                str(tmp_path / "episode"), "--lerobot-python", sys.executable,
                                "--policy", f"lerobot:{ck},server={SERVER},timeout=600"],
                               cwd=REPO, env=environment, stdout=sink, stderr=subprocess.STDOUT,
                               start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while len((ck / "received.jsonl").read_text().splitlines()
                  if (ck / "received.jsonl").exists() else []) < 3 or not servers_of(ck):
            assert time.monotonic() < deadline and sim.poll() is None, log.read_text()
            time.sleep(0.2)
        sim.send_signal(signal.SIGINT)
        sim.wait(timeout=60)
    finally:
        if sim.poll() is None:
            sim.kill()
    out = log.read_text()
    assert sim.returncode != 0 and "interrupted" in out, out
    assert not servers_of(ck), servers_of(ck)
