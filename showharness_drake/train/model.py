"""Loading a Qwen3.5 checkpoint for the fine-tuned mode, and the processor
that turns P_min messages and views into model inputs.

The processor is built here from its two parts, the tokenizer (with its chat
template) and Qwen2-VL's PIL image processor: transformers' AutoProcessor
needs torchvision for Qwen3.5 and, without it, quietly returns a bare
tokenizer. `write_tiny_checkpoint` makes a small randomly initialised model
of the same architecture in a folder, so tests and bench go through the very
from_pretrained calls a real checkpoint does.
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import cv2
import numpy as np
import torch
from transformers import (AutoTokenizer, PreTrainedTokenizerFast, Qwen3_5Config,
                          Qwen3_5ForConditionalGeneration)
from transformers.models.qwen2_vl.image_processing_pil_qwen2_vl import Qwen2VLImageProcessorPil

TINY_CHAT_TEMPLATE = Path(__file__).with_name("tiny_chat_template.jinja")
IMAGE_PAD, VISION_START, VISION_END = "<|image_pad|>", "<|vision_start|>", "<|vision_end|>"
END_OF_TURN = "<|im_end|>"
SPECIAL_TOKENS = ("<|endoftext|>", "<|im_start|>", END_OF_TURN, VISION_START, VISION_END,
                  IMAGE_PAD, "<|video_pad|>")
# "All language-model linear layers": attention (full and linear) and MLP
# projections of the text decoder; the vision tower, its merger (the
# projector) and the output head stay frozen.
LORA_TARGETS = (r".*language_model\.layers\.\d+\.(self_attn\.(q|k|v|o)_proj|"
                r"linear_attn\.(in_proj_qkv|in_proj_z|in_proj_b|in_proj_a|out_proj)|"
                r"mlp\.(gate|up|down)_proj)")


class CheckpointError(ValueError):
    """The base model cannot be loaded (missing or not a Qwen3.5 checkpoint)."""


@dataclasses.dataclass
class Processor:
    """P_min messages + RGB views -> input ids, image patches and the token
    ids of an answer. The prompt and the answer are tokenised separately and
    joined, in training and in scoring alike, so both see the same ids."""

    tokenizer: PreTrainedTokenizerFast
    image_processor: Qwen2VLImageProcessorPil
    image_size: int

    @property
    def image_token_id(self) -> int:
        return self.tokenizer.convert_tokens_to_ids(IMAGE_PAD)

    @property
    def pad_token_id(self) -> int:
        tok = self.tokenizer
        return tok.pad_token_id if tok.pad_token_id is not None else tok.eos_token_id

    def prompt_text(self, messages: list[dict]) -> str:
        return self.tokenizer.apply_chat_template(messages, tokenize=False,
                                                  add_generation_prompt=True, enable_thinking=False)

    def encode_prompt(self, messages: list[dict], images: list[np.ndarray]) -> dict:
        """input_ids [L], mm_token_type_ids [L], pixel_values, image_grid_thw."""
        text = self.prompt_text(messages)
        if text.count(IMAGE_PAD) != len(images):
            raise ValueError(f"the prompt has {text.count(IMAGE_PAD)} image slots for "
                             f"{len(images)} images")
        out = {}
        if images:
            out = self.encode_views(images)
            merge = self.image_processor.merge_size ** 2
            pieces = text.split(IMAGE_PAD)
            text = pieces[0] + "".join(IMAGE_PAD * int(grid.prod() // merge) + piece
                                       for grid, piece in zip(out["image_grid_thw"], pieces[1:]))
        ids = torch.tensor(self.tokenizer(text, add_special_tokens=False)["input_ids"])
        out["input_ids"] = ids
        out["mm_token_type_ids"] = (ids == self.image_token_id).long()
        return out

    def encode_views(self, images: list[np.ndarray]) -> dict:
        """pixel_values and image_grid_thw of the views, resized to image_size."""
        resized = [cv2.resize(np.asarray(im), (self.image_size, self.image_size),
                              interpolation=cv2.INTER_AREA) for im in images]
        vision = self.image_processor(images=resized, return_tensors="pt")
        return {"pixel_values": vision["pixel_values"], "image_grid_thw": vision["image_grid_thw"]}

    def answer_ids(self, unit: str) -> list[int]:
        """The answer turn's tokens: the unit, then the end of the turn."""
        return self.tokenizer(unit + END_OF_TURN, add_special_tokens=False)["input_ids"]

    def save(self, folder: Path) -> None:
        self.tokenizer.save_pretrained(folder)
        self.image_processor.save_pretrained(folder)


