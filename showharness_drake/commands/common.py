"""What several subcommands share: the step printer, the stderr line that
survives a lost terminal, the option checks and option groups of the policies
and the trial engines."""

from __future__ import annotations

import argparse
import sys

from showharness_drake.durable import check_writable_folder
from showharness_drake.paths import DEFAULT_SCENARIO_NAME

# The exit code of a run that measured nothing of a policy (README "Exit codes"):
# sim's model server failed, or every eval trial of a policy was an error row.
# Not 1, which says the policy itself failed the task.
EXIT_NOTHING_MEASURED = 3


def progress_printer(max_steps: int, arms=()):
    """The line of each settled unit; on a rig of several `arms` (names) each
    names its arm, as every decision is one unit per arm under one step number."""
    width = max(map(len, arms)) if len(arms) > 1 else 0

    def show(record) -> None:
        result = record.result
        status = result.status if result else "?"
        note = f"  ({result.reason})" if result and result.reason else ""
        late = "  TIMED OUT" if record.timed_out else ""
        arm = f"{record.arm:{width}s}  " if width else ""
        print(f"step {record.step + 1:2d}/{max_steps}  {arm}{record.token:18s} "
              f"{record.step_size:6.3f}  {status:9s} settled in {record.settle_time:.2f}s "
              f"width {record.gripper_width_after:.3f}{late}{note}", flush=True)
    return show


def steps_kept(out) -> str:
    """What a stopped episode left in `out`, counted: a folder that could not
    be written holds no steps, and is never said to."""
    from showharness_drake.data.episodes import steps_recorded
    steps = steps_recorded(out)
    if not steps:
        return f"no step was saved in {out}"
    return f"the {steps} step{'s' if steps != 1 else ''} before it are in {out}"


def check_common_options(args) -> None:
    """What `sim` and `eval` both refuse before anything runs (ValueError)."""
    if args.seed < 0:
        raise ValueError(f"--seed must be 0 or more, got {args.seed}")
    if args.cache:
        check_writable_folder(args.cache, "--cache")
    check_plugins_option(args)


def check_plugins_option(args) -> None:
    """A misspelt --plugins is refused whatever the policy: a policy without
    plugins ignores the flag, so the typo would otherwise pass unseen."""
    from showharness_drake.agent.plugins import UnknownPluginError, parse_plugin_list
    if getattr(args, "plugins", None) is not None:
        try:
            parse_plugin_list(args.plugins)
        except UnknownPluginError as e:
            raise ValueError(f"--plugins {args.plugins}: {e}") from None


def say(line: str) -> None:
    """Print to stderr, even after SIGHUP took the terminal away."""
    try:
        print(line, file=sys.stderr, flush=True)
    except OSError:
        pass


def positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} must be at least 1")
    return value


def record_rate(text: str) -> float:
    from showharness_drake.data.dense import check_record_rate
    try:
        return check_record_rate(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e).removeprefix("--record-rate ")) from None


def add_record_rate_option(parser) -> None:
    parser.add_argument("--record-rate", type=record_rate, metavar="HZ",
                        help="also record the measured trajectory and every view HZ times per "
                             "second of simulated time (the dense record, for `dataset export "
                             "--action ee_pose|ee_delta|joint`; docs/datasets.md); default: off")


def add_engine_options(parser) -> None:
    """Where `eval` and `dataset collect` run their trials (docs/scale.md)."""
    group = parser.add_argument_group("engine (docs/scale.md)")
    group.add_argument("--engine", choices=["local", "ray"], default="local",
                       help="local: worker processes on this machine; ray: Ray tasks on a cluster "
                            "(pip install 'showharness-drake[scale]')")
    group.add_argument("--address", help="--engine ray: the cluster for ray.init (auto, "
                                         "ray://host:10001, host:6379); default: a Ray of this "
                                         "machine, for this run")
    group.add_argument("--episode-transfer", choices=["archive", "shared"],
                       help="--engine ray: return each episode folder to this machine as an "
                            "archive (default) or write it straight into --out, a filesystem "
                            "every node shares")
    group.add_argument("--max-concurrent-model-calls", type=positive_int,
                       help="vlm policies: at most this many calls in flight per model endpoint "
                            "from this machine, or from the whole cluster with --engine ray (default: the "
                            "profile's max_concurrent_calls)")


