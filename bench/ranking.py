"""Ranking latency of the RelaX-Former-like model with cached features.

Run:  HF_HUB_OFFLINE=1 PYTHONPATH=. python bench/ranking.py [--threads 1] [--repeats 50] [--no-text]

Setup: the shipped default streams (EfficientNet 1280-d + 3×3 map tokens + 16 region tokens of
`retrieval.encoders.regions.REGION_DIM`; MiniLM 384-d text), untrained weights (latency does not depend on
them); a query's score takes the best of an image's 16 regions. Gallery image features are cached
(random arrays of the real shapes), embedded once per gallery (the one-time cost is printed too). One
instruction = two queries (target and receptacle modes).

Figures printed, median over `--repeats`:
- "cached": text features of the instruction already computed (e.g. memoised): query side of the model
  + one matmul + top-k (k = 10) + building the `Ranking` objects.
- "+MiniLM": also encodes the instruction's text fields with the real MiniLM (instruction, standardized
  instruction, both phrases, noun phrases, in one batch). The CLIP text tower is not timed here: offline
  it has no pretrained weights (≈70 ms per query for ViT-B-32 on this CPU per the project notes).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np
import torch

from plugins.types import Ranked, Ranking
from retrieval.features import to_torch
from retrieval.model import GalleryIndex, RelaXFormer, RelaXFormerConfig
from retrieval.text import parse

INSTRUCTION = "take the red mug on the wooden table and put it on the white cabinet by the window"


def default_config() -> RelaXFormerConfig:
    from retrieval.encoders.regions import REGION_DIM

    return RelaXFormerConfig(clip_image_dim=0, clip_text_dim=0, sog_dim=0, effnet_tokens=9, region_dim=REGION_DIM,
                             max_regions=16)


def gallery_features(cfg: RelaXFormerConfig, n: int, rng: np.random.Generator) -> dict[str, torch.Tensor]:
    f = {"effnet": rng.standard_normal((n, cfg.effnet_dim)),
         "effnet_tokens": rng.standard_normal((n, cfg.effnet_tokens, cfg.effnet_dim)),
         "regions": rng.standard_normal((n, cfg.max_regions, cfg.region_dim)),
         "region_mask": (rng.random((n, cfg.max_regions)) < 0.6)}
    return to_torch({k: v.astype(np.float32) for k, v in f.items()})


def text_features(cfg: RelaXFormerConfig, minilm, rng) -> dict[str, torch.Tensor]:
    """Features of one instruction in both modes; MiniLM real when given, CLIP text random (see above)."""
    p = parse(INSTRUCTION)
    nps = list(p.noun_phrases[: cfg.max_noun_phrases])
    texts = [p.instruction, p.standardized, p.target_phrase, p.receptacle_phrase, *nps]
    if minilm is not None:
        emb = np.asarray(minilm.encode_texts(texts), np.float32)
    else:
        emb = rng.standard_normal((len(texts), cfg.minilm_dim)).astype(np.float32)
    mask = [[i < len(nps) for i in range(cfg.max_noun_phrases)]] * 2
    out = {"mode": np.array([0, 1]), "np_mask": np.array(mask)}
    npv = np.zeros((2, cfg.max_noun_phrases, cfg.minilm_dim), np.float32)
    npv[:, : len(nps)] = emb[4:]
    out.update({"minilm/instruction": emb[[0, 0]], "minilm/standardized": emb[[1, 1]],
                "minilm/phrase": emb[[2, 3]], "minilm/np": npv})
    return to_torch(out)


def rank_once(model, feats, index: GalleryIndex, k=10) -> list[Ranking]:
    with torch.no_grad():
        q = model.embed_queries(feats)
        scores, idx = index.search(q, k, feats["mode"])
    return [Ranking(mode=m, items=tuple(Ranked(index.image_ids[i], s) for s, i in zip(sr, ir, strict=True)))
            for m, sr, ir in zip(("target", "receptacle"), scores.tolist(), idx.tolist(), strict=True)]


def median_ms(fn, repeats: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t) * 1e3)
    return statistics.median(times)


def measure(threads: int = 1, repeats: int = 50, sizes=(100, 10_000), text: bool = True) -> list[dict]:
    """Median ranking latency per gallery size: cached text features, and with MiniLM encoding."""
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    torch.set_num_threads(threads)
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    cfg = default_config()
    model = RelaXFormer(cfg).eval()
    minilm = None
    if text:
        from retrieval.encoders import MiniLM

        minilm = MiniLM(threads=threads)
    cached = text_features(cfg, None, rng)
    rows = []
    for n in sizes:
        feats = gallery_features(cfg, n, rng)
        t = time.perf_counter()
        emb = model.embed_split(feats, n, 256)
        build_s = time.perf_counter() - t
        index = GalleryIndex([f"img{i}" for i in range(n)], emb, mix=model.mix().detach())
        row = {"n": n, "cached_ms": median_ms(lambda index=index: rank_once(model, cached, index), repeats),
               "gallery_ms_per_image": build_s * 1e3 / n,
               "params_m": sum(p.numel() for p in model.parameters()) / 1e6}
        if minilm is not None:
            row["minilm_ms"] = median_ms(lambda index=index: rank_once(model, text_features(cfg, minilm, rng), index),
                                         max(5, repeats // 5))
        rows.append(row)
    return rows


def run(quick: bool = False):
    """For `make bench` (bench/__main__.py)."""
    from bench.figures import Figure

    figures = []
    for row in measure(repeats=20 if quick else 50):
        what = f"one instruction, both modes, cached image features, {row['params_m']:.1f}M-param model, 1 thread"
        figures.append(Figure("ranking", f"latency, {row['n']} images", row["cached_ms"], "ms", what))
        if "minilm_ms" in row:
            figures.append(Figure("ranking", f"latency incl. MiniLM text, {row['n']} images", row["minilm_ms"],
                                  "ms", "as above, plus encoding the instruction's texts with MiniLM"))
    return figures


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=50)
    ap.add_argument("--sizes", type=int, nargs="+", default=[100, 10_000])
    ap.add_argument("--no-text", action="store_true", help="skip the MiniLM timing")
    args = ap.parse_args()
    print(f"torch {torch.__version__}, threads {args.threads}, repeats {args.repeats}")
    for row in measure(args.threads, args.repeats, args.sizes, not args.no_text):
        line = f"N={row['n']:>6}: cached {row['cached_ms']:7.2f} ms per instruction (2 modes)"
        if "minilm_ms" in row:
            line += f" | +MiniLM {row['minilm_ms']:7.2f} ms"
        print(line + f" | gallery embedding (one-time) {row['gallery_ms_per_image']:.2f} ms/image")


if __name__ == "__main__":
    main()
