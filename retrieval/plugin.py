"""fetchcarry plugin: the retrievers and segmenters of this library (`retrieval = "retrieval.plugin"` in
the `fetchcarry.plugins` entry-point group).

Configs (JSON, merged over the defaults below by the registry):
- retriever clip:        arch | model_cfg, pretrained (local weights file or null = random init), seed,
                         image_root, cache_dir, threads
- retriever relaxformer: checkpoint (directory; default: the checkpoint shipped in
                         `retrieval/checkpoints/default/`, trained as its provenance.json says), image_root,
                         cache_dir, threads, segmenter (a segmenter name or {"name", "config"} the region and
                         overlay streams use when serving; default `rgbd`, which reads no ground truth;
                         null: the one the checkpoint was trained with — the shipped one's is `oracle-masks`)
- segmenter oracle-masks: min_pixels, root (see `retrieval.oracle_masks.OracleMasks`)
- segmenter rgbd:         fov_y, floor_height, jump, concave, colour, wall_height, wall_width, min_pixels,
                          grow (see `retrieval.segmenters.RGBDSegmenter`)
- phraser rules:          none (`retrieval.text.parse`); phraser llm: the endpoint keys below
- verifier score:         quantile; verifier oracle-visibility: none; verifier vlm: max_side + endpoint keys
- captioner vlm-captions: max_side + endpoint keys
- endpoint keys (`retrieval.endpoint.EndpointConfig`): base_url, model, api_key or api_key_env, timeout,
  retries, backoff, max_backoff, concurrency, cache_dir, max_tokens, temperature; base_url / model / key
  default to FETCHCARRY_LLM_* (phraser llm) or FETCHCARRY_VLM_* (vlm, vlm-captions) environment variables
- both retrievers also take `phraser`: a phraser name or {"name": ..., "config": {...}} (default rules)

Importing this module is cheap (no torch): the registry imports every plugin at start, and the
retrievers' modules load only when a factory runs.
"""

from __future__ import annotations

import inspect
from pathlib import Path
from typing import Any

from plugins import PluginError, Provided, hookimpl

__version__ = "0.1.0"

DEFAULT_CHECKPOINT = Path(__file__).resolve().parent / "checkpoints" / "default"

CLIP_DEFAULTS: dict[str, Any] = {"arch": "ViT-B-32", "model_cfg": None, "pretrained": None, "seed": 0,
                                 "image_root": "", "cache_dir": None, "threads": None, "phraser": "rules"}
RELAXFORMER_DEFAULTS: dict[str, Any] = {"checkpoint": None, "image_root": "", "cache_dir": None,
                                        "threads": None, "phraser": "rules", "segmenter": "rgbd"}


def _build(cls, name: str, config: dict[str, Any], role: str = "retriever"):
    allowed = set(inspect.signature(cls.__init__).parameters) - {"self", "encoders"}
    unknown = sorted(set(config) - allowed)
    if unknown:
        raise PluginError(f"{role} {name}: unknown config keys {unknown}; allowed: {sorted(allowed)}")
    return cls(**config)


def make_clip(config: dict[str, Any]):
    from retrieval.retriever import ClipRetriever

    return _build(ClipRetriever, "clip", config)


def make_relaxformer(config: dict[str, Any]):
    from retrieval.retriever import RelaXFormerRetriever

    if not config.get("checkpoint"):
        if not (DEFAULT_CHECKPOINT / "config.json").is_file():
            raise PluginError("retriever relaxformer: no 'checkpoint' given and the shipped default "
                              f"({DEFAULT_CHECKPOINT}) is missing")
        config = {**config, "checkpoint": str(DEFAULT_CHECKPOINT)}
    return _build(RelaXFormerRetriever, "relaxformer", config)


