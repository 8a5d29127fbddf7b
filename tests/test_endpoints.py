"""The endpoint plugins (`llm` phraser, `vlm` verifier, `vlm-captions` captioner) and their shared client,
against a local fake OpenAI-compatible server (tests/fake_openai.py) that answers correctly, slowly,
malformed, refused, with 429 and with 500."""

from __future__ import annotations

import json
import logging

import numpy as np
import pytest
from PIL import Image

from plugins import PluginError, Registry
from plugins.roles.verification import Candidate
from plugins.types import ImageRecord, Pose2D
from retrieval.endpoint import AnswerCache, ChatClient, ChatRequest, EndpointConfig, EndpointConfigError, json_object
from tests.fake_openai import FakeOpenAI

KEY = "sk-test-DO-NOT-SHOW-4242"
FAILURES = {  # model -> (error kind, requests sent with retries=2)
    "slow": ("timeout", 3), "malformed": ("malformed", 1), "garbage": ("malformed", 1), "refuse": ("refused", 1),
    "429": ("http", 3), "500": ("http", 3),
}


@pytest.fixture
def fake():
    server = FakeOpenAI(slow_seconds=1.5).start()
    yield server
    server.stop()


def _config(fake, tmp_path, model="good", **kw):
    return {"base_url": fake.base_url, "model": model, "api_key": KEY, "timeout": 0.4, "retries": 2,
            "backoff": 0.001, "cache_dir": str(tmp_path / "answers"), **kw}


def _no_key_anywhere(caplog, *texts):
    for text in (*texts, caplog.text):
        assert KEY not in str(text)


# -- the shared client ---------------------------------------------------------------------------------------
def test_client_answers_sends_the_key_only_as_a_header_and_caches(fake, tmp_path, caplog):
    caplog.set_level(logging.DEBUG)
    cfg = EndpointConfig.from_config(_config(fake, tmp_path), "FETCHCARRY_LLM", "test")
    client = ChatClient(cfg, "p1", "test")
    reqs = [ChatRequest(f"bring mug {i} to the table", [{"role": "system", "content": "home robot"},
                                                        {"role": "user", "content": f"bring mug {i} to the table"}])
            for i in range(3)]
    out = client.complete_many(reqs, json_object)
    assert all(o.ok and not o.cached for o in out) and out[1].value["target"] == "mug 1"
    assert fake.count() == 3 and {r["authorization"] for r in fake.requests} == {f"Bearer {KEY}"}
    _no_key_anywhere(caplog, repr(cfg), str(cfg), repr(client), cfg.api_key, repr(cfg.api_key))
    files = list((tmp_path / "answers").rglob("*.json"))
    assert len(files) == 3 and all(KEY not in f.read_text() for f in files)
    assert not list((tmp_path / "answers").rglob(".*"))  # written via temp + rename, none left
    # a rerun (a new process would build a new client) sends nothing
    again = ChatClient(cfg, "p1", "test").complete_many(reqs, json_object)
    assert [o.value for o in again] == [o.value for o in out] and all(o.cached for o in again)
    assert fake.count() == 3
    # another prompt version or model is another key
    assert AnswerCache.key("m", "p1", "x") != AnswerCache.key("m", "p2", "x") != AnswerCache.key("n", "p1", "x")
    ChatClient(cfg, "p2", "test").complete_many(reqs[:1], json_object)
    assert fake.count() == 4


@pytest.mark.parametrize("model", sorted(FAILURES))
def test_each_failure_is_that_items_error_with_bounded_retries(fake, tmp_path, caplog, model):
    kind, sent = FAILURES[model]
    cfg = EndpointConfig.from_config(_config(fake, tmp_path, model), "FETCHCARRY_LLM", "test")
    sleeps = []
    client = ChatClient(cfg, "p1", "test", sleep=sleeps.append)
    req = ChatRequest("x", [{"role": "system", "content": "home robot"}, {"role": "user", "content": "put a on b"}])
    [out] = client.complete_many([req], json_object)
    assert not out.ok and out.error.kind == kind, out.error
    assert fake.count() == sent and client.stats.requests == sent and client.stats.errors == 1
    assert len(sleeps) == sent - 1
    _no_key_anywhere(caplog, out.error)
    assert not list((tmp_path / "answers").rglob("*.json"))  # errors are not cached: a rerun retries


