"""What the GUMI page is shown of an episode, from what the session reports:
one history row per executed unit, each arm's state, the views as JPEGs.
Pure functions; the controller (gumi/controller.py) owns the state."""

from __future__ import annotations

import cv2


def history_row(record, source: str) -> dict:
    """The page's row of one executed unit (`source`: who chose it, unless the record says)."""
    result = record.result
    return {
        "step": record.step, "arm": record.arm, "token": record.token,
        "step_size": record.step_size,
        "source": (record.info or {}).get("source", source),
        "status": result.status if result else ("timed out" if record.timed_out else "?"),
        "clipped": bool(result and result.clipped), "blocked": bool(result and result.blocked),
        "reason": result.reason if result else "", "reasoning": record.reasoning,
        "gripper_width": record.gripper_width_after}


def arm_state(rows: list[dict], arm: str, observation) -> dict:
    """One arm's gripper width (before its first unit: from the last
    observation), last executed unit and whether it said DONE."""
    rows = [row for row in rows if row["arm"] == arm]
    width = (rows[-1]["gripper_width"] if rows else
             observation.proprio.gripper_width if observation else None)
    return {"gripper_width": width, "last": rows[-1] if rows else None,
            "done": any(row["token"] == "DONE" for row in rows)}


def encode_views(frames: dict, quality: int, previous: dict[str, bytes]) -> dict[str, bytes]:
    """Each view's frame as a JPEG; a view without a new frame (its camera
    stalled or failed) keeps its last one."""
    jpegs = dict(previous)
    for view, rgb in frames.items():
        ok, data = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR),
                                [cv2.IMWRITE_JPEG_QUALITY, quality])
        if ok:
            jpegs[view] = data.tobytes()
    return jpegs
