"""MiniLM in ONNX Runtime gives today's (torch eager, sentence-transformers) embeddings to float16 precision,
batches by length and memoises repeated texts (retrieval/encoders/minilm.py)."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from retrieval.encoders.minilm import RUN_COST_TOKENS, length_groups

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


def test_length_groups_split_long_from_short():
    groups = length_groups([22, 19, 11, 10, 7, 7, 7, 6], 64)
    assert sorted(i for g in groups for i in g) == list(range(8))
    assert len(groups) == 2 and set(groups[-1]) == {0, 1}  # the two instructions apart from the phrases
    assert length_groups([5, 5, 5], 64) == [[0, 1, 2]]  # equal lengths: one pass
    assert all(len(g) <= 2 for g in length_groups([3] * 5, 2))
    assert length_groups([], 8) == []
    assert RUN_COST_TOKENS > 0