def checkpoint_folder(model: str) -> Path:
    """A local folder, or the local hub cache's snapshot of a hub id."""
    path = Path(model).expanduser()
    if path.is_dir():
        return path
    if "/" in model and not path.exists():
        try:
            from huggingface_hub import snapshot_download
            return Path(snapshot_download(model, local_files_only=True))
        except Exception:
            pass
    raise CheckpointError(
        f"--model {model}: no checkpoint there. Nothing is downloaded here: put the checkpoint "
        f"folder (config.json, *.safetensors, tokenizer and preprocessor files) at a local path "
        f"and pass that path, or place it in the Hugging Face cache "
        f"({os.environ.get('HF_HOME', '~/.cache/huggingface')}/hub) so that '{model}' resolves offline")


def load_processor(model: str | Path, image_size: int) -> Processor:
    folder = checkpoint_folder(str(model))
    tokenizer = AutoTokenizer.from_pretrained(folder)
    if IMAGE_PAD not in tokenizer.get_vocab():
        raise CheckpointError(f"{folder}: the tokenizer has no {IMAGE_PAD} token; not a Qwen3.5 VLM")
    image_processor = Qwen2VLImageProcessorPil.from_pretrained(folder)
    return Processor(tokenizer, image_processor, image_size)


def load_base_model(model: str | Path, dtype=torch.float32, device: str = "cpu"):
    folder = checkpoint_folder(str(model))
    config = json.loads((folder / "config.json").read_text()) if (folder / "config.json").is_file() else {}
    if config.get("model_type") != "qwen3_5":
        raise CheckpointError(f"{folder}: expected a Qwen3.5 checkpoint (model_type qwen3_5), "
                              f"found {config.get('model_type')!r}")
    return Qwen3_5ForConditionalGeneration.from_pretrained(folder, dtype=dtype).to(device)


def add_lora(model, rank: int, alpha: int, dropout: float, modules_to_save: list[str] = ()):
    from peft import LoraConfig, get_peft_model
    return get_peft_model(model, LoraConfig(r=rank, lora_alpha=alpha, lora_dropout=dropout,
                                            target_modules=LORA_TARGETS, bias="none",
                                            modules_to_save=list(modules_to_save) or None))


def parameter_counts(model) -> tuple[int, int]:
    """(trainable, total) parameters."""
    trainable = sum(p.numel() for p in model.parameters() if p.requires_grad)
    return trainable, sum(p.numel() for p in model.parameters())


# -- the tiny checkpoint of tests and bench ------------------------------------------------

def qwen3_5_2b_config(vocab_size: int = 248320) -> Qwen3_5Config:
    """The shape of Qwen3.5-2B (24 layers, hidden 2048, 3 linear-attention
    layers to each full one, a 24-deep vision tower), for parameter counts."""
    return Qwen3_5Config(
        text_config=dict(vocab_size=vocab_size, hidden_size=2048, intermediate_size=6144,
                         num_hidden_layers=24, num_attention_heads=8, num_key_value_heads=2,
                         head_dim=256, linear_key_head_dim=128, linear_value_head_dim=128,
                         linear_num_key_heads=16, linear_num_value_heads=16,
                         tie_word_embeddings=True,
                         rope_parameters=_rope(256)),
        vision_config=dict(depth=24, hidden_size=1024, intermediate_size=4096, num_heads=16,
                           out_hidden_size=2048, num_position_embeddings=2304),
        tie_word_embeddings=True)


