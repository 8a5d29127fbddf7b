"""MiniLM in ONNX Runtime gives today's (torch eager, sentence-transformers) embeddings to float16 precision,
runs texts packed into one sequence and memoises repeated texts (retrieval/encoders/minilm.py)."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from retrieval.encoders.minilm import PACK_TOKENS, packed_inputs, packs

TEXTS = ["take the red mug on the wooden table and put it on the white cabinet by the window",
         "carry the red mug on the wooden table to the white cabinet by the window",
         "the red mug", "  the white cabinet  ", "", "Ünïcode CAFÉ, with punctuation!?", "word " * 400]


@pytest.fixture(scope="module")
def encoders():
    from retrieval.encoders import MiniLM

    return MiniLM(threads=1, runtime="torch"), MiniLM(threads=1, runtime="onnx")


def test_onnx_embeddings_equal_torch_to_float16(encoders):
    old, new = encoders
    a, b = old.encode_texts(TEXTS), new.encode_texts(TEXTS)
    assert new._session, "the ONNX export failed here (see the log): the runtime fell back to torch"
    assert a.shape == b.shape == (len(TEXTS), 384) and b.dtype == np.float32
    np.testing.assert_allclose(b, a, rtol=0, atol=2**-11)  # float16's spacing at 0.5..1
    np.testing.assert_allclose(np.linalg.norm(b, axis=1), 1.0, atol=1e-5)


def test_one_text_alone_equals_it_in_a_batch(encoders):
    _, new = encoders
    new._memo.clear()
    alone = new.encode_texts(["the red mug"])
    new._memo.clear()
    batched = new.encode_texts(TEXTS[:4])
    np.testing.assert_allclose(alone[0], batched[2], atol=2**-11)


def test_repeated_texts_come_from_the_memo(encoders, monkeypatch):
    _, new = encoders
    new._memo.clear()
    first = new.encode_texts(["a", "b", "a"])
    np.testing.assert_array_equal(first[0], first[2])
    monkeypatch.setattr(new, "_encode", lambda texts: pytest.fail(f"encoded again: {texts}"))
    np.testing.assert_array_equal(new.encode_texts(["b", "a"]), first[[1, 0]])
    assert new.encode_texts([]).shape == (0, 384)


def test_memo_is_bounded(encoders):
    _, new = encoders
    new._memo.clear()
    size, new.memo_size = new.memo_size, 3
    try:
        new.encode_texts(["a", "b", "c", "d"])
        assert list(new._memo) == ["b", "c", "d"]
    finally:
        new.memo_size = size


def test_pickles_without_its_session(encoders):
    _, new = encoders
    new.encode_texts(["x"])
    clone = pickle.loads(pickle.dumps(new))
    assert clone._session is None
    np.testing.assert_allclose(clone.encode_texts(["the red mug"]), new.encode_texts(["the red mug"]), atol=1e-6)


def test_packs_keep_order_and_the_token_limit():
    assert packs([20, 17, 5, 8, 5, 9, 4, 5]) == [list(range(8))]  # a query's texts: one pass
    groups = packs([100, 20, 256, 3, 3], 128)
    assert groups == [[0, 1], [2], [3, 4]]  # a text longer than the limit runs alone
    assert all(sum([100, 20, 256, 3, 3][i] for i in g) <= 128 for g in groups if len(g) > 1)
    assert packs([]) == [] and PACK_TOKENS >= 64


def test_packed_inputs_restart_positions_and_keep_attention_within_a_text():
    inputs, starts = packed_inputs([[101, 7, 102], [101, 102], [101, 8, 9, 102]])
    assert inputs["input_ids"].tolist() == [[101, 7, 102, 101, 102, 101, 8, 9, 102]]
    assert inputs["position_ids"].tolist() == [[0, 1, 2, 0, 1, 0, 1, 2, 3]]
    assert starts.tolist() == [0, 3, 5]
    inside = inputs["attention_mask"][0, 0] == 0
    assert inside.shape == (9, 9) and inside[:3, :3].all() and inside[5:, 5:].all()
    assert not inside[:3, 3:].any() and not inside[3:5, [0, 1, 2, 5, 6, 7, 8]].any()


def test_a_long_batch_runs_in_several_packs_and_equals_torch(encoders):
    old, new = encoders
    texts = [f"the {c} mug number {i} on the wooden table by the window" for i in range(40) for c in ("red",)]
    new._memo.clear()
    np.testing.assert_allclose(new.encode_texts(texts), old.encode_texts(texts), rtol=0, atol=2**-11)
