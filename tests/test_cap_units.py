"""How the code-as-policy agent turns primitives into units, driven decision by
decision without the physics: the real interpreter (`ground`, the safety
projection) moves the setpoint, and a loopback OpenAI server answers the
program."""

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw

from fake_providers import FakeOpenAIServer
from showharness_drake.actions import Unit
from showharness_drake.agent.backends.factory import make_backend
from showharness_drake.agent.backends.profiles import BackendProfile
from showharness_drake.agent.cap.policy import CapOptions, CapPolicy, program_of
from showharness_drake.agent.policy import HistoryEntry, Observation, Proprioception
from showharness_drake.interpreter import ground

START = RigidTransform(RollPitchYaw(np.pi, 0.0, 0.0), [0.5, 0.0, 0.3])   # hand pointing down
BLOCK = RigidTransform([0.55, 0.10, 0.02])


def play(spec, program: str, steps: int = 60):
    """Decisions of `cap` playing `program`: (token, step, info, reasoning) per row."""
    with FakeOpenAIServer(lambda request: f"```python\n{program}\n```") as server:
        backend = make_backend(BackendProfile(provider="vllm", base_url=server.base_url,
                                              model="coder", api_key_env=None, max_retries=0))
        policy = CapPolicy(backend, spec, CapOptions(max_turns=1), ("block::block",))
        policy.reset("put the block on the plate", 0)
        setpoint, history, rows = START, [], []
        axis = START.rotation().matrix()[:, 2]
        for step in range(steps):
            proprio = Proprioception(setpoint, setpoint, 0.08, False, np.zeros(7), np.zeros(6))
            obs = Observation(step, 0.0, "put the block on the plate",
                              {"agentview": np.zeros((8, 8, 3), np.uint8)}, proprio,
                              tuple(history), {"block::block": BLOCK, "panda::panda_link0":
                                               RigidTransform()})
            decision = policy.decide(obs)
            action = decision.actions[0]
            rows.append((action.token, decision.step, decision.info.get("cap", {}),
                         decision.reasoning))
            if action.unit in (Unit.DONE, Unit.STILL):
                return rows
            step_size = spec.rotation_step_deg if action.is_rotation else spec.step_for(decision.step)
            setpoint, result = ground(spec, setpoint, action, step_size, axis, seq=step)
            history.append(HistoryEntry(step, action, result))
    return rows


def test_moves_are_units_within_the_step_limit_rising_first_descending_last(scenario):
    spec = scenario.embodiment
    rows = play(spec, "move_to(0.5, 0.2, 0.1)\nmove_by(0.0, 0.0, 0.15)\n"
                      "move_by(0.1, 0.0, 0.12)\ndone()")
    tokens = [t for t, *_ in rows]
    # +y is semantic right on the Franka (R_E), then down; rising: up first, then forward.
    assert tokens == ["MV_RIGHT"] * 4 + ["MV_DOWN"] * 4 + ["MV_UP"] * 3 + \
        ["MV_UP"] * 2 + ["MV_FWD"] * 2 + ["DONE"]
    assert all(0 < step <= spec.max_translation_per_step for t, step, *_ in rows[:-1])
    assert sum(step for t, step, *_ in rows[:4]) == pytest.approx(0.2)
    first = rows[0][2]
    assert first["call"] == {"name": "move_to", "args": [0.5, 0.2, 0.1]}
    assert (first["index"], first["unit"], first["units"]) == (1, 1, 8)   # the whole call


def test_rotate_rounds_to_the_rotation_step_and_refuses_an_unknown_axis(scenario):
    spec = scenario.embodiment
    rows = play(spec, "rotate('z', 40)\nrotate('z', -15)\nrotate('z', 5)\nrotate('q', 30)")
    tokens = [t for t, *_ in rows]
    assert tokens == ["ROTATE_CCW"] * 3 + ["ROTATE_CW"] + ["STILL"]
    assert rows[-1][2]["end"] == "error" and "axis 'q' is not one of x, y, z" in rows[-1][3]


@pytest.mark.parametrize("program, what", [
    ("move_to(0.5, 0.0, 0.3, 1.0)", "move_to() takes 3 arguments, got 4"),
    ("move_by('up', 0, 0)", "move_by() takes finite numbers, got 'up'"),
    ("move_to(0.5, 0.0, float('nan'))", "not finite"),
    ("locate(3)", "locate()'s first argument is a name"),
    ("locate('panda')", "that is no object here; objects: block"),
    ("grasp(1)", "grasp() takes 0 arguments"),
    ("move_by(0.0, 0.0, -0.5)", "blocked: would leave the safe workspace"),
])
def test_a_refused_primitive_raises_in_the_program_and_ends_the_turn(scenario, program, what):
    rows = play(scenario.embodiment, program)
    token, _, info, reasoning = rows[-1]
    assert token == "STILL" and info["end"] == "error" and what in reasoning, reasoning


def test_locate_answers_the_tasks_bodies_and_the_row_shows_it(scenario):
    rows = play(scenario.embodiment, "b = locate('block')\nmove_to(b[0], b[1], b[2] + 0.2)\ndone()")
    assert rows[0][2]["located"] == [{"name": "block", "point": [0.55, 0.1, 0.02]}]
    assert rows[-1][0] == "DONE"


@pytest.mark.parametrize("answer, program", [
    ("```python\ndone()\n```", "done()"),
    ("Plan:\n```py\nx = 1\n```\nthen ```python\ny = 2\n```", "x = 1"),
    ("done()", "done()"),
    ("", ""),
])
def test_the_program_is_the_first_python_block(answer, program):
    assert program_of(answer) == program
