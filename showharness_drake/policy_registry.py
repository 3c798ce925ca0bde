"""One policy registry: name -> typed options -> factory, shared by `sim`,
`eval`, GUMI and the Python API. A new policy is one module plus one
`register(...)` call here.

    policy = make_policy("vlm", trial, VlmSettings(backend="gemini"))   # trial: tasks/trial.py
    spec = parse_policy_text("scripted:MV_UP,DONE")     # eval's NAME[:ARG] form

A factory builds a policy for one arm from its options and a PolicyContext
(the trial's scenario, the task, the seed, the arm). On a rig with several
arms the registry builds a joint policy: the entry's own `joint` factory
where it has one (the oracle coordinates the arms), else one independent
agent per arm (agent/policies/independent.py), each seeing only its arm's
views. The VLM agent has both forms on a two-arm rig: `vlm` plays the
paper's joint form (one call names a unit per arm) unless its settings say
`arms="independent"`; `vlm-independent` always plays one agent per arm, so
the two forms can be columns of one eval table (vlm:PROFILE,
vlm-independent:PROFILE).
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any, Callable

from showharness_drake.actions import parse_action
from showharness_drake.agent.vlm_settings import VlmSettings, make_vlm_policy
from showharness_drake.scenario import Scenario
from showharness_drake.tasks.task_types import TaskSpec

if TYPE_CHECKING:
    from showharness_drake.tasks.trial import Trial


class UnknownPolicyError(ValueError):
    """An unknown policy name, or options a policy cannot take."""


@dataclasses.dataclass(frozen=True)
class PolicyContext:
    scenario: Scenario          # the trial's scenario (tasks/trial.py)
    task: TaskSpec
    seed: int
    arm: str                    # the arm a single-arm policy drives

    @property
    def embodiment(self):
        return self.scenario.arm(self.arm).embodiment


@dataclasses.dataclass(frozen=True)
class OracleOptions:
    fine_only: bool = False        # every move at the fine step (the paper's demonstrations)
    # Recovery demonstrations: the share of goals that get an injected grasp
    # failure (agent/policies/injected_failures.py), drawn from the trial seed.
    failure_rate: float = 0.0


@dataclasses.dataclass(frozen=True)
class ScriptedOptions:
    tokens: tuple[str, ...] = ()   # 'TOKEN', 'TOKEN@coarse', 'TOKEN@0.01'


@dataclasses.dataclass(frozen=True)
class FtOptions:
    model_path: str | None = None  # the --out folder of `showharness train` (or its merged/)
    decoding: str = "score"        # score: every unit exactly | trie: greedy within the units
                                   # | sample: drawn by the scored probabilities
    # The planner's backend, for a run trained with --condition-on (None: none).
    planner: VlmSettings | None = dataclasses.field(default=None, hash=False)


@dataclasses.dataclass(frozen=True)
class PolicyEntry:
    name: str
    summary: str
    factory: Callable[[Any, PolicyContext], Any]
    options: type | None = None                 # the dataclass of its typed options
    # eval's `name:ARG` form -> options (None: the policy takes no argument there)
    from_arg: Callable[[str], Any] | None = None
    # builds one policy for every arm of a rig at once, coordinating them
    joint: Callable[[Any, Scenario, TaskSpec, int], Any] | None = None
    # check(options, scenario, rigs): raises what every trial would, found once
    # before a run (eval); `rigs` are the scenarios of several arms it will meet
    check: Callable[[Any, Scenario, tuple], None] | None = None


POLICIES: dict[str, PolicyEntry] = {}


def register(entry: PolicyEntry) -> PolicyEntry:
    POLICIES[entry.name] = entry
    return entry


def policy_names() -> list[str]:
    return list(POLICIES)


def entry(name: str) -> PolicyEntry:
    try:
        return POLICIES[name]
    except KeyError:
        raise UnknownPolicyError(
            f"unknown policy {name!r}; choose one of {', '.join(POLICIES)}") from None


def default_options(name: str):
    e = entry(name)
    return e.options() if e.options is not None else None


def make_policy(name: str, trial: Trial, options=None, *,
                tokens: list[str] | None = None, vlm: VlmSettings | None = None):
    """The named policy for a prepared trial, with the embodiment it is played
    with. `tokens` / `vlm` are the scripted and vlm options in their
    command-line form."""
    e = entry(name)
    if options is None:
        if tokens is not None and name == "scripted":
            options = ScriptedOptions(tuple(tokens))
        elif vlm is not None and e.options is VlmSettings:
            options = vlm
        else:
            options = default_options(name)
    if e.options is not None and not isinstance(options, e.options):
        raise UnknownPolicyError(f"policy {name!r} takes {e.options.__name__}, "
                                 f"got {type(options).__name__}")
    scenario, task, seed = trial.scenario, trial.task, trial.seed
    if len(scenario.arms) == 1:
        return e.factory(options, PolicyContext(scenario, task, seed, scenario.arms[0].name))
    if e.joint is not None:
        return e.joint(options, scenario, task, seed)
    return independent_arms(e.factory, options, scenario, task, seed)


def independent_arms(factory, options, scenario: Scenario, task: TaskSpec, seed: int):
    """One single-arm policy per arm, each seeing only its arm's views."""
    from showharness_drake.agent.policies.independent import IndependentArms
    return IndependentArms(
        {arm.name: factory(options, PolicyContext(scenario, task, seed, arm.name))
         for arm in scenario.arms},
        views={arm.name: list(arm.views) for arm in scenario.arms if arm.views})


