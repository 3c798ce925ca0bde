"""When an episode ends and how its success is judged: one typed value that
the DecisionSystem, the episode files, eval's rows and resume checks, and
every command read.

    UNTIL_DONE       the paper's protocol (Sec. 4): the episode runs until
                     the policy says DONE (every arm of a rig) or reaches the
                     step cap; success is the task's predicate after DONE's
                     settle time, and a timeout is a failure. A success seen
                     on the way counts for nothing: the policy may still
                     spoil it, and it must say it is done.
    STOP_ON_SUCCESS  the episode ends the moment the predicate holds (after
                     any unit settles); DONE before that is a failure. For
                     collecting demonstrations: the episode stops at the
                     first state that completes the task.

A low module (no Drake): the agent, the episode and eval all import it.
"""

from __future__ import annotations

import enum


class EpisodeProtocol(str, enum.Enum):
    UNTIL_DONE = "until_done"
    STOP_ON_SUCCESS = "stop_on_success"


# What a run folder or episode from before the protocol was recorded ran:
# the episode then always ended at the first success.
UNRECORDED = EpisodeProtocol.STOP_ON_SUCCESS


def protocol_flag(protocol: EpisodeProtocol) -> list[str]:
    """The command-line flag of `protocol` for eval and sim (the default: none)."""
    return ["--stop-on-success"] if protocol is EpisodeProtocol.STOP_ON_SUCCESS else []


def from_stop_on_success(stop: bool) -> EpisodeProtocol:
    return EpisodeProtocol.STOP_ON_SUCCESS if stop else EpisodeProtocol.UNTIL_DONE
