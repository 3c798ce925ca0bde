"""Scenario: everything one station needs, as plain dataclasses loaded from YAML.

The shape follows Drake's hardware_sim scenarios (model directives, a plant
config, cameras) and adds what this project needs: the arms, each with its
frames, its embodiment (R_E, steps, limits, hand geometry), its controller (a
tagged union, as hardware_sim's model_drivers) and gripper, and the decision
loop's settle tolerances. Load with `load_scenario(path)`; a broken file gets a
ConfigError naming the field. An arm may be written as its robot's preset
with overrides (`preset: piper`), and a command line's --scenario-text is
laid over the file (scenario_layers.py).
"""


import dataclasses
import math
from pathlib import Path

from pydrake.geometry import RenderEngineVtkParams
from pydrake.multibody.parsing import ModelDirective
from pydrake.multibody.plant import MultibodyPlantConfig
from pydrake.systems.sensors import CameraConfig

from showharness_drake.analysis.criteria import Criteria
from showharness_drake.config_errors import ConfigError, check_range, load_tree
from showharness_drake import video
from showharness_drake.embodiment import EmbodimentSpec
from showharness_drake.paths import resolve_scenario
from showharness_drake.safety_envelope import check_scenario_envelopes
from showharness_drake.scenario_layers import layered_tree
from showharness_drake.station.hardware.config import ArmDriverConfig, CameraDriverConfig

RENDERERS = ("auto", "vtk", "gl")  # see station/renderers.py


# -- arm controllers: one tagged union, `controller: !CartesianImpedance {...}` -------------

@dataclasses.dataclass
class CartesianImpedance:
    """torque = J^T Lambda (K e - D V) + gravity + null space (a torque-controlled arm).

    Gains as natural frequencies of the decoupled task-space error dynamics
    (rad/s) with a damping ratio."""

    translational_frequency: float = 14.0
    rotational_frequency: float = 14.0
    damping_ratio: float = 1.0
    nullspace_stiffness: float = 10.0
    nullspace_damping: float = 2.0

    def check(self, where: str, n_joints: int) -> None:
        """Gains that make sense: positive stiffness, non-negative damping."""
        # Past 100 rad/s the loop is no longer slow against the plant's step.
        for name in ("translational_frequency", "rotational_frequency"):
            check_range(f"{where}.{name}", getattr(self, name), above=0, at_most=100)
        check_range(f"{where}.damping_ratio", self.damping_ratio, above=0, at_most=10)
        for name in ("nullspace_stiffness", "nullspace_damping"):
            check_range(f"{where}.{name}", getattr(self, name), at_least=0)


def _check_joint_gains(controller, where: str, n_joints: int) -> None:
    for field in ("joint_kp", "joint_kd"):
        if len(getattr(controller, field)) != n_joints:
            raise ConfigError(f"{where}.{field}", f"needs one value per arm joint ({n_joints})")


def _check_gain_ranges(controller, where: str) -> None:
    for i, (kp, kd) in enumerate(zip(controller.joint_kp, controller.joint_kd)):
        check_range(f"{where}.joint_kp[{i}]", kp, above=0)
        check_range(f"{where}.joint_kd[{i}]", kd, at_least=0)


@dataclasses.dataclass
class DiffIkJointPd:
    """Drake's differential IK integrator -> a joint PD torque controller with
    gravity compensation (torque-controlled arm)."""

    time_step: float = 0.005
    joint_kp: list[float] = dataclasses.field(default_factory=list)  # one per arm joint
    joint_kd: list[float] = dataclasses.field(default_factory=list)

    def check(self, where: str, n_joints: int) -> None:
        _check_joint_gains(self, where, n_joints)
        check_range(f"{where}.time_step", self.time_step, above=0, at_most=0.1)
        _check_gain_ranges(self, where)


@dataclasses.dataclass
class IkJointTargets:
    """Inverse kinematics once per pose command, joint targets ramped to the
    solution over `move_time` for the plant's own joint PD actuators (a
    position-controlled arm such as the Piper), with gravity feedforward
    from the arm's model (station/controllers/ik_joint_targets.py)."""

    move_time: float = 0.15
    joint_kp: list[float] = dataclasses.field(default_factory=list)  # one per arm joint
    joint_kd: list[float] = dataclasses.field(default_factory=list)
    gravity_feedforward: bool = True

    def check(self, where: str, n_joints: int) -> None:
        _check_joint_gains(self, where, n_joints)
        check_range(f"{where}.move_time", self.move_time, at_least=0, at_most=10)
        _check_gain_ranges(self, where)


