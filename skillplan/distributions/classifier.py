"""Learned goal likelihood p(g = 1 | x) as a goal "distribution" (paper Sec. 4.6)."""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import torch
from torch import Tensor, nn
from torch.distributions import Distribution, constraints

from skillplan._validation import check_event_vector, check_positive_int


def mlp(in_dim: int, hidden: Sequence[int], out_dim: int) -> nn.Sequential:
    """Fully connected ReLU network ``in_dim -> hidden... -> out_dim``."""
    layers: list[nn.Module] = []
    dims = [in_dim, *hidden]
    for a, b in itertools.pairwise(dims):
        layers += [nn.Linear(a, b), nn.ReLU()]
    layers.append(nn.Linear(dims[-1], out_dim))
    return nn.Sequential(*layers)


class GoalClassifier(Distribution):
    """Goal likelihood ``p(g=1 | x) = sigmoid(f(x; theta))`` of a binary classifier.

    ``log_prob(x)`` returns ``log p(g=1 | x)``, which is proportional to the goal
    density ``p(x | g=1)`` (paper Sec. 3) - enough for planning, since the
    unknown normaliser is constant in the actions. Its support is all of R^n, so
    it is planned to with the I-projection through the sigma-point expectation.

    Args:
        model: maps ``[..., n]`` to logits ``[..., 1]``.
        dim: state dimension ``n``.
    """

    arg_constraints: dict[str, constraints.Constraint] = {}
    support = constraints.real_vector
    support_is_finite = False

    def __init__(self, model: nn.Module, dim: int, validate_args: bool | None = None) -> None:
        self.model = model
        super().__init__(torch.Size(), torch.Size((check_positive_int("dim", dim),)), False)

    def logits(self, value: Tensor) -> Tensor:
        """Classifier logits ``[...]`` for ``value [..., n]``."""
        param = next(self.model.parameters())
        return self.model(value.to(param.dtype)).squeeze(-1).to(value.dtype)

    def log_prob(self, value: Tensor) -> Tensor:
        return nn.functional.logsigmoid(self.logits(value))

    @classmethod
    def fit(
        cls,
        positives: Tensor,
        negatives: Tensor,
        *,
        hidden: Sequence[int] = (32, 32),
        epochs: int = 300,
        lr: float = 1e-2,
        weight_decay: float = 1e-5,
        seed: int = 0,
    ) -> GoalClassifier:
        """Train an MLP with binary cross-entropy on goal samples vs negatives.

        Full-batch Adam, classes re-weighted to balance (paper Sec. 8.1: two
        hidden layers of 32 with ReLU).

        Args:
            positives: goal samples ``[N+, n]``.
            negatives: non-goal samples ``[N-, n]``.
        """
        check_event_vector("positives", positives)
        check_event_vector("negatives", negatives, positives.shape[-1])
        if positives.dim() != 2 or negatives.dim() != 2 or min(len(positives), len(negatives)) == 0:
            raise ValueError("positives and negatives must be non-empty [N, n] tensors")
        check_positive_int("epochs", epochs)
        n = positives.shape[-1]
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            model = mlp(n, hidden, 1).to(positives.dtype)
        x = torch.cat([positives, negatives])
        y = torch.cat([positives.new_ones(len(positives)), negatives.new_zeros(len(negatives))])
        pos_weight = torch.tensor(len(negatives) / len(positives), dtype=x.dtype)
        loss_fn = nn.BCEWithLogitsLoss(pos_weight=pos_weight)
        optimiser = torch.optim.Adam(model.parameters(), lr=lr, weight_decay=weight_decay)
        for _ in range(epochs):
            optimiser.zero_grad()
            loss = loss_fn(model(x).squeeze(-1), y)
            loss.backward()
            optimiser.step()
        model.eval()
        for p in model.parameters():
            p.requires_grad_(False)
        return cls(model, n)

    def accuracy(self, positives: Tensor, negatives: Tensor) -> float:
        """Fraction of ``positives`` and ``negatives`` classified correctly."""
        with torch.no_grad():
            hits = (self.logits(positives) > 0).sum() + (self.logits(negatives) <= 0).sum()
        return float(hits) / (len(positives) + len(negatives))