def engine_from_args(args):
    from showharness_drake.eval.runner import make_engine
    return make_engine(args.engine, args.address, args.episode_transfer)


def engine_flags(args) -> list[str]:
    """The engine options as typed, for a resume command line."""
    flags = []
    for name in ("engine", "address", "episode_transfer", "max_concurrent_model_calls"):
        value = getattr(args, name)
        if value is not None and not (name == "engine" and value == "local"):
            flags += [f"--{name.replace('_', '-')}", str(value)]
    return flags


def policy_names() -> list[str]:
    from showharness_drake import policy_registry
    return policy_registry.policy_names()


def add_stop_on_success_option(parser) -> None:
    parser.add_argument("--stop-on-success", action="store_true",
                        help="end each episode the moment the task's success check holds (for "
                             "collecting data); default: the paper's protocol, run until the "
                             "policy says DONE or the step cap, success judged after DONE's "
                             "settle time, a timeout a failure")


def add_scenario_option(parser) -> None:
    parser.add_argument("--scenario", default=DEFAULT_SCENARIO_NAME,
                        help="a scenario YAML path, or the name of a packaged one")


def add_scenario_text_option(parser) -> None:
    parser.add_argument("--scenario-text", default="", metavar="YAML",
                        help="YAML laid over the scenario, as Drake's hardware_sim takes it: "
                             "mappings merge key by key, arms and cameras by name, e.g. "
                             "'{decision: {max_steps: 20}, arms: [{name: franka, embodiment: "
                             "{fine_step: 0.01}}]}'")


def confirm_first_motion(states) -> bool:
    """Show where the arms are and ask once before anything moves."""
    from showharness_drake.hardware_episode import describe_state

    for line in describe_state(states):
        print(line, flush=True)
    try:
        answer = input("The arms will move. Is the workspace clear and the stop button at hand? "
                       "Type 'yes' to start: ")
    except EOFError:
        return False
    return answer.strip().lower() in ("y", "yes")


def add_ft_options(parser) -> None:
    """--model-path / --decoding for --policy ft (sim, run and gumi alike)."""
    from showharness_drake.train.policy import DECODINGS      # no torch: that loads on use
    ft = parser.add_argument_group("--policy ft (a VLM fine-tuned with showharness train)")
    ft.add_argument("--model-path", help="the --out folder of `showharness train` (or its merged/)")
    ft.add_argument("--decoding", choices=DECODINGS, default="score",
                    help="score every allowed unit exactly and take the most probable, decode "
                         "greedily within their prefix trie, or score them and draw one by its "
                         "probability (seeded by the episode)")


def ft_options(args):
    """The FtOptions of --policy ft, None for any other policy."""
    from showharness_drake.commands.vlm_flags import vlm_settings_from_args
    from showharness_drake.policy_registry import FtOptions
    if args.policy != "ft":
        return None
    # The VLM flags name the planner of a run trained with --condition-on.
    planner = vlm_settings_from_args(args) if hasattr(args, "backend") else None
    return FtOptions(args.model_path, args.decoding, planner)


def add_lerobot_option(parser) -> None:
    """--lerobot-python for --policy lerobot:PATH (sim and eval alike)."""
    parser.add_argument("--lerobot-python", metavar="PYTHON",
                        help="--policy lerobot:PATH: the Python (>= 3.12) with lerobot that runs "
                             "the policy process (default: $SHOWHARNESS_LEROBOT_PYTHON)")


def use_lerobot_python(args) -> None:
    """--lerobot-python, for every lerobot:PATH parsed from here on (and worker processes)."""
    import os

    from showharness_drake.agent.lerobot.settings import PYTHON_ENV
    if getattr(args, "lerobot_python", None):
        os.environ[PYTHON_ENV] = args.lerobot_python


def lerobot_options(args):
    """The LeRobotOptions of sim's --policy lerobot:PATH, None for any other policy."""
    from showharness_drake.agent.lerobot.settings import lerobot_arg
    name, colon, arg = args.policy.partition(":")
    if name != "lerobot":
        return None
    if not colon or not arg:
        raise ValueError("name the checkpoint folder: --policy lerobot:PATH")
    return lerobot_arg(arg)
