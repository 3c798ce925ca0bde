"""The `sft` export: one JSONL row per decision, the chat messages the
fine-tuned policy sees at inference (P_min, built by agent/minimal_prompt.py)
with the unit taken as the answer, and one terminal DONE row per successful
episode. The layout is documented, and kept stable, in docs/datasets.md."""

from __future__ import annotations

import json
import os
from pathlib import Path

from showharness_drake.agent.minimal_prompt import VIEW_ORDER, minimal_messages, recent_moves
from showharness_drake.data.episodes import Episode
from showharness_drake.data.export import (ExportError, atomic_output, every, prompt_actions,
                                           require_views)

DONE = "DONE"


def ordered_views(episode: Episode) -> list[str]:
    """The episode's cameras in P_min's image order (agentview, wrist), others after."""
    views = episode.views
    return [v for v in VIEW_ORDER if v in views] + [v for v in views if v not in VIEW_ORDER]


def llama_factory_turns(messages: list[dict]) -> list[dict]:
    """The same conversation in LLaMA-Factory's sharegpt layout: string
    contents with one `<image>` tag per image slot, in order."""
    turns = []
    for message in messages:
        text = "".join("<image>" if part["type"] == "image" else part["text"]
                       for part in message["content"])
        turns.append({"role": message["role"], "content": text})
    return turns


def sft_rows(episodes: list[Episode], base: Path, root: Path, track=every):
    """Every sample of `episodes`; image paths relative to `base` (the
    JSONL's folder), episode names relative to `root` (the exported folder)."""
    actions = prompt_actions(episodes)
    base = base.resolve()
    for episode in track(episodes):
        views = ordered_views(episode)
        name = _relative_name(episode.path, root)
        tokens = episode.tokens

        def row(step: int, answer: str, frames: list[Path], source: str,
                terminal: bool = False) -> dict:
            recent = recent_moves(tokens[:step])
            messages = minimal_messages(episode.instruction, recent, num_images=len(frames),
                                        actions=actions, answer=answer)
            return {"id": f"{name}#{step:04d}", "episode": name, "step": step,
                    "task": episode.task, "instruction": episode.instruction, "answer": answer,
                    "source": source, "terminal": terminal, "complete": episode.complete, "success": episode.success,
                    "actions": list(actions), "recent": recent, "views": views,
                    "images": [os.path.relpath(p.resolve(), base) for p in frames],
                    "messages": messages, "conversations": llama_factory_turns(messages)}

        for index, step in enumerate(episode.steps):
            yield row(index, step["token"], [episode.frame_path(step, v) for v in views],
                      episode.source(step))
        if episode.success and (not tokens or tokens[-1] != DONE):
            finals = [episode.final_frame_path(v) for v in views]
            if all(finals):
                source = episode.source(-1) if tokens else episode.metadata.get("policy", "")
                yield row(len(tokens), DONE, finals, source, terminal=True)


def export_sft(episodes: list[Episode], out: str | Path, root: str | Path, track=every) -> dict:
    """Write the JSONL file `out`; returns counts. `track` wraps the episodes'
    iteration (a progress bar)."""
    out = Path(out)
    if out.suffix != ".jsonl":
        raise ExportError(f"--out {out}: the sft export is one JSONL file; name it *.jsonl")
    require_views(episodes)
    counts = {"rows": 0, "episodes": len(episodes), "done_rows": 0}
    with atomic_output(out, is_dir=False) as tmp:
        with open(tmp, "w") as f:
            for row in sft_rows(episodes, out.parent, Path(root), track):
                f.write(json.dumps(row) + "\n")
                counts["rows"] += 1
                counts["done_rows"] += row["terminal"]
    return counts


def _relative_name(path: Path, root: Path) -> str:
    try:
        name = path.resolve().relative_to(root.resolve()).as_posix()
    except ValueError:
        name = path.name
    return name if name != "." else path.name
