"""Ranking latency of the RelaX-Former-like model with cached image features, text side included.

Run:  HF_HUB_OFFLINE=1 PYTHONPATH=. python bench/ranking.py [--threads 1] [--repeats 50] [--no-text]

Setup: the shipped default streams (EfficientNet 1280-d + 3×3 map tokens + 16 region tokens of
`retrieval.encoders.regions.REGION_DIM`; MiniLM 384-d text), untrained weights (latency does not depend on
them); a query's score takes the best of an image's 16 regions. Gallery image features are cached
(random arrays of the real shapes), embedded once per gallery (the one-time cost is printed too). One
instruction = two queries (target and receptacle modes).

Figures printed, median over `--repeats`:
- "cached": text features of the instruction already computed (e.g. memoised): query side of the model
  + one matmul + top-k (k = 10) + building the `Ranking` objects.
- "incl. text": also encodes the instruction's texts with the real MiniLM through the retriever's own path
  (`Featurizer.text_features`: instruction, standardized instruction, both phrases, noun phrases, in one
  call), every text new (both memos cleared each time), MiniLM in ONNX Runtime (the default); and the same
  with the old path, MiniLM in torch eager through sentence-transformers. The two alternate repeat by
  repeat in one process, so a busy machine slows both alike. The CLIP text tower is not timed here:
  offline it has no pretrained weights (≈70 ms per query for ViT-B-32 on this CPU per the project notes).
- "repeated instruction": the same instruction again (its texts memoised): what a second query costs.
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


def text_featurizer(cfg: RelaXFormerConfig, minilm):
    """The retriever's text side (`Featurizer.text_features`) over `minilm`, no image encoders."""
    from retrieval.features import FeatureSpec, Featurizer

    spec = FeatureSpec(effnet=None, sog=False, minilm=True, max_noun_phrases=cfg.max_noun_phrases)
    return Featurizer(spec, encoders={"minilm": minilm})


def random_text_features(cfg: RelaXFormerConfig, rng) -> dict[str, torch.Tensor]:
    """Features of one instruction in both modes, random (the "cached" figure: no encoder runs)."""
    p = cfg.max_noun_phrases
    out = {"mode": np.array([0, 1]), "np_mask": np.ones((2, p), bool),
           "minilm/instruction": rng.standard_normal((2, cfg.minilm_dim)),
           "minilm/standardized": rng.standard_normal((2, cfg.minilm_dim)),
           "minilm/phrase": rng.standard_normal((2, cfg.minilm_dim)),
           "minilm/np": rng.standard_normal((2, p, cfg.minilm_dim))}
    return to_torch({k: v.astype(np.float32) if v.dtype == np.float64 else v for k, v in out.items()})


