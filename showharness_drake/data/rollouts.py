"""The original Show-Harness rollout layout, both ways:

    rollout_NNN/agentview/NNNN.png, rollout_NNN/wrist/NNNN.png   the views before unit NNNN
    rollout_NNN/actions.jsonl    {step, token, kind, gripper_closed, ee_pose, gripper_width,
                                  agentview, wrist, time}
    rollout_NNN/metadata.json

Export writes episode folders in that layout; import turns such folders (also
ones the original tool recorded) into episode folders, through the recorder,
so they can be trained on and replayed here."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from showharness_drake.actions import ActionParseError, parse_action
from showharness_drake.records import StepRecord
from showharness_drake.data.episode_files import EpisodeError, inside
from showharness_drake.data.episodes import Episode, read_rgb
from showharness_drake.data.export import ExportError, atomic_output, every, require_views
from showharness_drake.data.recorder import EpisodeRecorder

FORMAT = "showharness-rollouts"
VIEWS = ("agentview", "wrist")
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def export_rollouts(episodes: list[Episode], out: str | Path, track=every) -> dict:
    require_views(episodes)
    frames = 0
    with atomic_output(out, is_dir=True) as root:
        for number, episode in enumerate(track(episodes)):
            folder = root / f"rollout_{number:03d}"
            views = episode.views
            for view in views:
                (folder / view).mkdir(parents=True)
            closed = False
            with open(folder / "actions.jsonl", "w") as f:
                for index, step in enumerate(episode.steps):
                    row = {"step": index, "token": step["token"], "kind": step["kind"],
                           "gripper_closed": closed, "ee_pose": step["ee_pose"],
                           "gripper_width": step["gripper_width"], "time": step.get("time")}
                    for view in views:
                        name = f"{view}/{index:04d}.png"
                        shutil.copyfile(_png(episode.frame_path(step, view), episode.where(step)),
                                        folder / name)
                        row[view] = name
                        frames += 1
                    f.write(json.dumps(row) + "\n")
                    if step["kind"] == "gripper":   # the state the *next* frame shows
                        closed = step["token"] == "GRASP"
            (folder / "metadata.json").write_text(json.dumps({
                "task": episode.task, "instruction": episode.instruction,
                "num_steps": len(episode.steps), "success": episode.success,
                "complete": episode.complete, "policy": episode.metadata.get("policy"),
                "seed": episode.metadata.get("seed"), "views": views,
                "exported_from": str(episode.path)}, indent=2))
    return {"rollouts": len(episodes), "frames": frames}


def _png(path: Path, where: str) -> Path:
    """`path`, when it holds a PNG (what the layout promises its readers)."""
    with open(path, "rb") as f:
        if f.read(len(PNG_SIGNATURE)) != PNG_SIGNATURE:
            raise ExportError(f"{where}: the frame {path} is not a PNG image")
    return path


def find_rollouts(root: str | Path) -> list[Path]:
    root = Path(root)
    if (root / "actions.jsonl").is_file():
        return [root]
    found = sorted(p.parent for p in root.glob("*/actions.jsonl"))
    if not found:
        raise ExportError(f"{root} holds no rollout folders (rollout_NNN/actions.jsonl, "
                          "the original Show-Harness layout)")
    return found


def _read_rows(folder: Path) -> list[tuple[int, dict]]:
    """(line number, row) of each actions.jsonl row."""
    rows = []
    for number, line in enumerate((folder / "actions.jsonl").read_bytes().splitlines(), 1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except (json.JSONDecodeError, UnicodeDecodeError):
            raise ExportError(f"{folder}/actions.jsonl line {number} is not valid JSON") from None
        where = f"{folder}/actions.jsonl line {number}"
        if not isinstance(row, dict):
            raise ExportError(f"{where}: a row is a JSON object, not {type(row).__name__}")
        for key in ("token", "ee_pose", "gripper_width"):
            if key not in row:
                raise ExportError(f"{where}: no field {key!r}")
        if not isinstance(row["token"], str):
            raise ExportError(f"{where}: token is {row['token']!r}, not a unit token")
        if not (isinstance(row["ee_pose"], list) and all(
                isinstance(v, (int, float)) and not isinstance(v, bool) for v in row["ee_pose"])):
            raise ExportError(f"{where}: ee_pose is {row['ee_pose']!r}, not a list of numbers")
        if isinstance(row["gripper_width"], bool) or not isinstance(row["gripper_width"], (int, float)):
            raise ExportError(f"{where}: gripper_width is {row['gripper_width']!r}, not a number")
        rows.append((number, row))
    return rows


def import_rollouts(root: str | Path, out: str | Path, task: str = "") -> dict:
    """Each rollout becomes an episode folder `out/rollout_NNN`."""
    folders = find_rollouts(root)
    plan = []
    for folder in folders:             # read everything before writing anything
        meta_path = folder / "metadata.json"
        try:
            meta = json.loads(meta_path.read_bytes()) if meta_path.is_file() else {}
        except (json.JSONDecodeError, UnicodeDecodeError) as e:
            raise ExportError(f"{meta_path} is not valid JSON: {e}") from None
        if not isinstance(meta, dict):
            raise ExportError(f"{meta_path}: not a JSON object ({type(meta).__name__})")
        numbered = _read_rows(folder)
        views = [v for v in VIEWS if numbered and v in numbered[0][1]] or [
            v for v in VIEWS if (folder / v).is_dir()]
        checked = []                   # (where, row, its frames' paths) per row
        for index, (number, row) in enumerate(numbered):
            where = f"{folder}/actions.jsonl line {number}"
            try:
                parse_action(row["token"])
                # The frame paths, like an episode's, stay inside the rollout folder.
                paths = {v: inside(folder, row.get(v, f"{v}/{index:04d}.png"), f"{where}: {v}")
                         for v in views}
            except ActionParseError as e:
                raise ExportError(f"{where}: {e}") from None
            except EpisodeError as e:
                raise ExportError(str(e)) from None
            checked.append((where, row, paths))
        plan.append((folder, meta, checked, views))
    steps = 0
    with atomic_output(out, is_dir=True) as tmp:
        for folder, meta, checked, views in plan:
            instruction = meta.get("instruction") or meta.get("task_description") or meta.get("task", "")
            recorder = EpisodeRecorder(tmp / folder.name, {
                "task": task or meta.get("task_name") or meta.get("task", ""),
                "instruction": instruction, "policy": meta.get("policy") or "imported",
                "seed": meta.get("seed"), "cameras": views, "imported_from": str(folder),
                "source_format": FORMAT}, views=views)
            for index, (where, row, paths) in enumerate(checked):
                try:
                    frames = {v: read_rgb(path) for v, path in paths.items()}
                except FileNotFoundError as e:
                    raise ExportError(f"{where}: {e}") from None
                action = parse_action(row["token"])
                record = StepRecord(
                    step=index, token=action.token, kind=row.get("kind") or action.kind,
                    step_size=row.get("step_size"), source="policy",
                    time=float(row.get("time") or 0.0), ee_pose=tuple(row["ee_pose"]),
                    gripper_width=float(row["gripper_width"]), decision_wall_time=0.0,
                    info={"source": row.get("source") or meta.get("policy") or "imported",
                          "gripper_closed": row.get("gripper_closed")})
                recorder.on_decision(record, frames)
                recorder.on_step_end(record)
                steps += 1
            success = meta.get("success")
            recorder.close({"success": success, "reason": "imported", "steps": len(checked)},
                           status="finished" if meta.get("complete", True) else "interrupted")
    return {"episodes": len(plan), "steps": steps}