def test_backoff_is_exponential_and_a_transient_500_heals(fake, tmp_path):
    cfg = EndpointConfig.from_config(_config(fake, tmp_path, "500", retries=3, backoff=0.1, max_backoff=0.3),
                                     "FETCHCARRY_VLM", "test")
    sleeps = []
    ChatClient(cfg, "p", "test", cache=False, sleep=sleeps.append).complete_many(
        [ChatRequest("x", [{"role": "user", "content": [{"type": "text", "text": "?"}]}])], json_object)
    assert sleeps == [0.1, 0.2, 0.3]  # backoff · 2^attempt, capped at max_backoff
    cfg = EndpointConfig.from_config(_config(fake, tmp_path, "flaky"), "FETCHCARRY_LLM", "test")
    [out] = ChatClient(cfg, "p", "test").complete_many(
        [ChatRequest("y", [{"role": "system", "content": "home robot"}, {"role": "user", "content": "put a on b"}])],
        json_object)
    assert out.ok and fake.count("flaky") == 2


def test_concurrency_limit(fake, tmp_path):
    cfg = EndpointConfig.from_config(_config(fake, tmp_path, concurrency=3, cache_dir=False), "FETCHCARRY_LLM", "t")
    reqs = [ChatRequest(str(i), [{"role": "system", "content": "home robot"},
                                 {"role": "user", "content": f"put cup {i} on the shelf"}]) for i in range(12)]
    out = ChatClient(cfg, "p", "t").complete_many(reqs, json_object)
    assert all(o.ok for o in out) and fake.count() == 12
    assert 2 <= fake.max_in_flight <= 3


def test_config_from_environment_and_clear_mistakes(monkeypatch, tmp_path):
    monkeypatch.setenv("FETCHCARRY_VLM_BASE_URL", "http://127.0.0.1:1/v1/")
    monkeypatch.setenv("FETCHCARRY_VLM_MODEL", "llava")
    monkeypatch.setenv("MY_KEY", KEY)
    cfg = EndpointConfig.from_config({"api_key_env": "MY_KEY"}, "FETCHCARRY_VLM", "verifier vlm")
    assert cfg.base_url == "http://127.0.0.1:1/v1" and cfg.model == "llava" and cfg.api_key.reveal() == KEY
    assert KEY not in repr(cfg) and "llava at http://127.0.0.1:1/v1" == cfg.describe()
    monkeypatch.delenv("FETCHCARRY_VLM_BASE_URL")
    with pytest.raises(EndpointConfigError, match="set config base_url or FETCHCARRY_VLM_BASE_URL"):
        EndpointConfig.from_config({"api_key": KEY}, "FETCHCARRY_VLM", "verifier vlm")
    with pytest.raises(EndpointConfigError, match="unknown config keys"):
        EndpointConfig.from_config({"base_url": "http://x", "model": "m", "temprature": 1}, "P", "t")
    with pytest.raises(EndpointConfigError, match="concurrency must be ≥ 1"):
        EndpointConfig.from_config({"base_url": "http://x", "model": "m", "concurrency": 0}, "P", "t")
    with pytest.raises(PluginError, match="no endpoint") as exc:  # through the registry: a PluginError
        Registry().create("verifier", "vlm", {"api_key": KEY})
    assert KEY not in str(exc.value)


# -- llm phraser ---------------------------------------------------------------------------------------------
HARD = "The marble shelf needs the white vase, please bring it there"


def test_llm_phraser_uses_the_answer_and_caches_it(fake, tmp_path):
    fake.phrases[HARD] = {"target": "The white vase", "receptacle": "the marble shelf",
                          "standardized": "Carry the white vase to the marble shelf",
                          "noun_phrases": ["the white vase", "the marble shelf"]}
    phraser = Registry().create("phraser", "llm", _config(fake, tmp_path))
    [p, q] = phraser.parse_many([HARD, "Bring the red mug to the kitchen table"])
    assert (p.target_phrase, p.receptacle_phrase) == ("the white vase", "the marble shelf")
    assert p.standardized == "carry the white vase to the marble shelf" and p.phrase("receptacle") == "the marble shelf"
    assert p.source.startswith("llm(good,") and not p.note and q.target_phrase == "the red mug"
    assert fake.count() == 2
    again = Registry().create("phraser", "llm", _config(fake, tmp_path)).parse_many([HARD])
    assert again[0].target_phrase == "the white vase" and fake.count() == 2  # the rerun sent nothing


