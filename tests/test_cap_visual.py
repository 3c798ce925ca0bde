"""`cap` with perception=visual: locate(name) is the VLM's locator call on
the agent camera's frame (a loopback OpenAI-format server answers it) plus
that camera's depth at the pixel, deprojected through the camera model. The
render is Drake's own; the locator's answers are scripted from the true
poses, projected the way the target_bbox cue projects them."""

import json
import math

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.sensors import CameraConfig

from fake_providers import FakeOpenAIServer
from showharness_drake.agent.backends.factory import make_backend
from showharness_drake.agent.backends.profiles import BackendProfile
from showharness_drake.agent.cap.policy import CapOptions, CapPolicy
from showharness_drake.agent.cap.visual import (
    CameraModel, CameraModelError, LocateError, VisualLocator)
from showharness_drake.agent.decision import image_to_rgb
from showharness_drake.agent.policy import Observation, Proprioception
from showharness_drake.data.episodes import read_episode
from showharness_drake.station import ports
from showharness_drake.station.sim_station import build_sim_station, with_depth
from showharness_drake.tasks import get_task
from showharness_drake.tasks.cues import box_in_view
from showharness_drake.tasks.trial import prepare_trial

BLOCK_HALF = 0.02            # the block is a 4 cm cube (models/objects/block.sdf)
PLATE_TOP = 0.0122           # the plate's top face above its frame (models/objects/plate.sdf)


def down_camera(**changes) -> CameraConfig:
    """200x100 pixels, focal 100 px, 1 m above the world origin looking straight down."""
    camera = CameraConfig(name="top", width=200, height=100)
    camera.focal = CameraConfig.FocalLength(x=100.0, y=100.0)
    camera.X_PB.translation = [0.0, 0.0, 1.0]
    camera.X_PB.rotation = _rotation(RollPitchYaw(math.pi, 0.0, 0.0))
    for name, value in changes.items():
        setattr(camera, name, value)
    return camera


def _rotation(rpy):
    from pydrake.common.schema import Rotation
    return Rotation(rpy.ToRotationMatrix())


def image_point(scenario, p_W) -> list[int]:
    """The 0..1000 image point of a world point in the reference view, by the cue's projection."""
    x, y, _, _ = box_in_view(scenario, [p_W])
    return [x, y]


def observation(images, depth, step=0) -> Observation:
    X = RigidTransform([0.5, 0.0, 0.3])
    proprio = Proprioception(X, X, 0.08, False, np.zeros(7), np.zeros(6))
    return Observation(step, 0.0, "put the block on the plate", images, proprio, (), None,
                       depth=depth)


def backend_for(server):
    return make_backend(BackendProfile(provider="vllm", base_url=server.base_url, model="m",
                                       api_key_env=None, max_retries=0))


# -- (a) the camera model --------------------------------------------------------------

def test_deprojection_of_a_known_camera():
    model = CameraModel.of(down_camera())
    assert (model.cx, model.cy, model.fx, model.fy) == (99.5, 49.5, 100.0, 100.0)
    # The principal point at 1 m is the world origin under the camera.
    np.testing.assert_allclose(model.deproject(99.5, 49.5, 1.0), [0, 0, 0], atol=1e-12)
    # 10 px right of it (+x of the image is +x of a camera rolled 180 about x) at 0.8 m:
    # 8 cm along world x, 0.2 m above the floor; 20 px down is world -y.
    np.testing.assert_allclose(model.deproject(109.5, 49.5, 0.8), [0.08, 0, 0.2], atol=1e-12)
    np.testing.assert_allclose(model.deproject(99.5, 69.5, 0.5), [0, -0.1, 0.5], atol=1e-12)
    # 0..1000 image points -> the pixel holding them, the cue's scale (u = x / 1000 * width).
    assert model.pixel((500, 500)) == (100, 50) and model.pixel((499.9, 495)) == (99, 49)
    assert model.pixel((0, 0)) == (0, 0) and model.pixel((1000, 1000)) == (199, 99)
    assert model.pixel((252.4, 999)) == (50, 99)


