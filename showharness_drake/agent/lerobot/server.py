"""The policy server: runs in lerobot's own Python (>= 3.12), not the harness's.

    PYTHON server.py --checkpoint PATH --socket SOCK [--device cpu] [--space S] [--fps F]

Loads a lerobot-train checkpoint (its pretrained_model/ folder: config.json,
model.safetensors and the policy pre/post-processors) with lerobot's own
API, connects to the harness's Unix socket and answers its messages
(docs/lerobot_policy.md): ready (once), reset -> ok, observe -> action,
close. Imports only lerobot, torch, numpy and wire.py beside it.

The action space and the rate come from the dataset the checkpoint was
trained on (train_config.json's dataset root: meta/info.json's fps and the
`action` feature's names: x ... ee_pose, dx ... ee_delta, joint_1 ... joint),
unless --space / --fps say.
"""

import json
import socket
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import wire  # noqa: E402  (beside this file; no package import in this Python)


def dataset_facts(checkpoint: Path) -> dict:
    """fps and the action names of the training dataset, where the checkpoint says."""
    try:
        train = json.loads((checkpoint / "train_config.json").read_text())
        root = Path(train["dataset"]["root"])
        info = json.loads((root / "meta" / "info.json").read_text())
    except (OSError, KeyError, TypeError, ValueError):
        return {}
    names = (info.get("features", {}).get("action", {}) or {}).get("names") or []
    return {"fps": info.get("fps"), "names": names}


def space_of(names) -> str:
    """The export's action names (docs/datasets.md): x y z ..., dx dy dz ..., joint_1 ..."""
    first = str(names[0]).lower() if isinstance(names, list) and names else "x"
    return "ee_delta" if first == "dx" else "joint" if first.startswith("joint") else "ee_pose"


def main() -> int:
    args = wire.server_arguments()

    import numpy as np
    import torch
    from lerobot.common.control_utils import predict_action
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.policies.factory import get_policy_class, make_pre_post_processors

    checkpoint = Path(args.checkpoint)
    config = PreTrainedConfig.from_pretrained(checkpoint)
    config.device = args.device
    policy = get_policy_class(config.type).from_pretrained(checkpoint, config=config)
    policy.eval()
    pre, post = make_pre_post_processors(
        config, pretrained_path=str(checkpoint),
        preprocessor_overrides={"device_processor": {"device": args.device}})
    device = torch.device(args.device)
    images = [k for k in config.input_features if k.startswith("observation.images.")]
    state_dim = config.input_features["observation.state"].shape[0]
    facts = dataset_facts(checkpoint)

    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    sock.connect(args.socket)
    wire.send_message(sock, {"type": "ready", "version": wire.VERSION, "policy": config.type,
                             "fps": args.fps or facts.get("fps") or 10,
                             "space": args.space or space_of(facts.get("names")),
                             "images": images, "state_dim": state_dim})
    while True:
        header, blobs = wire.recv_message(sock)
        kind = header.get("type")
        try:
            if kind == "close":
                return 0
            if kind == "reset":
                policy.reset()
                wire.send_message(sock, {"type": "ok"})
            elif kind == "observe":
                observation = {"observation.state": np.asarray(header["state"][:state_dim],
                                                               dtype=np.float32)}
                for blob in header["blobs"]:
                    observation[blob["name"]] = np.frombuffer(
                        blobs[blob["name"]], dtype=np.uint8).reshape(blob["shape"])
                action = predict_action(observation, policy, device, pre, post, use_amp=False,
                                        task=header.get("task"))
                wire.send_message(sock, {"type": "action",
                                         "action": action.squeeze(0).cpu().tolist()})
            else:
                wire.send_message(sock, {"type": "error", "message": f"unknown message {kind!r}"})
        except Exception as e:  # the harness ends the episode with this reason
            wire.send_message(sock, {"type": "error", "message": f"{type(e).__name__}: {e}"})


if __name__ == "__main__":
    sys.exit(main())
