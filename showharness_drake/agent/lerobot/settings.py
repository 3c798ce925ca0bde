"""The lerobot policy's options from the command line, checked before a run.

    lerobot:PATH                       the checkpoint folder
    lerobot:PATH,space=ee_delta,fps=5  overrides of what the checkpoint says
    lerobot:PATH,timeout=5,max_steps=300,startup=120
    lerobot:PATH,server=my_server.py       a server of your own speaking the protocol

The interpreter comes from --lerobot-python (sim, eval) or the environment
variable SHOWHARNESS_LEROBOT_PYTHON, read when the option is parsed.
"""

from __future__ import annotations

import dataclasses
import math
import os
from pathlib import Path

from showharness_drake.agent.lerobot.policy import LeRobotOptions
from showharness_drake.agent.lerobot.process import check_python
from showharness_drake.targets import SPACES

PYTHON_ENV = "SHOWHARNESS_LEROBOT_PYTHON"
_FIELDS = {"space": "space", "fps": "fps", "timeout": "call_timeout",
           "startup": "startup_timeout", "max_steps": "max_steps", "device": "device",
           "server": "server"}


def lerobot_arg(text: str) -> LeRobotOptions:
    path, *words = text.split(",")
    if not path:
        raise ValueError("name the checkpoint folder, e.g. lerobot:runs/act/checkpoints/last/"
                         "pretrained_model")
    values = {}
    for word in words:
        key, eq, value = word.partition("=")
        if not eq or key not in _FIELDS:
            raise ValueError(f"lerobot:{text}: {word!r} is not one of "
                             f"{', '.join(k + '=' for k in _FIELDS)}")
        values[_FIELDS[key]] = value
    try:
        for name in ("fps", "call_timeout", "startup_timeout"):
            if name in values:
                values[name] = float(values[name])
        if "max_steps" in values:
            values["max_steps"] = int(values["max_steps"])
    except ValueError as e:
        raise ValueError(f"lerobot:{text}: {e}") from None
    return lerobot_options(LeRobotOptions(path=path, python=os.environ.get(PYTHON_ENV, ""),
                                          **values))


def lerobot_options(options: LeRobotOptions) -> LeRobotOptions:
    """`options` checked (ValueError naming the field), the interpreter filled in."""
    if not options.path:
        raise ValueError("name the checkpoint folder: --policy lerobot:PATH")
    python = options.python or os.environ.get(PYTHON_ENV, "")
    check_python(python)
    if not Path(options.path).is_dir():
        raise ValueError(f"lerobot:{options.path}: no such checkpoint folder")
    if options.server and not Path(options.server).is_file():
        raise ValueError(f"lerobot server={options.server}: no such file")
    if options.space and options.space not in SPACES:
        raise ValueError(f"space={options.space}: choose one of {', '.join(SPACES)}")
    for name, low in (("fps", 0.0), ("call_timeout", 0.0), ("startup_timeout", 0.0)):
        value = getattr(options, name)
        if not (math.isfinite(value) and value >= low) or (name != "fps" and value == 0):
            raise ValueError(f"lerobot {name}={value}: needs a positive number")
    if options.max_steps <= 0:
        raise ValueError(f"lerobot max_steps={options.max_steps}: needs a positive number")
    return dataclasses.replace(options, python=python)