def instruction(i: int) -> str:
    """The i-th of many distinct instructions of INSTRUCTION's shape (fresh text for every repeat)."""
    colours = ("red", "blue", "green", "yellow", "white", "black", "brown", "grey")
    things = ("mug", "bottle", "bowl", "book", "apple", "toy duck", "jar", "box")
    places = ("wooden table", "kitchen counter", "sofa", "desk", "shelf", "cabinet", "bed", "chair")
    c, t, f, g = colours[i % 8], things[i // 8 % 8], places[i // 64 % 8], places[(i + 3) % 8]
    return f"take the {c} {t} on the {f} and put it on the {colours[(i + 4) % 8]} {g} by the window"


def encode_instruction(featurizer, text: str, fresh: bool) -> dict[str, torch.Tensor]:
    """Both modes' text features of `text` (phrases extracted by the rules), every text encoded if `fresh`."""
    if fresh:
        featurizer._text_memo.clear()
        featurizer.minilm._memo.clear()
    return to_torch(featurizer.text_features([(text, "target", ""), (text, "receptacle", "")]))


def rank_once(model, feats, index: GalleryIndex, k=10) -> list[Ranking]:
    with torch.no_grad():
        q = model.embed_queries(feats)
        scores, idx = index.search(q, k, feats["mode"])
    return [Ranking(mode=m, items=tuple(Ranked(index.image_ids[i], s) for s, i in zip(sr, ir, strict=True)))
            for m, sr, ir in zip(("target", "receptacle"), scores.tolist(), idx.tolist(), strict=True)]


def _ms(fn) -> float:
    t = time.perf_counter()
    fn()
    return (time.perf_counter() - t) * 1e3


def median_ms(fn, repeats: int) -> float:
    fn()  # warm-up
    return statistics.median(_ms(fn) for _ in range(repeats))


def measure(threads: int = 1, repeats: int = 50, sizes=(100, 10_000), text: bool = True) -> list[dict]:
    """Median ranking latency per gallery size: cached text features; with MiniLM encoding every text (ONNX
    Runtime and torch eager, alternating); with the instruction's texts memoised."""
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    torch.set_num_threads(threads)
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    cfg = default_config()
    model = RelaXFormer(cfg).eval()
    paths = {}
    if text:
        from retrieval.encoders import MiniLM

        paths = {"onnx": text_featurizer(cfg, MiniLM(threads=threads, runtime="onnx")),
                 "torch": text_featurizer(cfg, MiniLM(threads=threads, runtime="torch"))}
        for featurizer in paths.values():  # warm-up: the ONNX export, first-call allocations
            encode_instruction(featurizer, instruction(0), fresh=True)
    cached = random_text_features(cfg, rng)
    rows, count = [], 1
    for n in sizes:
        feats = gallery_features(cfg, n, rng)
        t = time.perf_counter()
        emb = model.embed_split(feats, n, 256)
        build_s = time.perf_counter() - t
        index = GalleryIndex([f"img{i}" for i in range(n)], emb, mix=model.mix().detach())
        row = {"n": n, "cached_ms": median_ms(lambda index=index: rank_once(model, cached, index), repeats),
               "gallery_ms_per_image": build_s * 1e3 / n,
               "params_m": sum(p.numel() for p in model.parameters()) / 1e6}
        if paths:
            times: dict[str, list[float]] = {"onnx": [], "torch": [], "text_onnx": [], "text_torch": []}
            for _ in range(repeats):
                count += 1
                for name, featurizer in paths.items():  # alternate: the same load on both
                    text = instruction(count)
                    t = time.perf_counter()
                    q = encode_instruction(featurizer, text, fresh=True)
                    text_ms = (time.perf_counter() - t) * 1e3
                    times[name].append(text_ms + _ms(lambda q=q, index=index: rank_once(model, q, index)))
                    times[f"text_{name}"].append(text_ms)
            row.update({f"{k}_ms": statistics.median(v) for k, v in times.items()})
            row["repeat_ms"] = median_ms(lambda index=index, onnx=paths["onnx"]: rank_once(
                model, encode_instruction(onnx, INSTRUCTION, fresh=False), index), repeats)
        rows.append(row)
    return rows


def run(quick: bool = False, smoke: bool = False):
    """For `make bench` (bench/__main__.py); `smoke`: 100 images, 3 repeats."""
    from bench.figures import Figure

    figures = []
    sizes, repeats = ((100,), 3) if smoke else ((100, 10_000), 20 if quick else 50)
    for row in measure(repeats=repeats, sizes=sizes):
        n = row["n"]
        what = f"one instruction, both modes, cached image features, {row['params_m']:.1f}M-param model, 1 thread"
        figures.append(Figure("ranking", f"latency, cached text, {n} images", row["cached_ms"], "ms", what))
        if "onnx_ms" in row:
            fresh = f"median of {repeats} distinct instructions, every text encoded"
            figures += [
                Figure("ranking", f"latency incl. text, {n} images", row["onnx_ms"], "ms",
                       f"as above, plus the instruction's texts through MiniLM in ONNX Runtime; {fresh}"),
                Figure("ranking", f"latency incl. text, old torch path, {n} images", row["torch_ms"], "ms",
                       f"the same with MiniLM in torch eager (sentence-transformers), alternating with the "
                       f"above in one run; {fresh}"),
                Figure("ranking", f"latency, repeated instruction, {n} images", row["repeat_ms"], "ms",
                       "an instruction asked before: its texts come from the memo"),
            ]
            if n == sizes[0]:
                figures += [
                    Figure("ranking", "text encoding alone, ONNX Runtime", row["text_onnx_ms"], "ms",
                           f"one instruction's texts (both modes), MiniLM, 1 thread; {fresh}"),
                    Figure("ranking", "text encoding alone, old torch path", row["text_torch_ms"], "ms",
                           f"the same in torch eager, alternating; {fresh}"),
                ]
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
        if "onnx_ms" in row:
            line += (f" | +MiniLM ONNX {row['onnx_ms']:7.2f} ms | +MiniLM torch {row['torch_ms']:7.2f} ms"
                     f" | repeated {row['repeat_ms']:6.2f} ms")
        print(line + f" | gallery embedding (one-time) {row['gallery_ms_per_image']:.2f} ms/image")


if __name__ == "__main__":
    main()