def test_deprojection_inverts_the_cue_projection_of_a_tilted_camera(scenario):
    """The franka agentview (tilted, off the origin): project points as the cue
    does, deproject at their true depth, land within a pixel's footprint."""
    model = CameraModel.of(scenario.camera("agentview"))
    for p_W in ([0.45, -0.2, 0.02], [0.6, 0.15, 0.1], [0.35, 0.0, 0.3]):
        p_C = model.X_WC.inverse() @ np.array(p_W)
        u, v = model.pixel(image_point(scenario, p_W))
        back = model.point_at(u, v, p_C[2])
        # One pixel at ~1 m with focal ~250 px is ~4 mm.
        assert np.linalg.norm(back - p_W) < 0.006, (p_W, back)


def test_the_camera_model_refuses_a_moving_or_unregistered_camera(scenario):
    with pytest.raises(CameraModelError, match="rides on 'panda::panda_hand'"):
        CameraModel.of(scenario.camera("wrist"))
    shifted = down_camera()
    shifted.X_BD.translation = [0.01, 0.0, 0.0]
    with pytest.raises(CameraModelError, match="depth frame X_BD is not its colour frame"):
        CameraModel.of(shifted)


# -- (b) the real render -----------------------------------------------------------------

@pytest.fixture(scope="module")
def rendered():
    """block_to_plate's station with the agentview's depth port, and a context."""
    from showharness_drake.paths import DEFAULT_SCENARIO
    from showharness_drake.scenario import load_scenario
    trial = prepare_trial(load_scenario(DEFAULT_SCENARIO), get_task("block_to_plate"), seed=1)
    station = build_sim_station(with_depth(trial.scenario, ["agentview"]))
    context = station.diagram.CreateDefaultContext()
    station.set_arm_home(context, "franka")
    return trial, station, context


def render(station, context, block: RigidTransform | None = None):
    plant = station.plant
    if block is not None:
        plant.SetFreeBodyPose(station.plant_context(context), plant.GetBodyByName("block"), block)
    images = {name: image_to_rgb(station.diagram.GetOutputPort(ports.camera_port(name))
                                 .Eval(context)) for name in station.camera_names}
    depth = station.diagram.GetOutputPort(ports.camera_port("agentview", "depth_image")) \
        .Eval(context).data[:, :, 0].copy()
    return images, depth


def test_the_camera_model_deprojects_the_rendered_table_flat(rendered):
    """Every table pixel of the agentview's depth, deprojected at its centre,
    lies on the table plane z = 0: the camera model is the renderer's."""
    trial, station, context = rendered
    _, depth = render(station, context)
    model = CameraModel.of(trial.scenario.camera("agentview"))
    points = [model.point_at(u, v, float(depth[v, u]))
              for v in range(130, 256, 5) for u in range(0, 256, 5) if math.isfinite(depth[v, u])]
    table = np.array([p for p in points if abs(p[2]) < 0.01 and abs(p[1]) < 0.55])
    assert len(table) > 300
    # (A few hit other things within a centimetre of the table, the plate's edge.)
    assert np.percentile(np.abs(table[:, 2]), 90) < 1e-4, np.percentile(np.abs(table[:, 2]), 90)


def test_only_the_asked_camera_gets_a_depth_port(rendered):
    trial, station, _ = rendered
    names = {station.diagram.get_output_port(i).get_name()
             for i in range(station.diagram.num_output_ports())}
    assert "agentview.depth_image" in names and "wrist.depth_image" not in names
    assert station.depth_cameras == ["agentview"]
    plain = build_sim_station(trial.scenario)
    assert plain.depth_cameras == [] and not any(
        plain.diagram.get_output_port(i).get_name().endswith("depth_image")
        for i in range(plain.diagram.num_output_ports()))


@pytest.mark.parametrize("xy, yaw", [((0.5374, -0.2079), 15.0), ((0.62, 0.12), -40.0),
                                     ((0.42, 0.05), 0.0)])
