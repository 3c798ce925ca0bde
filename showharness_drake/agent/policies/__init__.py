"""Policies: oracle (privileged expert), scripted (fixed tokens), random."""

from showharness_drake.agent.policies.oracle import OraclePolicy
from showharness_drake.agent.policies.simple import RandomPolicy, ScriptedPolicy

POLICY_NAMES = ("oracle", "scripted", "random")

__all__ = ["OraclePolicy", "RandomPolicy", "ScriptedPolicy", "POLICY_NAMES"]
