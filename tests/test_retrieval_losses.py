"""Each loss against a direct Python-loop formula on small tensors."""

import math

import pytest
import torch
import torch.nn.functional as F

from retrieval.losses import LOSSES, DRCLoss, InfoNCELoss, ReCoLoss, UPAsPositiveLoss, build_loss


def _case(n=5, seed=0):
    g = torch.Generator().manual_seed(seed)
    q = F.normalize(torch.randn(n, 8, generator=g), dim=1)
    im = F.normalize(torch.randn(n, 8, generator=g), dim=1)
    sim = q @ im.T
    up = torch.zeros(n, n, dtype=torch.bool)
    up[0, 2] = up[2, 0] = up[3, 1] = True
    up[4, 4] = True  # diagonal entries of the unlabeled mask must be ignored
    return sim, up


def _loop_drc(sim, up, a, g, lam):
    n = sim.shape[0]
    total = 0.0
    for i in range(n):
        for j in range(n):
            s = float(sim[i, j])
            if i == j:
                total += (1 - s) ** 2
            elif up[i, j]:
                total += g * max(a - s, 0.0) ** 2
            else:
                total += lam * max(s, 0.0) ** 2
    return total


@pytest.mark.parametrize("alpha,gamma,lam", [(0.7, 0.7, 0.7), (0.999999, 0.5, 1.0), (0.3, 2.0, 0.1)])
def test_drc_matches_loop(alpha, gamma, lam):
    sim, up = _case()
    got = DRCLoss(alpha, gamma, lam)(sim, up)
    assert got.item() == pytest.approx(_loop_drc(sim, up, alpha, gamma, lam), rel=1e-5)
    mean = DRCLoss(alpha, gamma, lam, reduction="mean")(sim, up)
    assert mean.item() == pytest.approx(_loop_drc(sim, up, alpha, gamma, lam) / 5, rel=1e-5)


def test_drc_unlabeled_differs_from_negative():
    sim, up = _case()
    with_up = DRCLoss()(sim, up).item()
    without = DRCLoss()(sim, None).item()
    assert with_up != pytest.approx(without)
    assert without == pytest.approx(_loop_drc(sim, torch.zeros_like(up), 0.7, 0.7, 0.7), rel=1e-5)


def test_reco_matches_loop():
    sim, up = _case(seed=1)
    m = 0.1
    want = sum((1 - float(sim[i, i])) ** 2 for i in range(5))
    want += sum(max(float(sim[i, j]) - m, 0) ** 2 for i in range(5) for j in range(5) if i != j)
    assert ReCoLoss(margin=m)(sim, up).item() == pytest.approx(want, rel=1e-5)


def _log_softmax_row(row):
    mx = max(row)
    lse = mx + math.log(sum(math.exp(v - mx) for v in row))
    return [v - lse for v in row]


def test_infonce_matches_loop():
    sim, up = _case(seed=2)
    tau = 0.1
    n = 5
    logits = [[float(sim[i, j]) / tau for j in range(n)] for i in range(n)]
    cols = [[logits[i][j] for i in range(n)] for j in range(n)]
    want = 0.0
    for i in range(n):
        want -= _log_softmax_row(logits[i])[i] / 2
        want -= _log_softmax_row(cols[i])[i] / 2
    loss = InfoNCELoss(temperature=tau, learnable=False)
    assert loss(sim, up).item() == pytest.approx(want / n, rel=1e-5)
    assert InfoNCELoss(tau, False, "sum")(sim).item() == pytest.approx(want, rel=1e-5)
    assert not list(loss.parameters())
    assert len(list(InfoNCELoss(tau, True).parameters())) == 1


def test_up_as_positive_matches_loop():
    sim, up = _case(seed=3)
    tau = 0.2
    n = 5
    positive = [[i == j or (bool(up[i, j]) and i != j) for j in range(n)] for i in range(n)]
    logits = [[float(sim[i, j]) / tau for j in range(n)] for i in range(n)]
    want = 0.0
    for i in range(n):
        lsm = _log_softmax_row(logits[i])
        p = [j for j in range(n) if positive[i][j]]
        want -= sum(lsm[j] for j in p) / len(p) / 2
    for j in range(n):
        lsm = _log_softmax_row([logits[i][j] for i in range(n)])
        p = [i for i in range(n) if positive[i][j]]
        want -= sum(lsm[i] for i in p) / len(p) / 2
    got = UPAsPositiveLoss(temperature=tau, learnable=False)(sim, up)
    assert got.item() == pytest.approx(want / n, rel=1e-5)
    # without unlabeled positives it is plain InfoNCE
    plain = InfoNCELoss(tau, False)(sim).item()
    assert UPAsPositiveLoss(tau, False)(sim).item() == pytest.approx(plain, rel=1e-6)


def test_registry_and_gradients():
    assert set(LOSSES) == {"drc", "infonce", "reco", "up-as-positive"}
    sim, up = _case()
    for name in LOSSES:
        s = sim.clone().requires_grad_(True)
        loss = build_loss(name)(s, up)
        loss.backward()
        assert torch.isfinite(loss) and s.grad is not None and s.grad.abs().sum() > 0
    with pytest.raises(ValueError, match="unknown loss"):
        build_loss("triplet")
    with pytest.raises(ValueError, match="N×N"):
        DRCLoss()(torch.zeros(2, 3))
    with pytest.raises(ValueError, match="reduction"):
        DRCLoss(reduction="avg")
