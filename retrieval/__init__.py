"""fetchcarry's retrieval library: rank a home's pre-exploration images for a free-form instruction, per
mode (target object / receptacle), with a RelaX-Former-like model (Yashima, Korekata, Sugiura).

A library a notebook can import; it knows images, text and tensors only (no worlds/, skills/,
orchestrator/ or Ray). Modules:

- `losses`     DRC, InfoNCE, ReCo, UP-as-positive over one batched similarity matrix; `LOSSES` registry
- `metrics`    Recall@K and MRR, macro over environments (empty environments skipped)
- `text`       rule-based phrase extraction: target / receptacle phrase, "carry A to B", noun phrases
- `phrasers`   the `phraser` plugins: `rules` (text) and `llm` (an OpenAI-compatible endpoint, rules fallback)
- `endpoint`   the one small client for OpenAI-compatible endpoints: secret key, retries, concurrency, cache
- `vlm`        the `vlm` Dense Labeler verifier and the `vlm-captions` set-of-mark captioner
- `data`       reader of the dataset layout written by the worlds side
- `synth`      tiny synthetic datasets in that layout (coloured rectangles), for tests and benchmarks
- `encoders`   frozen encoders: EfficientNet-Lite0 (ImageNet), open_clip, MiniLM, segmentation overlay,
               regions, region captions; `encoders.runtime`: the backbone under ONNX Runtime (default) or torch
- `cache`      on-disk features keyed by (image content hash, encoder version), atomic writes
- `features`   FeatureSpec (which encoders) and Featurizer (images / instructions -> model inputs)
- `model`      RelaXFormer (ablatable streams, safetensors + JSON checkpoints) and GalleryIndex
- `train`      seeded training loop and evaluation (library functions; a trainer program calls them)
- `labeler`    Dense Labeler: unlabeled positives from a retriever's top-k and a verifier
- `oracle_visibility`  the `oracle-visibility` verifier (reads ground truth: an upper bound), apart from the rest
- `segmenters` the `rgbd` segmenter and what segmenters share; `oracle_masks`: the `oracle-masks` segmenter
               (ground-truth masks), in a module of its own
- `runs`       a training run: dataset dir + stream names -> checkpoint dir (atomic, seed-<n>/ for seeds)
- `evaluation` ranking a split with any scorer; label / visible-set protocols; mean ± std over seeds
- `ablation`   the paper's ablation as a table of variants (losses, streams removed)
- `figures`    Recall@K curves and the top-k grid (positive / unlabeled positive / negative) as PNGs
- `retriever`  the `clip` and `relaxformer` Retrievers of the plugin contract; `plugin` registers them
               (and the segmenters, phrasers, verifiers and captioner)
"""