def test_locate_finds_the_block_top_in_the_drake_render(rendered, xy, yaw):
    trial, station, context = rendered
    block = RigidTransform(RollPitchYaw(0, 0, math.radians(yaw)), [*xy, BLOCK_HALF + 1e-4])
    images, depth = render(station, context, block)
    top = block.translation() + [0, 0, BLOCK_HALF]     # the visible surface: the top face's centre
    answer = json.dumps({"point": image_point(trial.scenario, top)})
    calls = []
    with FakeOpenAIServer(lambda request: answer) as server:
        locator = VisualLocator(backend_for(server), CameraModel.of(
            trial.scenario.camera("agentview")), max_tokens=256)
        point, seen = locator.locate(observation(images, {"agentview": depth}),
                                     "block", lambda result: None, calls.append)
        sent = server.requests[0].json
    assert np.linalg.norm(np.array(point) - top) < 0.015, (point, top)
    assert abs(point[2] - top[2]) < 0.002, (point, top)     # on the top face: its height
    assert seen["view"] == "agentview" and calls[0]["point"] == [round(v, 4) for v in point]
    # Schema-decoded, with the agentview frame alone.
    assert sent["response_format"]["type"] == "json_schema"
    assert FakeOpenAIServer.request_views(sent) == ["agentview"]
    assert "Find the block in the agentview image" in FakeOpenAIServer.request_text(sent)


def test_the_renderer_gives_a_hole_beyond_the_depth_range(rendered):
    """The top-left corner of the agentview sees the far background: inf, refused."""
    trial, station, context = rendered
    images, depth = render(station, context)
    model = CameraModel.of(trial.scenario.camera("agentview"))
    with FakeOpenAIServer(lambda request: '{"point": [0, 0]}') as server:
        locator = VisualLocator(backend_for(server), model, max_tokens=256)
        with pytest.raises(LocateError, match=r"depth at pixel \(0, 0\) of agentview is a hole "
                                              r"\(inf: beyond the camera's depth range\)"):
            locator.locate(observation(images, {"agentview": depth}), "block",
                           lambda result: None, lambda record: None)


# -- (c) hostile locator answers ------------------------------------------------------

HOSTILE = [
    ("I think it is on the left.", "is not {\"point\": [x, y]}"),
    ('{"where": [10, 20]}', "is not {\"point\": [x, y]}"),
    ('{"point": null}', "did not find it in the top image"),
    ('{"point": [1200, 5]}', "off the top image (0..1000 on each side)"),
    ('{"point": [-1, 500]}', "off the top image"),
    ('{"point": [true, 5]}', "is not [x, y], two finite numbers"),
    ('{"point": ["500", "500"]}', "is not [x, y], two finite numbers"),
    ('{"point": [500, 500, 1]}', "is not [x, y], two finite numbers"),
    ('{"point": [NaN, 500]}', "is not [x, y], two finite numbers"),
    ('{"point": {"x": 5, "y": 5}}', "is not [x, y], two finite numbers"),
    ('{"point": [500, ' + "9" * 400 + "]}", "is not [x, y], two finite numbers"),
    # Pixels of the depth image below hold a hole each (inf, 0, NaN).
    ('{"point": [5, 5]}', "(inf: beyond the camera's depth range)"),
    ('{"point": [25, 5]}', "(0.0: nearer than the camera's depth range)"),
    ('{"point": [45, 5]}', "(nan: no depth)"),
]


def hostile_depth() -> np.ndarray:
    depth = np.full((100, 200), 1.0, np.float32)
    depth[0, 1], depth[0, 5], depth[0, 9] = np.inf, 0.0, np.nan
    return depth


def test_hostile_locator_answers_raise_in_the_program_with_the_reason():
    """Each answer ends its program with a row naming the reason; the policy
    asks for the next program; nothing crashes."""
    program = "b = locate('block')\nmove_to(b[0], b[1], b[2] + 0.1)\ndone()"
    answers = iter(HOSTILE)

    def respond(request):
        if "ROLE: code-as-policy" in FakeOpenAIServer.request_text(request):
            return f"```python\n{program}\n```"
        return next(answers)[0]

    from showharness_drake.paths import DEFAULT_SCENARIO
    from showharness_drake.scenario import load_scenario
    spec = load_scenario(DEFAULT_SCENARIO).embodiment
    images = {"top": np.zeros((100, 200, 3), np.uint8)}
    calls = []
    with FakeOpenAIServer(respond) as server:
        policy = CapPolicy(backend_for(server), spec,
                           CapOptions(perception="visual", max_turns=len(HOSTILE)),
                           ("block::block",), call_log=calls.append,
                           camera=CameraModel.of(down_camera()))
        policy.reset("pick the block", 0)
        rows = [policy.decide(observation(images, {"top": hostile_depth()}, step))
                for step in range(len(HOSTILE))]
    assert not policy.privileged and policy.depth_views == ("top",)
    for row, (answer, why) in zip(rows, HOSTILE):
        assert row.actions[0].token == "STILL" and row.info["cap"]["end"] == "error", row
        assert "locate('block'): " in row.reasoning and why in row.reasoning, (answer, row.reasoning)
        assert why in row.info["cap"]["located"][0]["problem"]
    located = [c for c in calls if c["role"] == "cap_locate"]
    assert len(located) == len(HOSTILE) and all(c["problem"] for c in located)
    assert policy.stats()["model_calls"] == 2 * len(HOSTILE)


