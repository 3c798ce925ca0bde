"""Harness overhead per VLM decision, excluding the model's own latency.

Runs a real block_to_plate episode through the zero-shot harness against a
loopback OpenAI-wire server (tests/fake_providers.py) that answers instantly
with the oracle's unit, and reports per controller decision: the whole
`decide()` wall time, the HTTP round trip, and the difference (prompt
assembly, JPEG encoding of both 256x256 views, parsing, logging). Asserts
nothing; prints figures.

    python bench/bench_harness_overhead.py [--seeds 3]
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
from test_vlm_closed_loop import OracleBehindTheServer, profile_for  # noqa: E402

from showharness_drake.agent.backends.factory import make_backend  # noqa: E402
from showharness_drake.agent.policies import OraclePolicy  # noqa: E402
from showharness_drake.agent.vlm_policy import VlmOptions, VlmPolicy  # noqa: E402
from showharness_drake.episode import run_episode  # noqa: E402
from showharness_drake.paths import DEFAULT_SCENARIO  # noqa: E402
from showharness_drake.scenario import load_scenario  # noqa: E402
from showharness_drake.tasks import get_task  # noqa: E402
from showharness_drake.tasks.trial import prepare_trial  # noqa: E402


class Timed(OracleBehindTheServer):
    def __init__(self, *args):
        super().__init__(*args)
        self.decide_s, self.oracle_s = [], []

    def decide(self, observation):
        start = time.perf_counter()
        decision = super().decide(observation)
        self.decide_s.append(time.perf_counter() - start)
        return decision

    def answer(self, prompt_text):
        start = time.perf_counter()
        text = super().answer(prompt_text)
        self.oracle_s.append(time.perf_counter() - start)
        return text


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--seeds", type=int, default=3)
    args = parser.parse_args()
    scenario = load_scenario(DEFAULT_SCENARIO)
    task = get_task("block_to_plate")
    overhead, http, total = [], [], []
    for seed in range(args.seeds):
        holder = {}
        with tempfile.TemporaryDirectory() as tmp, FakeOpenAIServer(
                lambda r: holder["p"].answer(FakeOpenAIServer.request_text(r))) as server:
            vlm = VlmPolicy(make_backend(profile_for(server, "openai", "bench")), scenario.embodiment,
                            VlmOptions(rotation=True))
            holder["p"] = policy = Timed(vlm, OraclePolicy(scenario.embodiment, task.goal))
            result = run_episode(prepare_trial(scenario, task, seed=seed), policy, Path(tmp) / "ep")
            calls = [json.loads(l) for l in (Path(tmp) / "ep" / "calls.jsonl").read_text().splitlines()]
        controller = [c for c in calls if c["role"] == "controller"]
        # decide() of the first step also ran the planner call: skip it.
        for d, c in list(zip(policy.decide_s, controller))[1:]:
            http.append(c["latency_s"])
            total.append(d)
        oracle = statistics.mean(policy.oracle_s[1:]) if len(policy.oracle_s) > 1 else 0.0
        overhead += [d - c["latency_s"] for d, c in list(zip(policy.decide_s, controller))[1:]]
        print(f"seed {seed}: success={result.success} steps={result.steps}", flush=True)
    ms = lambda xs: f"mean {1000 * statistics.mean(xs):.1f} ms, p95 {1000 * sorted(xs)[int(0.95 * (len(xs) - 1))]:.1f} ms"
    print(f"machine: {platform.machine()}, Python {platform.python_version()}; 2 views at 256x256")
    print(f"decisions measured: {len(total)}")
    print(f"decide() total:            {ms(total)}")
    print(f"HTTP round trip (loopback, includes the fake model's oracle, ~{1000 * oracle:.1f} ms): {ms(http)}")
    print(f"harness overhead:          {ms(overhead)}   (target < 20 ms)")


if __name__ == "__main__":
    main()
