"""`showharness`: one entry point, subcommands.

    showharness sim --scenario diagrams/franka_sim.yaml --task block_to_plate \\
                    --policy oracle --seed 0 --out runs/demo [--meshcat]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from showharness_drake.actions import ActionParseError
from showharness_drake.config_errors import ConfigError
from showharness_drake.paths import DEFAULT_SCENARIO


def _progress_printer(max_steps: int):
    def show(record) -> None:
        result = record.result
        status = result.status if result else "?"
        note = f"  ({result.reason})" if result and result.reason else ""
        late = "  TIMED OUT" if record.timed_out else ""
        print(f"step {record.step + 1:2d}/{max_steps}  {record.token:18s} "
              f"{record.step_size:6.3f}  {status:9s} settled in {record.settle_time:.2f}s "
              f"width {record.gripper_width_after:.3f}{late}{note}", flush=True)
    return show


def cmd_sim(args) -> int:
    from showharness_drake.episode import UnknownPolicyError, make_policy, run_episode
    from showharness_drake.scenario import load_scenario
    from showharness_drake.station.sim_station import StationBuildError
    from showharness_drake.tasks.spec import UnknownTaskError, get_task

    try:
        scenario = load_scenario(args.scenario)
        task = get_task(args.task)
        policy = make_policy(args.policy, scenario, task, args.seed, args.tokens)
    except (ConfigError, UnknownTaskError, UnknownPolicyError, ActionParseError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    out = Path(args.out) if args.out else Path("runs") / (
        f"{task.name}_{policy.name}_seed{args.seed}_{time.strftime('%Y%m%d-%H%M%S')}")
    if (out / "steps.jsonl").exists():
        print(f"error: {out} already holds an episode; choose another --out", file=sys.stderr)
        return 2
    meshcat = None
    if args.meshcat:
        from pydrake.geometry import StartMeshcat
        meshcat = StartMeshcat()
        print(f"meshcat: open {meshcat.web_url()} in a browser", flush=True)
    max_steps = min(scenario.decision.max_steps, task.max_steps)
    print(f"{task.name}: \"{task.instruction}\"  policy={policy.name} seed={args.seed} -> {out}",
          flush=True)
    try:
        result = run_episode(scenario, task, policy, args.seed, out, scenario_path=str(args.scenario),
                             meshcat=meshcat, progress=_progress_printer(max_steps))
    except StationBuildError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"\ninterrupted; every executed step is in {out}", file=sys.stderr)
        return 130
    shortest = f" shortest={result.shortest_steps}" if result.shortest_steps is not None else ""
    detail = f" ({result.detail})" if result.detail else ""
    print(f"success={result.success} steps={result.steps}{shortest} reason={result.reason}{detail} "
          f"sim={result.sim_time:.1f}s wall={result.wall_time:.1f}s out={out}", flush=True)
    return 0 if result.success else 1


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="showharness", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    sim = sub.add_parser("sim", help="run one episode in the Drake simulation")
    sim.add_argument("--scenario", default=str(DEFAULT_SCENARIO), help="scenario YAML")
    sim.add_argument("--task", default="block_to_plate")
    sim.add_argument("--policy", default="oracle", help="oracle, scripted or random")
    sim.add_argument("--tokens", nargs="+", help="units for --policy scripted, e.g. MV_DOWN@coarse GRASP")
    sim.add_argument("--seed", type=int, default=0)
    sim.add_argument("--out", help="episode folder (default: runs/<task>_<policy>_seed<N>_<time>)")
    sim.add_argument("--meshcat", action="store_true", help="open Drake's Meshcat 3D view")
    sim.set_defaults(func=cmd_sim)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
