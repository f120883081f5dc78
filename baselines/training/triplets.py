"""The weakly supervised triplet ranking loss of docs/algorithms.md section 3.2.

``L = (1 / sum_t N_t) * sum_t sum_{n in negatives(t)} max(0, ||q_t - p_t||_2 - ||q_t - n||_2 + m)``

with ``m = sqrt(0.1)``: PyTorch's ``TripletMarginLoss(margin=sqrt(0.1), p=2)`` summed over every
(query, negative) pair of the batch, divided by the total number of negatives (not by the number of
tuples, so a tuple with 10 negatives weighs 10 times one with 1).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from baselines.training.mining import MARGIN


def triplet_loss(query: torch.Tensor, positive: torch.Tensor, negatives: torch.Tensor, owner: torch.Tensor, *,
                 margin: float = MARGIN) -> torch.Tensor:
    """The batch loss.

    Args:
        query, positive: ``[B, D]`` descriptors of the B tuples' queries and positives.
        negatives: ``[M, D]`` descriptors of all negatives of the batch.
        owner: int64 ``[M]``, the tuple (row of ``query``) each negative belongs to.
    """
    if negatives.shape[0] == 0:
        raise ValueError("a triplet batch needs at least one negative")
    if owner.shape[0] != negatives.shape[0]:
        raise ValueError(f"owner has {owner.shape[0]} entries for {negatives.shape[0]} negatives")
    total = F.triplet_margin_loss(query[owner], positive[owner], negatives, margin=margin, p=2, reduction="sum")
    return total / negatives.shape[0]
