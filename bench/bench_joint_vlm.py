"""The two-arm joint VLM form: harness overhead per decision and the rig's
simulation cost, excluding the model's own latency.

Plays tidy_the_table on diagrams/agilex_dual_sim.yaml through the joint
form against a loopback OpenAI-wire server (tests/fake_providers.py) that
answers at once with a scripted cycle of units (both arms up and down, the
left one across too), and reports per decision: the whole `decide_joint()`
wall time, the HTTP round trip, and the difference (prompt assembly for both
arms, JPEG encoding of the three 256x256 views, parsing, logging); and the
episode's wall time per decision. Asserts nothing; prints figures.

    python bench/bench_joint_vlm.py [--decisions 20]
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from fake_providers import FakeOpenAIServer  # noqa: E402

from showharness_drake.agent.vlm_settings import VlmSettings  # noqa: E402
from showharness_drake.episode import run_episode  # noqa: E402
from showharness_drake.policy_registry import make_policy  # noqa: E402
from showharness_drake.scenario import load_scenario  # noqa: E402
from showharness_drake.tasks import get_task  # noqa: E402
from showharness_drake.tasks.trial import prepare_trial  # noqa: E402

CYCLE = (("MV_UP", "MV_UP"), ("MV_LEFT", "STILL"), ("MV_DOWN", "MV_DOWN"), ("MV_RIGHT", "STILL"))


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--decisions", type=int, default=20)
    args = parser.parse_args()
    scenario = load_scenario("agilex_dual_sim")
    task = get_task("tidy_the_table")
    count = iter(range(10 ** 9))

    def answer(request):
        n = next(count)
        left, right = ("DONE", "DONE") if n >= args.decisions - 1 else CYCLE[n % len(CYCLE)]
        return json.dumps({"left": left, "right": right, "reasoning": "scripted"})

    with FakeOpenAIServer(answer) as server, tempfile.TemporaryDirectory() as tmp:
        trial = prepare_trial(scenario, task)
        policy = make_policy("vlm", trial, VlmSettings(
            backend="vllm", base_url=server.base_url, model="scripted"))
        decide_s = []
        decide = policy.decide_joint

        def timed(observations):
            start = time.perf_counter()
            decisions = decide(observations)
            decide_s.append(time.perf_counter() - start)
            return decisions

        policy.decide_joint = timed
        start = time.perf_counter()
        result = run_episode(trial, policy, Path(tmp) / "episode")
        episode_s = time.perf_counter() - start
        calls = [json.loads(line) for line in (Path(tmp) / "episode" / "calls.jsonl").open()]
    latency = [c["latency_s"] for c in calls]
    harness_ms = [1000 * (d - lat) for d, lat in zip(decide_s, latency)]
    print(f"machine: {platform.machine()}, Python {platform.python_version()}")
    print(f"decisions: {len(decide_s)} ({result.reason}), model calls: {len(calls)}")
    print(f"harness per decision (decide_joint minus HTTP): mean {statistics.mean(harness_ms):.1f} ms, "
          f"p95 {sorted(harness_ms)[int(0.95 * (len(harness_ms) - 1))]:.1f} ms")
    print(f"HTTP round trip: mean {1000 * statistics.mean(latency):.1f} ms")
    print(f"episode wall time per decision (simulation, rendering, recording): "
          f"{episode_s / len(decide_s):.2f} s")


if __name__ == "__main__":
    main()
