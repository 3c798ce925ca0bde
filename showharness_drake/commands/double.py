"""`showharness double`: start a simulated peer for a hardware scenario, so
`showharness run` can be rehearsed on one machine (docs/hardware.md,
"Rehearsal"): the CAN-level Piper double (one arm, or the two-arm rig), or
franky-sim for the Franka. Each writes a rehearsal scenario, prints what to
run next in another terminal, and runs until Ctrl-C."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

from showharness_drake import interrupts
from showharness_drake.commands.common import say
from showharness_drake.config_errors import ConfigError
from showharness_drake.extras import install_hint

FRANKY_SIM_START = 60.0      # s franky-sim may take to listen (MuJoCo loads, numba compiles)
FRANKY_SIM_STOP = 10.0       # s it gets to shut down on SIGINT before it is killed
FRANKY_PORT = 1337           # libfranka's command port
# One multicast group per Piper double (python-can's default group, then the next).
DEFAULT_GROUPS = ("239.74.163.2", "239.74.163.3")


def add_parser(sub) -> None:
    do = sub.add_parser("double", help="start a simulated robot to rehearse `showharness run` on",
                        description="Start a simulated peer for a hardware scenario and write a "
                                    "rehearsal scenario (the hardware file, its drivers pointed at "
                                    "the peer, its cameras replaying generated frames). It prints "
                                    "the `showharness run` lines to type in another terminal and "
                                    "runs until Ctrl-C (docs/hardware.md, \"Rehearsal\").")
    robots = do.add_subparsers(dest="robot", required=True)
    pi = robots.add_parser("piper", help="the CAN-level AgileX Piper double (piper_sdk's frames)",
                           description="One Piper double per arm of piper_hardware.yaml (or, with "
                                       "--rig, agilex_dual_hardware.yaml), each on a UDP multicast "
                                       "group of this machine that the driver's python-can opens "
                                       "as interface udp_multicast_group.")
    pi.add_argument("--rig", action="store_true", help="the two-arm rig (left and right)")
    pi.add_argument("--channels", nargs="+", metavar="GROUP",
                    help="the multicast group of each arm, in the scenario's arm order "
                         f"(default: {' '.join(DEFAULT_GROUPS)})")
    pi.add_argument("--out", default="rehearsal", help="folder for the scenario file and frames")
    pi.set_defaults(func=cmd_piper)
    fr = robots.add_parser("franka", help="franky-sim, a simulated FR3 on libfranka's protocol",
                           description="franky-sim (pip install franky-sim) bound to --host, for "
                                       "franka_hardware_franky_sim.yaml.")
    fr.add_argument("--host", default="127.0.0.1", help="the loopback address franky-sim binds")
    fr.add_argument("--out", default="rehearsal", help="folder for the scenario file and frames")
    fr.set_defaults(func=cmd_franka)



def _next_steps(path: Path, name: str) -> None:
    if path.is_relative_to(Path.cwd()):     # as the user typed --out
        path = path.relative_to(Path.cwd())
    print(f"rehearsal scenario: {path}", flush=True)
    print("next, in another terminal:")
    print(f"  showharness run --scenario {path} --dry-run")
    print(f"  showharness run --scenario {path} --policy scripted "
          "--tokens MV_UP MV_FWD GRASP DONE --yes")
    print(f"Ctrl-C stops {name}.", flush=True)


def _wait_for_stop(alive=lambda: True) -> bool:
    """Sleep until Ctrl-C / SIGTERM (True) or `alive()` turns False (False)."""
    try:
        while alive():
            time.sleep(0.2)
    except KeyboardInterrupt:
        return True
    return False


def cmd_piper(args) -> int:
    from showharness_drake.station.hardware.doubles import rehearsal
    from showharness_drake.station.hardware.doubles.group_bus import INTERFACE

    name = rehearsal.RIG_SCENARIO if args.rig else rehearsal.PIPER_SCENARIO
    arms = rehearsal.arm_names(name)
    groups = args.channels or list(DEFAULT_GROUPS[:len(arms)])
    try:
        if len(groups) != len(arms):
            raise ValueError(f"--channels: {name} has {len(arms)} arm(s) ({', '.join(arms)}), "
                             f"got {len(groups)} group(s)")
        for group in groups:
            _check_multicast_group(group)
        path = rehearsal.write_rehearsal(
            name, Path(args.out), {arm: {"interface": INTERFACE, "channel": group}
                                   for arm, group in zip(arms, groups)},
            why=f"each arm on a `showharness double piper{' --rig' if args.rig else ''}` double")
    except (ConfigError, ValueError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    from showharness_drake.scenario import load_scenario
    from showharness_drake.station.hardware.doubles.piper_can import PiperCanDouble

    scenario = load_scenario(path)
    doubles = []
    try:
        for arm in scenario.arms:
            doubles.append(PiperCanDouble(arm.driver.channel, arm.home, interface=INTERFACE).start())
            print(f"piper double {arm.name}: {INTERFACE} group {arm.driver.channel}, at home "
                  f"[{' '.join(f'{q:.3f}' for q in arm.home)}] rad", flush=True)
        _next_steps(path, "the double" + ("s" if len(doubles) > 1 else ""))
        _wait_for_stop(lambda: all(d.running for d in doubles))
    finally:
        with interrupts.held():
            for double in doubles:
                double.close()
    print("piper double stopped", flush=True)
    return 0


def _check_multicast_group(group: str) -> None:
    try:
        packed = socket.inet_aton(group)
    except OSError:
        raise ValueError(f"--channels {group}: not an IPv4 address") from None
    if not 224 <= packed[0] <= 239:
        raise ValueError(f"--channels {group}: not a multicast group (224.0.0.0-239.255.255.255)")


def franky_sim_command() -> list[str] | None:
    """franky-sim's console script, next to this Python's or on PATH."""
    beside = Path(sys.executable).with_name("franky-sim")
    found = str(beside) if beside.exists() else shutil.which("franky-sim")
    return [found] if found else None


def cmd_franka(args) -> int:
    from showharness_drake.station.hardware.doubles import rehearsal

    command = franky_sim_command()
    try:
        if command is None:
            raise ValueError(f"franky-sim is not installed: {install_hint('hardware-test')}")
        if _listening(args.host):
            raise ValueError(f"--host {args.host}: something already listens on port "
                             f"{FRANKY_PORT} (another franky-sim?)")
        path = rehearsal.write_rehearsal(rehearsal.FRANKA_SCENARIO, Path(args.out),
                                         {"franka": {"host": args.host}},
                                         why="the arm on `showharness double franka` (franky-sim)")
    except (ConfigError, ValueError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    log_path = Path(args.out).resolve() / "franky_sim.log"
    with open(log_path, "w") as log:
        process = subprocess.Popen(command + ["--simulator", "mujoco", "--hostname", args.host],
                                   stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        try:
            return _serve_franky(process, args.host, path, log_path)
        finally:
            with interrupts.held():
                _stop(process)


def _serve_franky(process, host: str, path: Path, log_path: Path) -> int:
    print(f"franky-sim starting on {host} (log: {log_path}) ...", flush=True)
    deadline = time.monotonic() + FRANKY_SIM_START
    try:
        while not _listening(host):
            if process.poll() is not None:
                say(f"error: franky-sim exited ({process.returncode}) before it listened; "
                    f"see {log_path}")
                return 1
            if time.monotonic() > deadline:
                say(f"error: franky-sim did not listen on {host}:{FRANKY_PORT} within "
                    f"{FRANKY_SIM_START:g} s; see {log_path}")
                return 1
            time.sleep(0.2)
    except KeyboardInterrupt:
        return 0
    print(f"franky-sim listening on {host}:{FRANKY_PORT}", flush=True)
    _next_steps(path, "franky-sim")
    if not _wait_for_stop(lambda: process.poll() is None):
        say(f"error: franky-sim exited ({process.returncode}); see {log_path}")
        return 1
    print("franky-sim stopped", flush=True)
    return 0


def _listening(host: str) -> bool:
    with socket.socket() as s:
        return s.connect_ex((host, FRANKY_PORT)) == 0


def _stop(process) -> None:
    """SIGINT to franky-sim's process group (its own clean shutdown), then SIGKILL."""
    if process.poll() is not None:
        return
    os.killpg(process.pid, signal.SIGINT)
    try:
        process.wait(FRANKY_SIM_STOP)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        process.wait(FRANKY_SIM_STOP)