# Each type's stack is built by its builder in station/controllers/builders.py.
ArmController = CartesianImpedance | DiffIkJointPd | IkJointTargets
CONTROLLER_NAMES = {CartesianImpedance: "cartesian_impedance", DiffIkJointPd: "diff_ik_joint_pd",
                    IkJointTargets: "ik_joint_targets"}


def controller_name(controller) -> str:
    return CONTROLLER_NAMES[type(controller)]


@dataclasses.dataclass
class GripperConfig:
    """Width servo with a grasp force limit (N, per finger), run as the plant's
    implicit PD actuators on the coupled fingers; gains are on the width."""

    force_limit: float = 40.0
    kp: float = 800.0
    kd: float = 10.0

    def check(self, where: str):  # called by ArmConfig.validate, which knows the path
        # The Franka Hand's continuous grasp force; the Piper's gripper is weaker.
        check_range(f"{where}.force_limit", self.force_limit, above=0, at_most=70)
        check_range(f"{where}.kp", self.kp, above=0)
        check_range(f"{where}.kd", self.kd, at_least=0)


@dataclasses.dataclass
class ArmConfig:
    """One arm: its model instance and frames, the embodiment its interpreter
    grounds units with, its controller and gripper. `name` prefixes its
    station ports (`<name>.ee_pose_command`, ...). Robot facts live here, in
    the scenario file, not as code defaults: the names are required."""

    name: str = ""
    model_instance: str = ""
    tcp_frame: str = ""
    arm_joints: list[str] = dataclasses.field(default_factory=list)
    finger_joints: list[str] = dataclasses.field(default_factory=list)
    # Initial joint positions (rad); the posture a null-space term holds.
    home: list[float] = dataclasses.field(default_factory=list)
    embodiment: EmbodimentSpec = dataclasses.field(default_factory=EmbodimentSpec)
    controller: ArmController = dataclasses.field(default_factory=CartesianImpedance)
    gripper: GripperConfig = dataclasses.field(default_factory=GripperConfig)
    # The cameras this arm's own agent looks at (a two-arm rig: the shared
    # view and its wrist view), reference view first; empty: every camera.
    views: list[str] = dataclasses.field(default_factory=list)
    # A hardware scenario names the arm's driver (station/hardware/config.py);
    # none: the arm is simulated.
    driver: ArmDriverConfig | None = None

    def validate(self):
        where = "arm"   # the loader names the arm's place in the file
        for field in ("name", "model_instance", "tcp_frame"):
            if not getattr(self, field):
                raise ConfigError(f"{where}.{field}", "is required")
        for field in ("arm_joints", "finger_joints"):
            if not getattr(self, field):
                raise ConfigError(f"{where}.{field}", "is required (joint names of the model)")
        if len(self.finger_joints) != 2:
            raise ConfigError(f"{where}.finger_joints", "needs the two finger joints")
        if len(self.home) != len(self.arm_joints):
            raise ConfigError(f"{where}.home",
                              f"has {len(self.home)} values for {len(self.arm_joints)} arm joints")
        self.controller.check(f"{where}.controller", len(self.arm_joints))
        self.gripper.check(f"{where}.gripper")


@dataclasses.dataclass
class DecisionConfig:
    """When a unit counts as settled, and how long it may take at most."""

    check_period: float = 0.02
    position_tolerance: float = 0.001   # m, setpoint vs measured
    rotation_tolerance_deg: float = 0.5
    speed_tolerance: float = 0.01       # m/s of the TCP
    gripper_speed_tolerance: float = 0.005  # m/s of the finger width
    gripper_min_time: float = 0.15      # s before a gripper unit can settle
    # After DONE the scene gets this long to come to rest (a released object
    # may still be falling or rolling) before the task's success is judged.
    done_settle_time: float = 1.0
    move_time_budget: float = 1.5       # s
    gripper_time_budget: float = 1.5    # s
    max_steps: int = 50

    def validate(self):
        # The loop watches the arm once a period: at most twice a second.
        check_range("decision.check_period", self.check_period, above=0, at_most=0.5)
        # Looser than a fine step (2 cm, 15 deg) counts a unit settled before it moved.
        for name, most in (("position_tolerance", 0.02), ("rotation_tolerance_deg", 15),
                           ("speed_tolerance", 0.1), ("gripper_speed_tolerance", 0.1)):
            check_range(f"decision.{name}", getattr(self, name), above=0, at_most=most)
        # A budget shorter than one check would time every unit out unseen; a
        # minute is past any unit's motion, so a stuck arm is noticed.
        for name in ("move_time_budget", "gripper_time_budget"):
            check_range(f"decision.{name}", getattr(self, name), at_least=self.check_period,
                        at_most=60)
        check_range("decision.gripper_min_time", self.gripper_min_time, at_least=0,
                    at_most=self.gripper_time_budget)
        check_range("decision.done_settle_time", self.done_settle_time, at_least=0, at_most=30)
        if self.max_steps <= 0:
            raise ConfigError("decision.max_steps", f"must be positive, got {self.max_steps}")

    def horizon(self, steps: int, done_settle_time: float) -> float:
        """Seconds that `steps` units can take at the most (each its budget and
        the check that sees it out, then DONE's settling): an episode still
        running then is ended, "sim_horizon" in simulation. `steps` is the
        task's cap, which may be past this config's."""
        unit = max(self.move_time_budget, self.gripper_time_budget) + self.check_period
        return (steps + 1) * unit + done_settle_time + 1.0


