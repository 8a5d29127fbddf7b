"""Contrastive losses over one batched similarity matrix.

Contract shared by every loss here: `forward(sim, unlabeled=None)` where

- `sim` is an N×N float tensor, rows = queries (instructions), columns = the images of the same batch,
  `sim[i, i]` the labeled positive pair. For the margin losses (`drc`, `reco`) `sim` must be a cosine
  similarity (both embeddings L2-normalised) because their margins live in [-1, 1]; the softmax losses
  (`infonce`, `up-as-positive`) scale it by their own temperature.
- `unlabeled` is an optional N×N bool tensor marking *unlabeled positives*: pairs (i, j), j ≠ i, where
  image j also shows what query i asks for but was not its label (another view of the same object, or a
  dense-labeler hit). The diagonal of `unlabeled` is ignored. Everything neither diagonal nor unlabeled
  is a negative.

Each loss is one small `nn.Module`; `LOSSES` maps a config name to its class so a trainer picks one by
lookup (`build_loss("drc", alpha=0.7)`).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

REDUCTIONS = ("sum", "mean")


def _masks(sim: torch.Tensor, unlabeled: torch.Tensor | None,
           ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(labeled positive, unlabeled positive, negative) masks, disjoint, from the contract above."""
    if sim.dim() != 2 or sim.shape[0] != sim.shape[1]:
        raise ValueError(f"expected an N×N similarity matrix, got shape {tuple(sim.shape)}")
    eye = torch.eye(sim.shape[0], dtype=torch.bool, device=sim.device)
    if unlabeled is None:
        up = torch.zeros_like(eye)
    else:
        if unlabeled.shape != sim.shape:
            raise ValueError(f"unlabeled mask shape {tuple(unlabeled.shape)} != sim shape {tuple(sim.shape)}")
        up = unlabeled.to(torch.bool) & ~eye
    neg = ~(eye | up)
    return eye, up, neg


def _reduce(total: torch.Tensor, n: int, reduction: str) -> torch.Tensor:
    return total if reduction == "sum" else total / n


def _check_reduction(reduction: str) -> str:
    if reduction not in REDUCTIONS:
        raise ValueError(f"reduction must be one of {REDUCTIONS}, got {reduction!r}")
    return reduction


class DRCLoss(nn.Module):
    """Double Relaxed Contrastive loss (RelaX-Former).

        L = Σ_i (1 − s_ii)² + γ·Σ_{(i,j) unlabeled} max(α − s_ij, 0)² + λ·Σ_{(i,j) negative} max(s_ij, 0)²

    Labeled positives are pulled to cosine 1; unlabeled positives only up to α (they are likely, not
    certain, matches — the first relaxation); negatives are pushed only down to 0, not towards −1 (the
    second relaxation). With α = 0.999999 unlabeled positives become soft targets almost like labeled ones
    (the paper's soft-target ablation).

    Scaling: with `reduction="sum"` (default, as the paper's code) the positive term grows like N and the
    negative term like N² with batch size N, so the loss value — and the effective weight of negatives —
    changes with the batch size; keep the batch size fixed when comparing runs. `reduction="mean"`
    divides the whole sum by N (per query), which keeps the positive term's scale independent of N.
    """

    def __init__(self, alpha: float = 0.7, gamma: float = 0.7, lam: float = 0.7, reduction: str = "sum"):
        super().__init__()
        self.alpha, self.gamma, self.lam = float(alpha), float(gamma), float(lam)
        self.reduction = _check_reduction(reduction)

    def forward(self, sim: torch.Tensor, unlabeled: torch.Tensor | None = None) -> torch.Tensor:
        pos, up, neg = _masks(sim, unlabeled)
        zero = sim.new_zeros(())
        l_pos = ((1.0 - sim[pos]) ** 2).sum()
        l_up = (F.relu(self.alpha - sim[up]) ** 2).sum() if up.any() else zero
        l_neg = (F.relu(sim[neg]) ** 2).sum() if neg.any() else zero
        return _reduce(l_pos + self.gamma * l_up + self.lam * l_neg, sim.shape[0], self.reduction)


