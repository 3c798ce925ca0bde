"""A policy process that speaks the real protocol (agent/lerobot/wire.py) and
answers scripted targets instead of a trained network's: what the harness
sees of a LeRobot policy server, without lerobot (this is the suite's
Python). Started by the harness exactly as the real server.py is:

    PYTHON lerobot_policy_server.py --checkpoint FOLDER --socket SOCK [...]

FOLDER/script.json says what to do:
    {"space": "ee_pose", "fps": 10, "images": ["observation.images.agentview"],
     "up": [0.0, 0.0, 0.08], "up_steps": 5,     # rise from the first pose, in steps
     "to": [x, y, z],                          # then hold this point as the target
     "joints": [q1, ...],                      # space joint: hold these joints
     "fail": {"at": N, "how": "crash" | "hang" | "garbage" | "bad_action" | "error"}}
Every observe it got goes to FOLDER/received.jsonl (state, image shapes), so a
test can check what the harness sent.
"""

import json
import os
import socket
import sys
import time
from pathlib import Path

from showharness_drake.agent.lerobot import wire


def main() -> int:
    args = wire.server_arguments()
    folder = Path(args.checkpoint)
    script = json.loads((folder / "script.json").read_text())
    fail = script.get("fail", {})
    if fail.get("how") == "no_connect":
        time.sleep(3600)
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    sock.connect(args.socket)
    space = args.space or script.get("space", "ee_pose")
    wire.send_message(sock, {"type": "ready", "version": wire.VERSION, "policy": "scripted",
                             "fps": args.fps or script.get("fps", 10), "space": space,
                             "images": script.get("images", [])})
    start, count = None, 0
    log = open(folder / "received.jsonl", "a")
    while True:
        header, blobs = wire.recv_message(sock)
        if header["type"] == "close":
            return 0
        if header["type"] == "reset":
            wire.send_message(sock, {"type": "ok"})
            continue
        log.write(json.dumps({"step": header["step"], "state": header["state"],
                              "images": {b["name"]: b["shape"] for b in header["blobs"]},
                              "bytes": {n: len(v) for n, v in blobs.items()}}) + "\n")
        log.flush()
        count += 1
        if fail.get("at") == count:
            how = fail["how"]
            if how == "crash":
                print("scripted crash: the policy fell over", file=sys.stderr, flush=True)
                os._exit(3)
            if how == "hang":
                time.sleep(3600)
            if how == "garbage":
                sock.sendall(b"\x00\x00\x00\x0anot json!!")
                time.sleep(3600)
            if how == "bad_action":
                wire.send_message(sock, {"type": "action", "action": [0.1, "up"]})
                continue
            if how == "error":
                wire.send_message(sock, {"type": "error", "message": "RuntimeError: CUDA out of memory"})
                continue
        state = header["state"]
        if start is None:
            start = state[:6]
        up, n = script.get("up", [0, 0, 0]), script.get("up_steps", 0)
        if count <= n:
            pose = [start[i] + up[i] * count / n for i in range(3)] + start[3:6]
        else:
            pose = list(script.get("to", start[:3])) + start[3:6]
        width = script.get("width", 0.08)
        if space == "joint":
            action = list(script["joints"]) + [width]
        elif space == "ee_delta":
            action = [pose[i] - state[i] for i in range(3)] + [0.0, 0.0, 0.0, width]
        else:
            action = pose + [width]
        wire.send_message(sock, {"type": "action", "action": action})


if __name__ == "__main__":
    sys.exit(main())