@dataclasses.dataclass
class SupportSurface:
    """The table top as contact geometry: a rigid half-space on the world body
    whose boundary is the plane z = height (why there and not on the table
    body: docs/architecture.md, "Contact")."""

    height: float = 0.0
    friction: float = 0.7
    hunt_crossley_dissipation: float = 3.0

    def validate(self):
        if not math.isfinite(self.height):
            raise ConfigError("scenario.support_surface.height", f"must be finite, got {self.height}")
        for name in ("friction", "hunt_crossley_dissipation"):
            value = getattr(self, name)
            if not value >= 0:  # NaN fails too
                raise ConfigError(f"scenario.support_surface.{name}", f"must be >= 0, got {value}")


@dataclasses.dataclass
class Scenario:
    directives: list[ModelDirective] = dataclasses.field(default_factory=list)
    # Contact for the table top; null: the models' own collision geometry only
    # (the table model has none).
    support_surface: SupportSurface | None = dataclasses.field(default_factory=SupportSurface)
    plant_config: MultibodyPlantConfig = dataclasses.field(default_factory=MultibodyPlantConfig)
    # One or more arms, each with its embodiment, controller and gripper.
    arms: list[ArmConfig] = dataclasses.field(default_factory=list)
    cameras: list[CameraConfig] = dataclasses.field(default_factory=list)
    # A hardware scenario: the driver of each camera, by camera name.
    camera_drivers: dict[str, CameraDriverConfig] = dataclasses.field(default_factory=dict)
    # The camera whose frame defines forward/left/up for the semantic units.
    reference_view: str = "agentview"
    # Which engine draws the cameras: auto | vtk | gl (see station/renderers.py).
    renderer: str = "auto"
    # Lights and clear colour of the render engine (named "default"), whichever
    # engine draws; the VTK-only settings (shadows, SSAO, ...) bind VTK alone.
    render_engine: RenderEngineVtkParams = dataclasses.field(
        default_factory=RenderEngineVtkParams)
    decision: DecisionConfig = dataclasses.field(default_factory=DecisionConfig)
    # What `showharness analyze` holds this scenario's controllers and
    # workspace to (analysis/criteria.py; each also a flag of the command).
    analysis: Criteria = dataclasses.field(default_factory=Criteria)

    def validate(self):
        check_range("scenario.plant_config.time_step", self.plant_config.time_step, above=0)
        for name in ("penetration_allowance", "stiction_tolerance"):
            check_range(f"scenario.plant_config.{name}", getattr(self.plant_config, name), above=0)
        if not self.cameras:
            raise ConfigError("scenario.cameras", "needs at least one camera (the policy sees "
                                                  "through them and the reference view is one)")
        for i, camera in enumerate(self.cameras):
            _check_camera(camera, f"scenario.cameras[{i}]")
        _check_video_size(self.cameras)
        names = [c.name for c in self.cameras]
        if len(set(names)) != len(names):
            raise ConfigError("scenario.cameras", f"camera names must be unique, got {names}")
        if self.cameras and self.reference_view not in names:
            raise ConfigError("scenario.reference_view",
                              f"{self.reference_view!r} is not one of the cameras {names}")
        if self.renderer not in RENDERERS:
            raise ConfigError("scenario.renderer",
                              f"unknown renderer {self.renderer!r}; choose one of {RENDERERS}")
        if not self.arms:
            raise ConfigError("scenario.arms", "needs at least one arm")
        arm_names = [a.name for a in self.arms]
        if len(set(arm_names)) != len(arm_names):
            raise ConfigError("scenario.arms", f"arm names must be unique, got {arm_names}")
        for arm in self.arms:
            unknown = [v for v in arm.views if v not in names]
            if unknown:
                raise ConfigError(f"scenario.arms.{arm.name}.views",
                                  f"{unknown} are not cameras of this scenario {names}")
        self._check_hardware(names)
        # The robot's envelope bounds every scenario's box, simulated or hardware.
        check_scenario_envelopes(self)

    def _check_hardware(self, camera_names: list[str]) -> None:
        """All real or all simulated: a station is one or the other."""
        if unknown := sorted(set(self.camera_drivers) - set(camera_names)):
            raise ConfigError("scenario.camera_drivers",
                              f"{unknown} are not cameras of this scenario {camera_names}")
        if not self.is_hardware:
            return
        for i, arm in enumerate(self.arms):
            if arm.driver is None:
                raise ConfigError(f"scenario.arms[{i}].driver",
                                  "is required: the other arms or cameras of this scenario have "
                                  "hardware drivers, and a station is all real or all simulated")
        if missing := [c for c in camera_names if c not in self.camera_drivers]:
            raise ConfigError("scenario.camera_drivers",
                              f"cameras {missing} have no driver: a hardware scenario names one "
                              "for every camera")

    @property
    def is_hardware(self) -> bool:
        """Does this scenario run on devices (drivers named) rather than in simulation?"""
        return bool(self.camera_drivers) or any(a.driver is not None for a in self.arms)

    @property
    def arm_names(self) -> list[str]:
        return [a.name for a in self.arms]

    def arm(self, name: str) -> ArmConfig:
        for a in self.arms:
            if a.name == name:
                return a
        raise KeyError(f"no arm {name!r} in this scenario (arms: {self.arm_names})")

    @property
    def embodiment(self) -> EmbodimentSpec:
        """The embodiment of a one-arm scenario (a two-arm rig: name the arm)."""
        if len(self.arms) != 1:
            raise ValueError(f"this scenario has {len(self.arms)} arms {self.arm_names}: "
                             "take the embodiment of one, scenario.arm(name).embodiment")
        return self.arms[0].embodiment

    def with_embodiments(self, **changes) -> "Scenario":
        """A copy whose every arm's embodiment has `changes` applied (validated)."""
        arms = []
        for arm in self.arms:
            embodiment = dataclasses.replace(arm.embodiment, **changes)
            embodiment.validate()
            arms.append(dataclasses.replace(arm, embodiment=embodiment))
        return dataclasses.replace(self, arms=arms)

    def camera(self, name: str) -> CameraConfig:
        for c in self.cameras:
            if c.name == name:
                return c
        raise KeyError(name)