# -- the policies -------------------------------------------------------------------------

def _oracle(options, ctx: PolicyContext):
    from showharness_drake.agent.policies import OraclePolicy
    if not ctx.task.playable:
        raise UnknownPolicyError(f"task {ctx.task.name!r} has no goal an oracle can play")
    if ctx.task.arms is not None:
        raise UnknownPolicyError(f"task {ctx.task.name!r} is for a rig with arms "
                                 f"{list(ctx.task.arms)}, e.g. diagrams/agilex_dual_sim.yaml")
    return OraclePolicy.for_task(ctx.embodiment, ctx.task, fine_only=options.fine_only,
                                 failures=_failure_schedule(options))


def _failure_schedule(options: OracleOptions, salt: int = 0):
    from showharness_drake.agent.policies.injected_failures import FailureSchedule
    if not 0.0 <= options.failure_rate <= 1.0:
        raise UnknownPolicyError(f"oracle failure rate {options.failure_rate} is not between 0 and 1")
    return FailureSchedule(options.failure_rate, salt=salt) if options.failure_rate else None


DEFAULT_RECOVER_RATE = 0.5     # `oracle:recover`: every other pick fails once, then recovers


def _oracle_arg(text: str) -> OracleOptions:
    """eval's `oracle`, `oracle:fine`, `oracle:recover[=RATE]`, or both
    (`oracle:fine,recover=0.3`)."""
    options = OracleOptions()
    for word in filter(None, (w.strip() for w in text.split(","))):
        name, eq, value = word.partition("=")
        if name == "fine" and not eq:
            options = dataclasses.replace(options, fine_only=True)
        elif name == "recover":
            try:
                rate = float(value) if eq else DEFAULT_RECOVER_RATE
            except ValueError:
                rate = -1.0
            if not 0.0 < rate <= 1.0:
                raise UnknownPolicyError(f"oracle:{text}: recover=RATE takes a failure rate "
                                         f"above 0 and at most 1, got {value!r}")
            options = dataclasses.replace(options, failure_rate=rate)
        else:
            raise UnknownPolicyError(f"oracle:{text}: the oracle takes fine (every move at the "
                                     "fine step) and recover[=RATE] (injected grasp failures, "
                                     "recovered), e.g. oracle:fine,recover=0.5")
    return options


def _joint_oracle(options, scenario: Scenario, task: TaskSpec, seed: int):
    from showharness_drake.agent.policies.joint_oracle import JointOracle
    if options.fine_only:
        raise UnknownPolicyError("oracle:fine is for one arm; the oracle of a rig of several "
                                 "arms plays coarse and fine steps")
    if not task.playable:
        raise UnknownPolicyError(f"task {task.name!r} has no goal an oracle can play")
    try:
        return JointOracle.for_task({a.name: a.embodiment for a in scenario.arms}, task,
                                    failures=lambda salt: _failure_schedule(options, salt))
    except ValueError as e:
        raise UnknownPolicyError(str(e)) from None


def _scripted(options: ScriptedOptions, ctx: PolicyContext):
    from showharness_drake.agent.policies import ScriptedPolicy
    if not options.tokens:
        raise UnknownPolicyError("the scripted policy needs tokens, e.g. --tokens MV_FWD GRASP "
                                 "(eval: scripted:MV_FWD,GRASP)")
    return ScriptedPolicy(list(options.tokens))


