"""Shared pieces of the encoders: the protocols, batching, preprocessing and thread control."""

from __future__ import annotations

import contextlib
import hashlib
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Protocol

import numpy as np
import torch
import torch.nn.functional as F

ENCODER_CODE_VERSION = "1"  # bump when preprocessing here changes: invalidates every cached feature


class ImageEncoder(Protocol):
    version: str
    dim: int

    def features(self, images: Sequence[np.ndarray],
                 paths: Sequence[Path | None] | None = None) -> dict[str, np.ndarray]: ...

    def encode_images(self, images: Sequence[np.ndarray]) -> np.ndarray: ...

    def content_key(self, image: np.ndarray, path: Path | None = None) -> str: ...


class TextEncoder(Protocol):
    version: str
    dim: int

    def encode_texts(self, texts: Sequence[str]) -> np.ndarray: ...


def content_hash(*arrays: np.ndarray) -> str:
    """sha256 over the arrays' shapes, dtypes and bytes: same pixels, same key, whatever the file format."""
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(f"{a.dtype.str}{a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()


@contextlib.contextmanager
def torch_threads(n: int | None) -> Iterator[None]:
    """Run with `n` intra-op threads, restoring the previous setting; None leaves it as it is."""
    if not n:
        yield
        return
    before = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def check_images(images: Sequence[np.ndarray]) -> None:
    for i, im in enumerate(images):
        if not (isinstance(im, np.ndarray) and im.dtype == np.uint8 and im.ndim == 3 and im.shape[2] == 3):
            desc = f"{im.dtype} {im.shape}" if isinstance(im, np.ndarray) else type(im).__name__
            raise ValueError(f"image {i}: expected uint8 H×W×3, got {desc}")


def to_batch(images: Sequence[np.ndarray], size: int, mean: Sequence[float], std: Sequence[float],
             channels_last: bool = True) -> torch.Tensor:
    """uint8 H×W×3 images -> normalised float [B, 3, size, size] (bilinear, antialiased resize)."""
    out = []
    for im in images:
        t = torch.from_numpy(np.ascontiguousarray(im)).permute(2, 0, 1).unsqueeze(0).float().div_(255)
        if t.shape[-2:] != (size, size):
            t = F.interpolate(t, size=(size, size), mode="bilinear", antialias=True, align_corners=False)
        out.append(t)
    x = torch.cat(out)
    x = (x - torch.tensor(mean).view(1, 3, 1, 1)) / torch.tensor(std).view(1, 3, 1, 1)
    return x.contiguous(memory_format=torch.channels_last) if channels_last else x


def batches(n: int, size: int) -> Iterator[slice]:
    for start in range(0, n, size):
        yield slice(start, min(n, start + size))


def file_sha256(path: Path | str, chunk: int = 1 << 20) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(chunk):
            h.update(block)
    return h.hexdigest()