@pytest.mark.parametrize("model", sorted(FAILURES))
def test_llm_phraser_falls_back_to_rules_with_a_logged_reason(fake, tmp_path, caplog, model):
    caplog.set_level(logging.WARNING, logger="fetchcarry.phrasers")
    phraser = Registry().create("phraser", "llm", _config(fake, tmp_path, model))
    [p] = phraser.parse_many(["Please put the blue bottle on the shelf"])
    assert (p.target_phrase, p.receptacle_phrase, p.source) == ("the blue bottle", "the shelf", "rules-1")
    assert FAILURES[model][0] in p.note and "rule-based phrases used" in caplog.text
    _no_key_anywhere(caplog, p.note)


def test_one_bad_answer_falls_back_alone(fake, tmp_path):
    fake.phrases["Move the cup to the sink"] = {"target": 3, "receptacle": "the sink"}
    fake.phrases["Take the pan to the stove"] = {"target": "", "receptacle": "the stove"}
    phraser = Registry().create("phraser", "llm", _config(fake, tmp_path))
    out = phraser.parse_many(["Move the cup to the sink", "Take the pan to the stove", HARD])
    assert [p.source[:4] for p in out] == ["rule", "rule", "llm("]
    assert "'target' is not a string" in out[0].note and "no target phrase" in out[1].note
    with pytest.raises(ValueError, match="empty instruction"):
        phraser.parse_many(["  ?! "])


def test_featurizer_text_side_uses_the_chosen_phraser(fake, tmp_path):
    from retrieval.features import FeatureSpec, Featurizer

    class Text:  # test double: a deterministic sentence encoder
        version, dim = "text-double", 4

        def encode_texts(self, texts):
            return np.array([[len(t), t.count(" "), 1, 0] for t in texts], np.float32)

    fake.phrases[HARD] = {"target": "the white vase", "receptacle": "the marble shelf"}
    phraser = Registry().create("phraser", "llm", _config(fake, tmp_path))
    fz = Featurizer(FeatureSpec(effnet=None, sog=False, minilm=True), encoders={"minilm": Text()}, phraser=phraser)
    feats = fz.text_features([(HARD, "target", ""), (HARD, "receptacle", "")])
    assert feats["minilm/phrase"][:, 0].tolist() == [len("the white vase"), len("the marble shelf")]
    assert fake.count() == 1  # the instruction's two modes: one request


# -- vlm verifier ------------------------------------------------------------------------------------------
def _image(tmp_path, name, colour):
    path = tmp_path / f"{name}.png"
    Image.new("RGB", (24, 16), colour).save(path)
    return ImageRecord(name, str(path), Pose2D(0, 0, 0))


def _redness(phrase, pixels):  # the fake VLM: "red" phrases are seen in red images
    return ("red" in phrase) == bool(pixels[..., 0].mean() > 128)


def test_vlm_verifier_sends_the_image_and_judges_each_candidate(fake, tmp_path, caplog):
    fake.judge = _redness
    red, blue = _image(tmp_path, "red", (220, 20, 20)), _image(tmp_path, "blue", (20, 20, 220))
    missing = ImageRecord("gone", str(tmp_path / "gone.png"), Pose2D(0, 0, 0))
    cands = [Candidate(None, "target", "the red mug", red, 0.9), Candidate(None, "target", "the red mug", blue, 0.8),
             Candidate(None, "receptacle", "the table", blue, 0.7),
             Candidate(None, "target", "the red mug", missing, 0.1)]
    verifier = Registry().create("verifier", "vlm", _config(fake, tmp_path))
    verdicts = verifier.verify(cands)
    assert [v.accepted for v in verdicts] == [True, False, True, False]
    assert verdicts[3].error and "image missing" in verdicts[3].error and not any(v.error for v in verdicts[:3])
    url = fake.requests[0]["body"]["messages"][0]["content"][0]["image_url"]["url"]
    assert url.startswith("data:image/png;base64,")
    assert fake.count() == 3
    assert [v.accepted for v in Registry().create("verifier", "vlm", _config(fake, tmp_path)).verify(cands[:3])] == \
        [True, False, True] and fake.count() == 3  # rerun: from the cache
    for model, (kind, _) in FAILURES.items():
        bad = Registry().create("verifier", "vlm", _config(fake, tmp_path, model))
        out = bad.verify(cands[:2])
        assert [v.accepted for v in out] == [False, False] and all(kind in v.error for v in out), (model, out)
        _no_key_anywhere(caplog, *out)