# Largest camera image side (pixels) the station renders: a frame is held per
# view per decision, and the recorder puts the views side by side in a video.
MAX_CAMERA_SIDE = 4096


def _check_camera(camera: CameraConfig, field: str) -> None:
    """What RgbdSensor and the render engine would refuse, refused before the build."""
    for name in ("width", "height"):
        value = getattr(camera, name)
        if not 1 <= value <= MAX_CAMERA_SIDE:
            raise ConfigError(f"{field}.{name}", f"must be 1..{MAX_CAMERA_SIDE} pixels, got {value}")
    focal = camera.focal
    if isinstance(focal, CameraConfig.FovDegrees):
        for name in ("x", "y"):
            if getattr(focal, name) is not None:
                check_range(f"{field}.focal.{name}", getattr(focal, name), above=0, below=180)
        if focal.x is None and focal.y is None:
            raise ConfigError(f"{field}.focal", "!FovDegrees needs x or y")
    else:
        for name in ("x", "y"):
            if getattr(focal, name) is not None:
                check_range(f"{field}.focal.{name}", getattr(focal, name), above=0)
        if focal.x is None and focal.y is None:
            raise ConfigError(f"{field}.focal", "!FocalLength needs x or y")
    for near, far in (("clipping_near", "clipping_far"), ("z_near", "z_far")):
        check_range(f"{field}.{near}", getattr(camera, near), above=0)
        check_range(f"{field}.{far}", getattr(camera, far), above=getattr(camera, near))
    check_range(f"{field}.fps", camera.fps, above=0)


def _check_video_size(cameras: list[CameraConfig]) -> None:
    height = max(c.height for c in cameras)
    width = sum(c.width * height // c.height for c in cameras)
    problem = video.size_problem(width, height)
    if problem:
        raise ConfigError("scenario.cameras", f"the views side by side make a {width}x{height} "
                                              f"video frame; {problem}: make them smaller")


def load_scenario(path: str | Path, override: str = "") -> Scenario:
    """Load a scenario file, or a packaged scenario by name ("franka_sim", "piper_sim"),
    its arms' presets and then `override` (YAML text, --scenario-text) laid in
    (scenario_layers.py)."""
    raw, text = layered_tree(resolve_scenario(path), override)
    return load_tree(Scenario, raw, "scenario", text)


