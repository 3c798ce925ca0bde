"""Accumulated calls, tokens, cost and latency over an episode or a benchmark."""

from __future__ import annotations

import threading

from showharness_drake.agent.backends.base import ModelResponse, Usage


def cost_usd(usage: Usage, price_input_per_mtok: float | None,
             price_output_per_mtok: float | None) -> float | None:
    """Dollar cost of one call, or None when the profile sets no prices."""
    if price_input_per_mtok is None and price_output_per_mtok is None:
        return None
    return (usage.prompt_tokens * (price_input_per_mtok or 0.0) / 1e6
            + usage.completion_tokens * (price_output_per_mtok or 0.0) / 1e6)


class UsageMeter:
    """Add every ModelResponse with `record`; `summary()` is a plain dict.

    Cached answers count as calls (and under `cached_calls`), but not towards
    cost_usd or latency_s: nothing was paid or waited for."""

    def __init__(self):
        self._lock = threading.Lock()
        self.calls = 0
        self.cached_calls = 0
        self.prompt_tokens = 0
        self.completion_tokens = 0
        self.total_tokens = 0
        self.cost_usd: float | None = None
        self.latency_s = 0.0
        self.max_latency_s = 0.0
        self.by_role: dict[str, dict] = {}

    def record(self, response: ModelResponse) -> None:
        role = str((response.request_record or {}).get("role", "?"))
        with self._lock:
            self.calls += 1
            r = self.by_role.setdefault(role, {"calls": 0, "cached_calls": 0, "total_tokens": 0,
                                               "cost_usd": None, "latency_s": 0.0})
            r["calls"] += 1
            u = response.usage
            self.prompt_tokens += u.prompt_tokens
            self.completion_tokens += u.completion_tokens
            self.total_tokens += u.total_tokens
            r["total_tokens"] += u.total_tokens
            if response.cached:
                self.cached_calls += 1
                r["cached_calls"] += 1
                return
            if response.cost_usd is not None:
                self.cost_usd = (self.cost_usd or 0.0) + response.cost_usd
                r["cost_usd"] = (r["cost_usd"] or 0.0) + response.cost_usd
            self.latency_s += response.latency_s
            r["latency_s"] += response.latency_s
            self.max_latency_s = max(self.max_latency_s, response.latency_s)

    def summary(self) -> dict:
        with self._lock:
            live = self.calls - self.cached_calls
            return {
                "calls": self.calls,
                "cached_calls": self.cached_calls,
                "prompt_tokens": self.prompt_tokens,
                "completion_tokens": self.completion_tokens,
                "total_tokens": self.total_tokens,
                "cost_usd": self.cost_usd,
                "latency_s": self.latency_s,
                "mean_latency_s": self.latency_s / live if live else 0.0,
                "max_latency_s": self.max_latency_s,
                "by_role": {k: dict(v) for k, v in self.by_role.items()},
            }
