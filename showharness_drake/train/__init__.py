"""The fine-tuned mode: LoRA-train a small open VLM (Qwen3.5) to predict one
semantic unit per decision from P_min, and drive the robot with it.

    samples.py   demonstrations -> (P_min messages, views, target unit) samples
    config.py    every training choice, with the paper's defaults (YAML or flags)
    model.py     loading a checkpoint and its processor (no torchvision needed),
                 LoRA wrapping, and the tiny checkpoint tests and bench train
    collate.py   samples -> model inputs; the loss covers the answer tokens only
    loop.py      the training loop: checkpoints, resume, held-out accuracy, curves
    scoring.py   exact scoring of every allowed unit (the policy's decoder)
    policy.py    the `ft` policy
    merge.py     fold the adapter into the weights (the safe way to serve it)

DAgger-style relabelling and vision pretraining are experiments of the tiny
bench and live beside it (bench/ft_dagger.py, bench/ft_vision_pretrain.py).

Everything that needs torch lives behind `require_ft()`: torch, transformers
and peft come with the optional extra `.[ft]`.
"""

from showharness_drake.extras import install_hint

FT_INSTALL_HINT = install_hint("ft")


class FtUnavailableError(RuntimeError):
    """torch / transformers / peft are not installed."""


def require_ft() -> None:
    try:
        import peft  # noqa: F401
        import torch  # noqa: F401
        import transformers  # noqa: F401
    except ImportError as e:
        raise FtUnavailableError(f"the fine-tuned mode needs {e.name}: {FT_INSTALL_HINT}") from None
