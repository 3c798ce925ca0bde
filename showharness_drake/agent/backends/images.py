"""Camera frames to the JPEG bytes a provider receives."""

from __future__ import annotations

import base64
import dataclasses
import hashlib

import cv2
import numpy as np


@dataclasses.dataclass(frozen=True)
class EncodedImage:
    view: str
    jpeg: bytes          # the exact bytes sent
    width: int
    height: int

    @property
    def sha256(self) -> str:
        return hashlib.sha256(self.jpeg).hexdigest()

    @property
    def base64(self) -> str:
        return base64.b64encode(self.jpeg).decode("ascii")

    @property
    def data_url(self) -> str:
        return "data:image/jpeg;base64," + self.base64

    @property
    def redacted(self) -> str:
        """What the request record shows instead of the image data."""
        return f"<jpeg sha256:{self.sha256} {self.width}x{self.height} omitted>"

    def record(self) -> dict:
        return {"view": self.view, "sha256": self.sha256, "width": self.width,
                "height": self.height, "bytes": len(self.jpeg)}


def resize_longest_side(rgb: np.ndarray, size: int | None) -> np.ndarray:
    """Shrink so the longest side is at most `size` pixels (aspect kept); a
    smaller frame is sent as it is (enlarging costs tokens and adds nothing);
    None keeps every frame's size."""
    if size is None:
        return rgb
    h, w = rgb.shape[:2]
    longest = max(h, w)
    if longest <= size:
        return rgb
    scale = size / longest
    new_w = max(1, round(w * scale))
    new_h = max(1, round(h * scale))
    return cv2.resize(rgb, (new_w, new_h), interpolation=cv2.INTER_AREA)


def encode_image(view: str, rgb: np.ndarray, size: int | None = 512,
                 quality: int = 90) -> EncodedImage:
    """Resize (longest side) and JPEG-encode an HxWx3 uint8 RGB frame."""
    rgb = np.ascontiguousarray(resize_longest_side(rgb, size))
    bgr = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    ok, buf = cv2.imencode(".jpg", bgr, [int(cv2.IMWRITE_JPEG_QUALITY), int(quality)])
    if not ok:
        raise ValueError(f"could not JPEG-encode image {view!r} of shape {rgb.shape}")
    h, w = rgb.shape[:2]
    return EncodedImage(view=view, jpeg=buf.tobytes(), width=int(w), height=int(h))