def _scripted_arg(text: str) -> ScriptedOptions:
    tokens = tuple(t.strip() for t in text.split(",") if t.strip())
    if not tokens:
        raise UnknownPolicyError("name the units, e.g. scripted:MV_UP,DONE")
    return ScriptedOptions(tokens)


def _scripted_check(options: ScriptedOptions, scenario: Scenario, rigs: tuple) -> None:
    for token in options.tokens:
        text, _, step = token.partition("@")
        parse_action(text)
        if step:
            for arm in scenario.arms:
                arm.embodiment.step_for(step)


def _random(options, ctx: PolicyContext):
    from showharness_drake.agent.policies import RandomPolicy
    return RandomPolicy(ctx.seed)


def _vlm(options: VlmSettings, ctx: PolicyContext):
    if ctx.task.needs_rotation and not options.rotation:
        options = dataclasses.replace(options, rotation=True)
    return make_vlm_policy(options, ctx.embodiment, ctx.scenario.reference_view)


def _vlm_rig(options: VlmSettings, scenario: Scenario, task: TaskSpec, seed: int):
    """`vlm` on a rig of several arms: the joint form, or one agent per arm."""
    from showharness_drake.agent.vlm_settings import make_joint_vlm_policy
    check_vlm_rig("vlm", options, scenario)
    if options.arms == "independent":
        return independent_arms(_vlm, options, scenario, task, seed)
    if task.needs_rotation and not options.rotation:
        options = dataclasses.replace(options, rotation=True)
    return make_joint_vlm_policy(options, scenario)


def check_vlm_rig(name: str, options: VlmSettings, scenario: Scenario) -> None:
    """What the VLM entry `name` would refuse of these settings on a rig of
    several arms, found without a backend (no key needed)."""
    from showharness_drake.agent.vlm_settings import ARMS_FORMS, joint_vlm_options
    if options.arms not in ARMS_FORMS:
        raise UnknownPolicyError(f"arms: {options.arms!r} is not one of {', '.join(ARMS_FORMS)}")
    if entry(name).joint is not None and options.arms == "joint":
        joint_vlm_options(options, scenario)


def _vlm_check(name: str):
    """The VLM entry `name`'s check: its settings make a policy (no call made)
    and suit each rig."""
    def check(options: VlmSettings, scenario: Scenario, rigs: tuple) -> None:
        make_vlm_policy(options, scenario.arms[0].embodiment)
        for rig in rigs:
            check_vlm_rig(name, options, rig)
    return check


def _vlm_arg(arms: str):
    """eval's `vlm:PROFILE` / `vlm-independent:PROFILE` form."""
    return lambda profile: VlmSettings(backend=profile or VlmSettings.backend, arms=arms)


def _ft(options: FtOptions, ctx: PolicyContext):
    from showharness_drake.train.policy import make_ft_policy   # torch loads only when asked for
    return make_ft_policy(options.model_path, options.decoding, options.planner)


def _ft_check(options: FtOptions, scenario: Scenario, rigs: tuple) -> None:
    from showharness_drake.train.policy import FtModelError, read_ft_config   # without torch
    condition = read_ft_config(options.model_path).get("condition_on", "none")
    if condition == "none":
        return
    if options.planner is None:
        raise FtModelError(f"{options.model_path} was trained with --condition-on {condition}: "
                           "its P_min line comes from a planner; name the planner's profile "
                           f"in the column: ft:{options.model_path},planner=PROFILE")
    from showharness_drake.agent.vlm_settings import _backend   # a bad profile or key, found once
    _backend(options.planner)


def _ft_arg(text: str) -> FtOptions:
    """eval's `ft:RUN[,planner=PROFILE]`: the planner of a run trained with
    --condition-on, as sim's --backend names it."""
    path, comma, last = text.rpartition(",")
    name, eq, profile = last.partition("=")
    if not comma or not eq:          # no option (a comma of the path stays the path's)
        path, profile = text, None
    elif name.strip() != "planner" or not profile.strip():
        raise UnknownPolicyError(f"ft:{text}: after the run folder comes planner=PROFILE "
                                 f"(e.g. ft:runs/ft/qwen2b,planner=gemini); got {last!r}")
    if not path:
        raise UnknownPolicyError("name the run folder, e.g. ft:runs/ft/qwen2b")
    return FtOptions(path, planner=None if profile is None else VlmSettings(backend=profile.strip()))


register(PolicyEntry("oracle", "privileged scripted expert: shortest unit sequences from ground truth",
                     _oracle, options=OracleOptions, from_arg=_oracle_arg, joint=_joint_oracle))
