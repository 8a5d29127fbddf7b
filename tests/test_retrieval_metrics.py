"""Recall@K / MRR on hand-computed cases, including the macro average and skipped environments."""

import pytest

from retrieval.metrics import Sample, evaluate, recall_at_k, reciprocal_rank


def test_recall_per_instruction():
    ranked = ["a", "b", "c", "d", "e"]
    assert recall_at_k(ranked, {"b", "e"}, 1) == 0.0
    assert recall_at_k(ranked, {"b", "e"}, 2) == 0.5
    assert recall_at_k(ranked, {"b", "e"}, 5) == 1.0
    assert recall_at_k(ranked, {"b", "z"}, 5) == 0.5  # an unranked relevant image still counts
    with pytest.raises(ValueError):
        recall_at_k(ranked, set(), 5)
    with pytest.raises(ValueError):
        recall_at_k(ranked, {"a"}, 0)


def test_reciprocal_rank_uses_best_rank():
    assert reciprocal_rank(["a", "b", "c"], {"c", "b"}) == 0.5
    assert reciprocal_rank(["a", "b", "c"], {"a"}) == 1.0
    assert reciprocal_rank(["a", "b", "c"], {"z"}) == 0.0


def test_macro_average_over_environments():
    samples = [
        # env1: two instructions, R@1 = (1 + 0)/2 = 0.5 ; R@2 = (1 + 0.5)/2 = 0.75 ; MRR = (1 + 1/2)/2 = 0.75
        Sample("env1", ["a", "b", "c"], {"a"}),
        Sample("env1", ["a", "b", "c"], {"b", "c"}),
        # env2: one instruction, R@1 = 0, R@2 = 0, MRR = 1/3
        Sample("env2", ["x", "y", "z"], {"z"}),
    ]
    rep = evaluate(samples, ks=(1, 2))
    assert rep.recall[1] == pytest.approx((0.5 + 0.0) / 2)
    assert rep.recall[2] == pytest.approx((0.75 + 0.0) / 2)
    assert rep.mrr == pytest.approx((0.75 + 1 / 3) / 2)
    assert rep.n_samples == 3
    assert rep.per_environment["env1"]["n"] == 2
    # micro averaging would give R@2 = (1 + 0.5 + 0)/3 = 0.5, not 0.375
    assert rep.recall[2] != pytest.approx(0.5)


def test_empty_environments_are_skipped_not_zero():
    samples = [Sample("env1", ["a", "b"], {"a"}), Sample("env3", ["a", "b"], set())]
    rep = evaluate(samples, ks=(1,), environments=["env1", "env2"])
    assert rep.recall[1] == 1.0  # the seed code would give 1/3
    assert sorted(rep.skipped) == ["env2", "env3"]
    assert rep.to_dict()["R@1"] == 1.0
    with pytest.raises(ValueError, match="no environment"):
        evaluate([Sample("e", ["a"], set())])