def _rope(head_dim: int) -> dict:
    """Multimodal RoPE over a quarter of each head, split between time, height
    and width ([11, 11, 10] for Qwen3.5's 256-wide heads)."""
    rotary_half = head_dim // 8
    third = -(-rotary_half // 3)
    return {"rope_type": "default", "rope_theta": 10000000.0, "partial_rotary_factor": 0.25,
            "mrope_section": [third, third, rotary_half - 2 * third], "mrope_interleaved": True}


def train_tokenizer(texts: list[str], vocab_size: int) -> PreTrainedTokenizerFast:
    """A byte-level BPE tokenizer trained on `texts`, with Qwen's special tokens."""
    from tokenizers import Tokenizer, decoders, models, pre_tokenizers, trainers
    tok = Tokenizer(models.BPE())
    tok.pre_tokenizer = pre_tokenizers.ByteLevel(add_prefix_space=False)
    tok.decoder = decoders.ByteLevel()
    tok.train_from_iterator(texts, trainers.BpeTrainer(
        vocab_size=vocab_size, special_tokens=list(SPECIAL_TOKENS), show_progress=False,
        initial_alphabet=pre_tokenizers.ByteLevel.alphabet()))
    wrapped = PreTrainedTokenizerFast(tokenizer_object=tok, eos_token=END_OF_TURN,
                                      pad_token="<|endoftext|>")
    wrapped.chat_template = TINY_CHAT_TEMPLATE.read_text()
    return wrapped


# Mamba-2's range for the linear-attention time step: per-token decays
# exp(-A * dt) that remember tens to thousands of tokens.
DT_RANGE = (0.001, 0.1)


def init_linear_attention_decays(model, dt_range: tuple[float, float] = DT_RANGE) -> int:
    """Set every Gated DeltaNet layer's dt_bias as Mamba-2 initialises it:
    the inverse softplus of a time step drawn log-uniform in `dt_range`.
    transformers starts dt_bias at ones (softplus 1.3), which with A of
    0.01-16 makes most heads forget within a token or two, leaving every
    look-back (the recent moves, some 200 tokens before the answer) to the
    full-attention layers. Returns the number of layers set."""
    from transformers.models.qwen3_5.modeling_qwen3_5 import Qwen3_5GatedDeltaNet
    low, high = np.log(dt_range[0]), np.log(dt_range[1])
    layers = 0
    for module in model.modules():
        if isinstance(module, Qwen3_5GatedDeltaNet):
            dt = torch.exp(torch.empty_like(module.dt_bias).uniform_(low, high))
            with torch.no_grad():
                module.dt_bias.copy_(dt + torch.log(-torch.expm1(-dt)))    # softplus^-1(dt)
            layers += 1
    return layers


def write_tiny_checkpoint(folder: str | Path, texts: list[str], hidden: int = 64, layers: int = 4,
                          vocab_size: int = 512, seed: int = 0, vision_depth: int = 1,
                          vision_hidden: int = 32, patch_size: int = 16,
                          full_attention_every: int = 4, mamba_dt_init: bool = True) -> Path:
    """A randomly initialised Qwen3.5 VLM (a full-attention layer after every
    three linear-attention ones, as in the real model; `full_attention_every`
    2 for one to one), a tokenizer trained on `texts` and an image processor
    with the vision tower's patch size and a 2 x 2 merge, saved like a hub
    checkpoint. Each merged token covers 2 * patch_size pixels square: the
    defaults (one 32-wide layer, 16 px patches) keep tests fast; smaller
    patches give more tokens per view. `mamba_dt_init` (default) starts the
    linear-attention decays as Mamba-2 does (`init_linear_attention_decays`)."""
    if vision_hidden % 16:
        raise ValueError(f"vision_hidden must be a multiple of 16 (16-wide heads), got {vision_hidden}")
    folder = Path(folder)
    tokenizer = train_tokenizer(texts, vocab_size)
    ids = tokenizer.convert_tokens_to_ids
    heads, head_dim = 4, hidden // 4 * 2
    config = Qwen3_5Config(
        text_config=dict(vocab_size=len(tokenizer), hidden_size=hidden, intermediate_size=2 * hidden,
                         num_hidden_layers=layers, num_attention_heads=heads, num_key_value_heads=2,
                         head_dim=head_dim, linear_key_head_dim=hidden // 4,
                         linear_value_head_dim=hidden // 4, linear_num_key_heads=2,
                         linear_num_value_heads=4, max_position_embeddings=4096,
                         full_attention_interval=full_attention_every,
                         rope_parameters=_rope(head_dim), pad_token_id=ids("<|endoftext|>"),
                         eos_token_id=ids(END_OF_TURN)),
        vision_config=dict(depth=vision_depth, hidden_size=vision_hidden,
                           intermediate_size=2 * vision_hidden, num_heads=vision_hidden // 16,
                           patch_size=patch_size, spatial_merge_size=2, temporal_patch_size=2,
                           out_hidden_size=hidden, num_position_embeddings=256),
        image_token_id=ids(IMAGE_PAD), video_token_id=ids("<|video_pad|>"),
        vision_start_token_id=ids(VISION_START), vision_end_token_id=ids(VISION_END))
    torch.manual_seed(seed)
    model = Qwen3_5ForConditionalGeneration(config)
    if mamba_dt_init:
        init_linear_attention_decays(model)
    model.save_pretrained(folder)
    tokenizer.save_pretrained(folder)
    Qwen2VLImageProcessorPil(patch_size=patch_size, temporal_patch_size=2, merge_size=2,
                             min_pixels=32 * 32, max_pixels=512 * 512).save_pretrained(folder)
    return folder