register(PolicyEntry("scripted", "a fixed token list, then DONE", _scripted,
                     options=ScriptedOptions, from_arg=_scripted_arg, check=_scripted_check))
register(PolicyEntry("random", "uniform over the motion and gripper units (seeded)", _random))
register(PolicyEntry("vlm", "a frontier VLM through its HTTP API (zero-shot harness); "
                     "two arms: one joint call per decision", _vlm, options=VlmSettings,
                     from_arg=_vlm_arg("joint"), joint=_vlm_rig, check=_vlm_check("vlm")))
register(PolicyEntry("vlm-independent", "the zero-shot VLM agent, one independent agent per arm "
                     "(on one arm: the same as vlm)", _vlm, options=VlmSettings,
                     from_arg=_vlm_arg("independent"), check=_vlm_check("vlm-independent")))
register(PolicyEntry("ft", "a small VLM fine-tuned on demonstrations (showharness train), in process",
                     _ft, options=FtOptions, from_arg=_ft_arg, check=_ft_check))


def _refusing(function, error: Callable[[], type]):
    """`function` with the option errors of a policy's own module (`error()`,
    imported only when one is raised) turned into the registry's."""
    def wrapped(*args):
        try:
            return function(*args)
        except Exception as e:
            if isinstance(e, error()):
                raise UnknownPolicyError(str(e)) from None
            raise
    return wrapped


def _cap_entry() -> PolicyEntry:
    """`cap`, the code-as-policy agent (agent/cap/): the VLM's settings plus
    perception and turns; its option errors are the registry's."""
    def cap_error():
        from showharness_drake.agent.cap.policy import CapError
        return CapError

    def refusing(function):
        return _refusing(function, cap_error)

    def factory(options: VlmSettings, ctx: PolicyContext):
        from showharness_drake.agent.cap.settings import make_cap_policy
        return make_cap_policy(options, ctx.embodiment, ctx.scenario, ctx.task.bodies)

    def from_arg(text: str):
        from showharness_drake.agent.cap.settings import cap_arg
        return cap_arg(text)

    def check(options: VlmSettings, scenario: Scenario, rigs: tuple) -> None:
        from showharness_drake.agent.cap.settings import camera_model, cap_options
        for played in (scenario, *rigs):
            camera_model(cap_options(options), played)

    return PolicyEntry("cap", "code as policy (CaP-X): the VLM writes a Python program over "
                       "locate/move/grasp primitives, run sandboxed through the units",
                       refusing(factory), options=VlmSettings, from_arg=refusing(from_arg),
                       check=refusing(check))


register(_cap_entry())


def _lerobot_entry() -> PolicyEntry:
    """`lerobot:PATH`, a LeRobot-trained policy in its own process (agent/lerobot/):
    continuous end-effector (or joint) targets at its control rate, through the safety projection."""
    def refusing(function):
        return _refusing(function, lambda: ValueError)

    def factory(options, ctx: PolicyContext):
        from showharness_drake.agent.lerobot.policy import LeRobotPolicy
        from showharness_drake.agent.lerobot.settings import lerobot_options
        from showharness_drake.station.arm_models import tool_pose_function
        arm = ctx.scenario.arm(ctx.arm)
        return LeRobotPolicy(lerobot_options(options),
                             kinematics=lambda: tool_pose_function(ctx.scenario, arm))

    def joint(options, scenario: Scenario, task: TaskSpec, seed: int):
        raise UnknownPolicyError("the lerobot policy drives one arm; this rig has "
                                 f"{scenario.arm_names}")

    def from_arg(text: str):
        from showharness_drake.agent.lerobot.settings import lerobot_arg
        return lerobot_arg(text)

    def check(options, scenario: Scenario, rigs: tuple) -> None:
        from showharness_drake.agent.lerobot.settings import lerobot_options
        lerobot_options(options)
        if rigs or len(scenario.arms) > 1:
            joint(options, rigs[0] if rigs else scenario, None, 0)

    from showharness_drake.agent.lerobot.policy import LeRobotOptions
    return PolicyEntry("lerobot", "a LeRobot-trained policy (e.g. ACT) in its own process: "
                       "continuous end-effector or joint targets at its control rate, "
                       "safety-projected",
                       refusing(factory), options=LeRobotOptions, from_arg=refusing(from_arg),
                       joint=joint, check=refusing(check))


register(_lerobot_entry())
