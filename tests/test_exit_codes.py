"""Exit codes a script can trust (README "Exit codes"): a run that measured
nothing of a policy because its model server failed, or an eval in which every
trial of a policy was an error row, exits 3, not 1 ("the task was not done") and
not 0. Real HTTP servers on 127.0.0.1 (tests/fake_providers.py) and a port that
nothing listens on."""

import socket

import numpy as np
import pytest

from fake_providers import FakeOpenAIServer
from showharness_drake.cli import main
from showharness_drake.commands.common import EXIT_NOTHING_MEASURED
from showharness_drake.data.episodes import read_metadata

DONE = '{"decision": "DONE", "reasoning": "finished"}'


def closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def write_profile(path, base_url: str):
    path.write_text(f"provider: vllm\nbase_url: {base_url}\nmodel: m\napi_key_env: null\n"
                    "effort: null\nimage_size: 64\ntimeout_s: 5\nmax_retries: 0\n")
    return path


@pytest.mark.parametrize("server", ["unreachable", "http_503", "not_json"])
def test_sim_whose_model_server_fails_exits_with_its_own_code(tmp_path, capsys, server):
    out = tmp_path / "ep"
    with FakeOpenAIServer(lambda r: DONE) as fake:
        if server == "http_503":
            fake.fail_next(503)
        elif server == "not_json":
            fake.malformed_next()
        url = f"http://127.0.0.1:{closed_port()}/v1" if server == "unreachable" else fake.base_url
        profile = write_profile(tmp_path / "local.yaml", url)
        code = main(["sim", "--policy", "vlm", "--backend", str(profile), "--plugins", "none",
                     "--out", str(out)])
    captured = capsys.readouterr()
    assert code == EXIT_NOTHING_MEASURED == 3
    assert "reason=infrastructure_error" in captured.out.strip().splitlines()[-1]
    assert captured.err.strip().splitlines()[-1].startswith("error: the model server failed")
    assert read_metadata(out)["status"] == "finished"


def test_sim_whose_policy_fails_the_task_still_exits_1(tmp_path, capsys):
    # The model answered (DONE at once): the policy's own failure, scored as such.
    with FakeOpenAIServer(lambda r: DONE) as fake:
        profile = write_profile(tmp_path / "local.yaml", fake.base_url)
        assert main(["sim", "--policy", "vlm", "--backend", str(profile), "--plugins", "none",
                     "--out", str(tmp_path / "ep")]) == 1
    assert "error:" not in capsys.readouterr().err


@pytest.mark.slow
def test_eval_exits_3_only_when_every_trial_of_a_policy_was_an_error_row(tmp_path, capsys):
    dead = write_profile(tmp_path / "dead.yaml", f"http://127.0.0.1:{closed_port()}/v1")
    run = ["eval", "--suite", "smoke", "--trials", "1", "--plugins", "none",
           "--out", str(tmp_path / "run")]
    assert main(run + ["--policy", "scripted:DONE", "--policy", f"vlm:{dead}"]) == 3
    [error] = [l for l in capsys.readouterr().err.splitlines() if l.startswith("error:")]
    assert f"every trial of vlm:{dead} ended in an error" in error and "scripted" not in error
    # A policy that was scored (here: failed the task) is a finished eval.
    assert main(["eval", "--suite", "smoke", "--trials", "1", "--policy", "scripted:DONE",
                 "--out", str(tmp_path / "scored")]) == 0


def hardware_scenarios() -> list[str]:
    from showharness_drake.paths import resolve_scenario
    from showharness_drake.scenario import load_scenario
    names = sorted(p.stem for p in resolve_scenario("franka_sim").parent.glob("*.yaml"))
    return [n for n in names if load_scenario(resolve_scenario(n)).is_hardware]


@pytest.mark.parametrize("scenario", hardware_scenarios())
def test_sim_refuses_every_hardware_scenario_in_one_line(tmp_path, capsys, scenario):
    assert main(["sim", "--scenario", scenario, "--out", str(tmp_path / "ep")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"error: --scenario {scenario}: a hardware scenario (it names drivers); "
                   "run it with `showharness run`"]
    assert not (tmp_path / "ep").exists()


@pytest.mark.slow
@pytest.mark.parametrize("server", ["unreachable", "http_503"])
def test_run_whose_model_server_fails_exits_with_its_own_code(tmp_path, capsys, server):
    """`run` on the Piper double (in this process, python-can's virtual bus):
    a model server that fails is exit 3, as in `sim`, and the arm holds."""
    from showharness_drake.scenario import load_scenario
    from showharness_drake.station.hardware.doubles.piper_can import PiperCanDouble
    from showharness_drake.station.hardware.doubles.rehearsal import write_rehearsal

    channel = f"exit-codes-{server}-{tmp_path.name}"
    path = write_rehearsal("piper_hardware", tmp_path / "rig",
                           {"piper": {"interface": "virtual", "channel": channel}}, why="a test")
    arm = load_scenario(path).arms[0]
    out = tmp_path / "ep"
    with PiperCanDouble(channel, arm.home) as double, FakeOpenAIServer(lambda r: DONE) as fake:
        if server == "http_503":
            fake.fail_next(503)
        url = f"http://127.0.0.1:{closed_port()}/v1" if server == "unreachable" else fake.base_url
        profile = write_profile(tmp_path / "local.yaml", url)
        code = main(["run", "--scenario", str(path), "--policy", "vlm", "--backend", str(profile),
                     "--plugins", "none", "--yes", "--out", str(out)])
        q_end = double.q
    captured = capsys.readouterr()
    assert code == EXIT_NOTHING_MEASURED == 3
    assert "reason=infrastructure_error" in captured.out.strip().splitlines()[-1]
    assert captured.err.strip().splitlines()[-1].startswith("error: the model server failed")
    assert read_metadata(out)["status"] == "finished"
    assert np.allclose(q_end, arm.home, atol=1e-3)       # nothing moved