def test_vlm_verifier_in_the_dense_labeler(fake, tmp_path):
    from retrieval.data import Dataset
    from retrieval.labeler import label_split
    from retrieval.synth import make_dataset
    from tests.test_retrieval_labeler import ReverseRetriever

    ds = Dataset(make_dataset(tmp_path / "ds", n_worlds=2, images_per_world=6, splits={"train": [0, 1]}))
    shows: dict[bytes, set[str]] = {}  # a perfect fake VLM: pixels -> the phrases of what they show
    for world in ds.worlds("train"):
        for ins in world.instructions:
            for mode in ("target", "receptacle"):
                for image_id in ins.images(mode):
                    record = next(r for r in world.images if r.image_id == image_id)
                    shows.setdefault(world.load_rgb(record).tobytes(), set()).add(ins.phrase(mode))
    fake.judge = lambda phrase, pixels: phrase in shows.get(pixels.tobytes(), set())
    result, quality = label_split(ds, "train", ReverseRetriever(), verifier="vlm",
                                  verifier_config=_config(fake, tmp_path, concurrency=4))
    assert quality["precision"] == 1.0 and quality["recall"] == quality["candidate_recall"] == 1.0
    assert quality["unjudged"] == 0
    sent = fake.count()
    assert 0 < sent <= sum(len(c) for c in result.candidates.values())  # repeated (image, phrase) pairs: once
    label_split(ds, "train", ReverseRetriever(), verifier="vlm", verifier_config=_config(fake, tmp_path))
    assert fake.count() == sent  # rerun: nothing sent
    down, q = label_split(ds, "train", ReverseRetriever(), verifier="vlm",
                          verifier_config=_config(fake, tmp_path, "500", retries=0))
    assert q["accepted"] == 0 and q["unjudged"] == sum(len(c) for c in down.candidates.values())
    path = tmp_path / "labels.json"
    down.save(path)
    assert "HTTP 500" in json.dumps(json.loads(path.read_text()))


# -- vlm-captions ------------------------------------------------------------------------------------------
class _Segmenter:  # test double: three blocks, the largest first after ordering
    version = "blocks-1"

    def __call__(self, image, path):
        seg = np.zeros(image.shape[:2], np.int32)
        seg[:8, :8], seg[8:, :], seg[:8, 10:12] = 1, 2, 3
        return seg


class _Text:
    version, dim = "text-double", 3

    def encode_texts(self, texts):
        return np.array([[1.0, int(t.split()[-1]), 0.0] for t in texts], np.float32)


def test_mark_overlay_numbers_the_largest_segments():
    from retrieval.encoders.captions import mark_masks, mark_overlay

    image = np.full((16, 16, 3), 100, np.uint8)
    masks = mark_masks(_Segmenter()(image, None), max_marks=2, min_pixels=1)
    assert [int(m.sum()) for m in masks] == [128, 64]  # by area, capped at max_marks
    painted = mark_overlay(image, masks)
    assert painted.shape == image.shape and (painted == 255).any()  # white digits on the regions