def test_a_good_answer_on_the_known_camera_is_the_deprojected_point():
    """The same policy path with a sound answer: the program gets the point."""
    program = "b = locate('block')\nmove_to(b[0], b[1], b[2] + 0.1)\ndone()"

    def respond(request):
        if "ROLE: code-as-policy" in FakeOpenAIServer.request_text(request):
            return f"```python\n{program}\n```"
        return '{"point": [500, 500]}'      # pixel (100, 50), its centre (100.5, 50.5), 0.75 m

    from showharness_drake.paths import DEFAULT_SCENARIO
    from showharness_drake.scenario import load_scenario
    spec = load_scenario(DEFAULT_SCENARIO).embodiment
    depth = np.full((100, 200), 0.75, np.float32)
    with FakeOpenAIServer(respond) as server:
        policy = CapPolicy(backend_for(server), spec, CapOptions(perception="visual"),
                           ("block::block",), camera=CameraModel.of(down_camera()))
        policy.reset("pick the block", 0)
        row = policy.decide(observation({"top": np.zeros((100, 200, 3), np.uint8)},
                                        {"top": depth}))
        prompt = FakeOpenAIServer.request_text(server.requests[0].json)
    located = row.info["cap"]["located"][0]
    # p_C = (1 px * 0.75 m / 100 px, the same, 0.75 m) under the down-looking camera.
    np.testing.assert_allclose(located["point"], [0.0075, -0.0075, 0.25], atol=1e-6)
    assert located["pixel"] == [100, 50] and located["depth"] == 0.75
    assert "that the top camera sees at its middle" in prompt and "OBJECTS: block" in prompt


# -- (d) the closed loop ----------------------------------------------------------------

VISUAL_PROGRAM = """\
b = locate("block")
p = locate("plate")
move_to(b[0], b[1], b[2] + 0.08)
move_to(b[0], b[1], b[2] - 0.015)
grasp()
move_by(0, 0, 0.10)
move_to(p[0], p[1], b[2] + 0.12)
move_to(p[0], p[1], p[2] + 0.035)
release()
move_by(0, 0, 0.08)
done()
"""


@pytest.mark.slow
def test_cap_visual_plays_block_to_plate(scenario, tmp_path):
    from showharness_drake.agent.cap.settings import CapSettings
    from showharness_drake.episode import run_episode
    from showharness_drake.policy_registry import make_policy

    trial = prepare_trial(scenario, get_task("block_to_plate"), seed=1)
    # A perfect locator: the pixel of each object's top face at the trial's start.
    tops = {"block": trial.placement["block::block"].translation() + [0, 0, BLOCK_HALF],
            "plate": trial.placement["plate::plate"].translation() + [0, 0, PLATE_TOP]}

    def respond(request):
        text = FakeOpenAIServer.request_text(request)
        if "ROLE: code-as-policy" in text:
            return f"```python\n{VISUAL_PROGRAM}```"
        name = "block" if "Find the block" in text else "plate"
        return json.dumps({"point": image_point(trial.scenario, tops[name])})

    with FakeOpenAIServer(respond) as server:
        settings = CapSettings(backend="vllm", base_url=server.base_url, model="coder",
                               perception="visual")
        policy = make_policy("cap", trial, settings)
        result = run_episode(trial, policy, tmp_path / "episode")
    assert result.success, result
    steps = read_episode(tmp_path / "episode").steps
    calls = [json.loads(x) for x in (tmp_path / "episode" / "calls.jsonl").read_text().splitlines()]
    located = steps[0]["info"]["cap"]["located"]
    assert [entry["name"] for entry in located] == ["block", "plate"]
    for entry in located:
        assert np.linalg.norm(np.array(entry["point"]) - tops[entry["name"]]) < 0.015, entry
    assert [c["role"] for c in calls] == ["cap", "cap_locate", "cap_locate"]


