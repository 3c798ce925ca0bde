"""What every dataset export shares: picking the episodes, the unit
vocabulary the exports index, and writing the output all-or-nothing."""

from __future__ import annotations

import contextlib
import os
import shutil
from pathlib import Path

from showharness_drake.actions import (MOVE_DIRECTIONS, ROTATION_AXES, Action, Unit,
                                       parse_action)
from showharness_drake.agent.minimal_prompt import BASE_ACTIONS
from showharness_drake.data.episodes import Episode, find_episodes


class ExportError(ValueError):
    """Bad input to an export or import (the message names the file or field)."""


def every(episodes):
    """The exporters' default `track`: the episodes as they are (the CLI wraps
    them in a progress bar)."""
    return episodes


def select_episodes(root: str | Path, only_success: bool = False) -> list[Episode]:
    """The episode folders at or below `root` (NotAnEpisodeError if none)."""
    episodes = find_episodes(root)
    if only_success:
        episodes = [e for e in episodes if e.success]
        if not episodes:
            raise ExportError(f"{root} holds no successful episode (--only-success)")
    return episodes


def require_views(episodes: list[Episode]) -> None:
    """Every exported episode names its cameras: without them a row has no
    images, and a model trained on it learns from text alone."""
    for episode in episodes:
        if not episode.views:
            raise ExportError(f"{episode.path}/metadata.json names no cameras, so its steps "
                              "have no frames to export; record it again or leave it out")


def canonical_token(token: str) -> str:
    """One spelling per unit: a diagonal's two moves in vocabulary order, so
    MV_LEFT+MV_FWD and MV_FWD+MV_LEFT index the same entry."""
    action = parse_action(token)
    if action.is_composite:
        order = list(Unit)
        action = Action(tuple(sorted(action.units, key=order.index)))
    return action.token


def unit_vocabulary() -> list[str]:
    """Every unit an episode can hold, in a fixed order: P_min's base actions,
    rotations (about each axis), STILL, then the diagonals. Index i of the
    LeRobot `action` feature is entry i here."""
    words = list(BASE_ACTIONS)
    for unit in (Unit.ROTATE_CW, Unit.ROTATE_CCW):
        words += [Action((unit,), axis=a).token for a in ("z", *[a for a in ROTATION_AXES if a != "z"])]
    words.append(Unit.STILL.value)
    moves = list(MOVE_DIRECTIONS)
    for i, a in enumerate(moves):
        for b in moves[i + 1:]:
            try:
                words.append(Action((a, b)).token)
            except ValueError:
                pass                       # same axis (MV_FWD+MV_BACK): not a diagonal
    return list(dict.fromkeys(words))


def prompt_actions(episodes: list[Episode]) -> tuple[str, ...]:
    """P_min's action list for an export: the base actions, then every other
    unit the episodes use, in vocabulary order (the same list for every row)."""
    used = {canonical_token(step["token"]) for e in episodes for step in e.steps}
    extra = [w for w in unit_vocabulary() if w in used and w not in BASE_ACTIONS]
    return (*BASE_ACTIONS, *extra)


@contextlib.contextmanager
def atomic_output(out: str | Path, is_dir: bool):
    """Yield a temporary path beside `out`; move it to `out` only when the
    block ends without an error, so an interrupted export leaves nothing."""
    out = Path(out)
    if out.exists():
        raise ExportError(f"--out {out} already exists; remove it or choose another")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.parent / f".{out.name}.partial-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp) if tmp.is_dir() else tmp.unlink()
    if is_dir:
        tmp.mkdir()
    try:
        yield tmp
    except BaseException:
        if tmp.is_dir():
            shutil.rmtree(tmp, ignore_errors=True)
        elif tmp.exists():
            tmp.unlink()
        raise
    os.replace(tmp, out)
