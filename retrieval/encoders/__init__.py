"""Frozen feature encoders for the retrieval model's streams.

Every image encoder has a `version` string (what produced the features: model, weights, input size,
preprocessing; a cache never reuses features across versions), `dim`, and
`features(images, paths=None) -> {"global": float32 [N, D], optional "tokens": float32 [N, T, D]}` over
a list of uint8 H×W×3 arrays; `encode_images(images)` is its "global" part. Text encoders have `version`,
`dim` and `encode_texts(texts) -> float32 [N, D]` (L2-normalised). All run batched under `torch.no_grad`,
channels_last for convolutions, and leave `torch.set_num_threads` alone unless given `threads`.
"""

from retrieval.encoders.base import ImageEncoder, TextEncoder, content_hash
from retrieval.encoders.captions import CaptionEncoder
from retrieval.encoders.efficientnet import EfficientNetLite0
from retrieval.encoders.minilm import MiniLM
from retrieval.encoders.openclip import OpenCLIP
from retrieval.encoders.overlay import PathSegmenter, SegFileSegmenter, SegOverlay, overlay_masks
from retrieval.encoders.regions import RegionEncoder

__all__ = ["CaptionEncoder", "EfficientNetLite0", "ImageEncoder", "MiniLM", "OpenCLIP", "PathSegmenter",
           "RegionEncoder", "SegFileSegmenter", "SegOverlay",
           "TextEncoder", "content_hash", "overlay_masks"]