class ReCoLoss(nn.Module):
    """Relaxed contrastive loss without unlabeled positives (a baseline for DRC).

        L = Σ_i (1 − s_ii)²  +  Σ_{j ≠ i} max(s_ij − m, 0)²

    Every off-diagonal pair is a negative — including the unlabeled positives, which this loss cannot
    tell apart — but negatives are relaxed: only those more similar than the margin `m` are pushed.
    `unlabeled` is accepted for the shared contract and ignored. Reduction as in `DRCLoss`.
    """

    def __init__(self, margin: float = 0.2, reduction: str = "sum"):
        super().__init__()
        self.margin = float(margin)
        self.reduction = _check_reduction(reduction)

    def forward(self, sim: torch.Tensor, unlabeled: torch.Tensor | None = None) -> torch.Tensor:
        pos, _, _ = _masks(sim, None)
        l_pos = ((1.0 - sim[pos]) ** 2).sum()
        l_neg = (F.relu(sim[~pos] - self.margin) ** 2).sum()
        return _reduce(l_pos + l_neg, sim.shape[0], self.reduction)


class _Temperature(nn.Module):
    """CLIP-style logit scale: learnable log(1/τ) clamped at 100, or a fixed τ."""

    def __init__(self, temperature: float, learnable: bool):
        super().__init__()
        value = torch.tensor(math.log(1.0 / temperature))
        if learnable:
            self.log_scale = nn.Parameter(value)
        else:
            self.register_buffer("log_scale", value)

    def forward(self, sim: torch.Tensor) -> torch.Tensor:
        return sim * self.log_scale.exp().clamp(max=100.0)


class InfoNCELoss(nn.Module):
    """Symmetric InfoNCE (CLIP): mean of query→image and image→query cross-entropy, the diagonal being the
    only positive. Unlabeled positives count as negatives (`unlabeled` is ignored).

    `reduction="mean"` (default) averages over the N rows as usual for softmax losses; `"sum"` sums them.
    """

    def __init__(self, temperature: float = 0.07, learnable: bool = True, reduction: str = "mean"):
        super().__init__()
        self.scale = _Temperature(temperature, learnable)
        self.reduction = _check_reduction(reduction)

    def forward(self, sim: torch.Tensor, unlabeled: torch.Tensor | None = None) -> torch.Tensor:
        _masks(sim, None)
        logits = self.scale(sim)
        target = torch.arange(sim.shape[0], device=sim.device)
        total = (F.cross_entropy(logits, target, reduction="sum")
                 + F.cross_entropy(logits.T, target, reduction="sum"))
        return _reduce(total / 2, sim.shape[0], self.reduction)


class UPAsPositiveLoss(nn.Module):
    """InfoNCE with unlabeled positives treated as positives: each row's target is the uniform
    distribution over its labeled and unlabeled positives (and each column's over the queries for which
    that image is a positive); symmetric as `InfoNCELoss`. Without unlabeled positives it equals InfoNCE.
    """

    def __init__(self, temperature: float = 0.07, learnable: bool = True, reduction: str = "mean"):
        super().__init__()
        self.scale = _Temperature(temperature, learnable)
        self.reduction = _check_reduction(reduction)

    def forward(self, sim: torch.Tensor, unlabeled: torch.Tensor | None = None) -> torch.Tensor:
        pos, up, _ = _masks(sim, unlabeled)
        targets = (pos | up).to(sim.dtype)
        logits = self.scale(sim)
        rows = -(targets / targets.sum(1, keepdim=True) * F.log_softmax(logits, dim=1)).sum()
        cols = -(targets.T / targets.T.sum(1, keepdim=True) * F.log_softmax(logits.T, dim=1)).sum()
        return _reduce((rows + cols) / 2, sim.shape[0], self.reduction)


LOSSES: dict[str, type[nn.Module]] = {
    "drc": DRCLoss,
    "infonce": InfoNCELoss,
    "reco": ReCoLoss,
    "up-as-positive": UPAsPositiveLoss,
}


def build_loss(name: str, **kwargs) -> nn.Module:
    """The loss registered as `name`, built with `kwargs` (its constructor's arguments)."""
    try:
        cls = LOSSES[name]
    except KeyError:
        raise ValueError(f"unknown loss {name!r}; known: {', '.join(sorted(LOSSES))}") from None
    return cls(**kwargs)