@hookimpl
def fetchcarry_retrievers() -> list[Provided]:
    return [
        Provided("clip", make_clip, "zero-shot open_clip: mode phrase vs image cosine",
                 defaults=CLIP_DEFAULTS),
        Provided("relaxformer", make_relaxformer, "RelaX-Former-like model (regions + whole-image streams); "
                 "the shipped checkpoint unless config.checkpoint names another", defaults=RELAXFORMER_DEFAULTS),
    ]


def make_oracle_masks(config: dict[str, Any]):
    from retrieval.oracle_masks import OracleMasks

    return _build(OracleMasks, "oracle-masks", config, role="segmenter")


def make_rgbd(config: dict[str, Any]):
    from retrieval.segmenters import RGBDSegmenter

    return _build(RGBDSegmenter, "rgbd", config, role="segmenter")


@hookimpl
def fetchcarry_segmenters() -> list[Provided]:
    return [
        Provided("oracle-masks", make_oracle_masks,
                 "oracle: the simulator's instance masks (ground truth), class- and identity-agnostic",
                 defaults={"min_pixels": 8, "root": ""}),
        Provided("rgbd", make_rgbd, "RGB + depth only: floor/wall removal, depth jumps, concave creases, "
                 "colour edges, connected components"),
    ]


def make_rule_phraser(config: dict[str, Any]):
    from retrieval.phrasers import RulePhraser

    return _build(RulePhraser, "rules", config, role="phraser")


def make_llm_phraser(config: dict[str, Any]):
    from retrieval.phrasers import LLMPhraser

    return _endpoint_plugin(LLMPhraser, config)


def _endpoint_plugin(cls, config: dict[str, Any]):
    """An endpoint plugin; its config mistakes (no base URL, unknown keys) as PluginError."""
    from retrieval.endpoint import EndpointConfigError

    try:
        return cls(config)
    except EndpointConfigError as exc:
        raise PluginError(str(exc)) from None


@hookimpl
def fetchcarry_phrasers() -> list[Provided]:
    return [
        Provided("rules", make_rule_phraser, "offline rule-based extraction for free wording (retrieval/text.py)"),
        Provided("llm", make_llm_phraser, "an LLM behind an OpenAI-compatible endpoint (FETCHCARRY_LLM_BASE_URL, "
                 "_MODEL, _API_KEY); rule-based phrases where it fails"),
    ]


def make_score_verifier(config: dict[str, Any]):
    from retrieval.labeler import ScoreThresholdVerifier

    return _build(ScoreThresholdVerifier, "score", config, role="verifier")


def make_oracle_verifier(config: dict[str, Any]):
    from retrieval.oracle_visibility import OracleVisibilityVerifier

    return _build(OracleVisibilityVerifier, "oracle-visibility", config, role="verifier")


def make_vlm_verifier(config: dict[str, Any]):
    from retrieval.vlm import VLMVerifier

    return _endpoint_plugin(VLMVerifier, config)


@hookimpl
def fetchcarry_verifiers() -> list[Provided]:
    return [
        Provided("score", make_score_verifier, "no ground truth: the retriever's score reaches the quantile of "
                 "its scores for the split's labelled images", defaults={"quantile": 0.5}),
        Provided("oracle-visibility", make_oracle_verifier, "oracle: the simulator says the entity is visible "
                 "(an upper bound)"),
        Provided("vlm", make_vlm_verifier, "a vision-language model behind an OpenAI-compatible endpoint answers "
                 "yes / no (FETCHCARRY_VLM_BASE_URL, _MODEL, _API_KEY)"),
    ]


def make_vlm_captioner(config: dict[str, Any]):
    from retrieval.vlm import VLMCaptioner

    return _endpoint_plugin(VLMCaptioner, config)


@hookimpl
def fetchcarry_captioners() -> list[Provided]:
    return [
        Provided("vlm-captions", make_vlm_captioner, "a vision-language model behind an OpenAI-compatible "
                 "endpoint captions each mark of a set-of-mark overlay (FETCHCARRY_VLM_BASE_URL, _MODEL, "
                 "_API_KEY)"),
    ]