def test_caption_stream_features_cache_and_failures(fake, tmp_path, caplog):
    from retrieval.cache import FeatureCache, cached_features
    from retrieval.encoders.captions import CaptionEncoder

    images = [np.full((16, 16, 3), v, np.uint8) for v in (40, 90, 160)]
    cache = FeatureCache(tmp_path / "features")

    def encoder(model, **kw):
        captioner = Registry().create("captioner", "vlm-captions", _config(fake, tmp_path, model, **kw))
        return CaptionEncoder(captioner, _Text(), _Segmenter(), max_marks=4, min_pixels=1)

    enc = encoder("good")
    f = cached_features(enc, images, cache)
    assert "ok" not in f and f["tokens"].shape == (3, 4, 3) and f["token_mask"].tolist() == [[1, 1, 1, 0]] * 3
    assert f["tokens"][0, :3, 1].tolist() == [1, 2, 3]  # mark k's caption ("region number k") at row k-1
    assert np.allclose(np.linalg.norm(f["global"], axis=1), 1, atol=1e-3)
    prompt = fake.requests[0]["body"]["messages"][0]["content"][1]["text"]
    assert "has 3 numbered marks" in prompt and fake.count() == 3
    cached_features(encoder("good"), images, cache)
    assert fake.count() == 3  # rerun: features and answers cached
    # a failing captioner: masked captions for that image, nothing stored, asked again next time
    flaky = encoder("flaky", retries=0)
    first = cached_features(flaky, images[:1], cache)
    assert first["token_mask"].sum() == 0 and "500" in next(iter(flaky.errors.values()))
    assert "no captions for" in caplog.text
    second = cached_features(encoder("flaky", retries=0), images[:1], cache)
    assert second["token_mask"].sum() == 3 and fake.count("flaky") == 2
    cached_features(encoder("flaky", retries=0), images[:1], cache)
    assert fake.count("flaky") == 2
    for model, (kind, _) in FAILURES.items():
        bad = encoder(model, retries=0)
        out = cached_features(bad, images, cache)
        assert out["token_mask"].sum() == 0 and len(bad.errors) == 3
        assert all(e.startswith(kind) for e in bad.errors.values()), bad.errors
        _no_key_anywhere(caplog, *bad.errors.values())
    # failures stored nothing: the cache holds the 3 good images and the one flaky image that healed
    assert len(list((tmp_path / "features").rglob("*.safetensors"))) == 4


def test_caption_stream_is_a_model_stream_and_defaults_are_unchanged():
    import torch

    from retrieval.model import RelaXFormer, RelaXFormerConfig
    from retrieval.runs import DEFAULT_STREAMS, STREAMS, feature_spec, stream_overrides

    assert DEFAULT_STREAMS == ("effnet", "effnet_tokens", "regions") and "captions" in STREAMS
    assert feature_spec(DEFAULT_STREAMS).captions is None and stream_overrides(DEFAULT_STREAMS)["caption_dim"] == 0
    spec = feature_spec(("effnet", "captions"), captioner={"name": "vlm-captions", "config": {"model": "m"}})
    assert spec.captions["captioner"]["name"] == "vlm-captions"
    cfg = RelaXFormerConfig(clip_image_dim=0, effnet_dim=6, effnet_tokens=0, sog_dim=0, region_dim=5, max_regions=2,
                            caption_dim=3, max_captions=4, minilm_dim=3, clip_text_dim=0, d_model=8, n_heads=2,
                            image_layers=1, text_layers=1, embed_dim=4, dropout=0.0)
    model = RelaXFormer(cfg).eval()
    assert list(model.image_proj) == ["effnet", "captions", "regions"]
    feats = {"effnet": torch.randn(2, 6), "regions": torch.randn(2, 2, 5), "region_mask": torch.ones(2, 2),
             "captions": torch.randn(2, 4, 3), "caption_mask": torch.tensor([[1, 1, 0, 0], [0, 0, 0, 0.0]])}
    model.set_input_stats(feats)
    g = model.embed_gallery(feats)
    assert torch.isfinite(g.whole).all() and g.regions.shape == (2, 2, 4)
    feats2 = {**feats, "captions": feats["captions"].clone()}
    feats2["captions"][:, 2:] = 99.0  # padded caption tokens do not matter
    assert torch.allclose(model.embed_gallery(feats2).whole, g.whole, atol=1e-5)


def test_a_retriever_takes_its_phraser_by_name(fake, tmp_path):
    from plugins.roles.retrieval import RetrievalError
    from plugins.types import Query
    from tests.test_retrieval_encoders import TINY_CLIP

    fake.phrases[HARD] = {"target": "the white vase", "receptacle": "the marble shelf"}
    llm = {"name": "llm", "config": _config(fake, tmp_path)}
    retriever = Registry().create("retriever", "clip", {"arch": None, "model_cfg": TINY_CLIP, "phraser": llm,
                                                        "threads": 1})
    images = [_image(tmp_path, "red", (220, 20, 20)), _image(tmp_path, "blue", (20, 20, 220))]
    rankings = retriever.rank([Query(HARD, "target", ""), Query(HARD, "receptacle", "")], images, 2)
    assert [r.mode for r in rankings] == ["target", "receptacle"] and fake.count() == 1
    with pytest.raises(RetrievalError, match="unknown phraser 'oracle'"):
        Registry().create("retriever", "clip", {"arch": None, "model_cfg": TINY_CLIP, "phraser": "oracle"})