def test_a_hardware_harness_refuses_a_policy_that_reads_depth(scenario):
    from showharness_drake.agent.policy import Policy
    from showharness_drake.hardware_episode import build_hardware_harness

    class ReadsDepth(Policy):
        name, depth_views = "cap", ("agentview",)

    policy = ReadsDepth()
    with pytest.raises(ValueError, match=r"reads depth from \['agentview'\]; the hardware "
                                         "cameras give colour frames only"):
        build_hardware_harness(scenario, get_task("block_to_plate"), policy, station=None)


BOTH_RENDERERS = """
import dataclasses, json, sys
import numpy as np
from pydrake.math import RigidTransform
from showharness_drake.agent.cap.visual import CameraModel
from showharness_drake.paths import DEFAULT_SCENARIO
from showharness_drake.scenario import load_scenario
from showharness_drake.station.sim_station import build_sim_station, with_depth
from showharness_drake.tasks.cues import box_in_view
top = np.array([0.55, -0.1, 0.04])
out = {}
for renderer in ("gl", "vtk"):     # GL first: VTK then draws through GLX in the same process
    scenario = with_depth(dataclasses.replace(load_scenario(DEFAULT_SCENARIO),
                                              renderer=renderer), ["agentview"])
    station = build_sim_station(scenario)
    context = station.diagram.CreateDefaultContext()
    station.set_arm_home(context, "franka")
    plant = station.plant
    plant.SetFreeBodyPose(station.plant_context(context), plant.GetBodyByName("block"),
                          RigidTransform(top - [0, 0, 0.02]))
    depth = station.diagram.GetOutputPort("agentview.depth_image").Eval(context).data[:, :, 0]
    model = CameraModel.of(scenario.camera("agentview"))
    x, y, _, _ = box_in_view(scenario, [top])
    u, v = model.pixel((x, y))
    out[station.renderer] = [float(c) for c in model.point_at(u, v, float(depth[v, u]))]
json.dump(out, sys.stdout)
"""


@pytest.mark.slow
def test_gl_and_vtk_both_give_the_depth_visual_perception_reads():
    import os
    import subprocess
    import sys
    run = subprocess.run([sys.executable, "-c", BOTH_RENDERERS], capture_output=True, text=True,
                         env={k: v for k, v in os.environ.items() if k != "DISPLAY"}, timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    points = json.loads(run.stdout)
    assert sorted(points) == ["gl", "vtk"]
    for renderer, point in points.items():
        assert np.linalg.norm(np.array(point) - [0.55, -0.1, 0.04]) < 0.015, (renderer, point)
    assert np.linalg.norm(np.subtract(points["gl"], points["vtk"])) < 0.003, points


def test_a_locator_server_failure_is_the_episodes_infrastructure_failure():
    """As on the program call: the model never answered, so the episode ends
    as an infrastructure error (the policy raises it), not the program."""
    from showharness_drake.agent.backends.base import BackendError
    from showharness_drake.paths import DEFAULT_SCENARIO
    from showharness_drake.scenario import load_scenario

    program = "move_by(0, 0, 0.01)\nlocate('block')"
    with FakeOpenAIServer(lambda request: f"```python\n{program}\n```") as server:
        policy = CapPolicy(backend_for(server), load_scenario(DEFAULT_SCENARIO).embodiment,
                           CapOptions(perception="visual"), ("block::block",),
                           camera=CameraModel.of(down_camera()))
        policy.reset("pick the block", 0)
        views = {"top": np.zeros((100, 200, 3), np.uint8)}
        first = policy.decide(observation(views, {"top": hostile_depth()}))
        assert first.actions[0].token == "MV_UP"
        server.fail_next(503)                      # the locator's call, made next decision
        with pytest.raises(BackendError):
            policy.decide(observation(views, {"top": hostile_depth()}, step=1))
    assert isinstance(policy.infrastructure_failure, BackendError)
