"""Rendering for ``render_mode="rgb_array"``: query | answered database image | a true match.

Each panel has a coloured border: the query's is neutral grey; the answer's is green when correct (TP),
red when wrong (FP) and grey when the localizer abstained; the true match's is green. A missing panel (an
abstention, or a query without positives) is drawn dark. Only numpy is used.
"""

from __future__ import annotations

import numpy as np

GREEN = (40, 200, 60)
RED = (220, 40, 40)
GREY = (160, 160, 160)
DARK = (30, 30, 30)


def _panel(image: np.ndarray | None, shape: tuple[int, int], colour: tuple[int, int, int], border: int) -> np.ndarray:
    h, w = shape
    out = np.empty((h + 2 * border, w + 2 * border, 3), dtype=np.uint8)
    out[...] = colour
    if image is None:
        out[border:border + h, border:border + w] = DARK
    else:
        img = np.asarray(image, dtype=np.uint8)
        if img.shape[:2] != (h, w):  # the database may differ in size only if the caller built it so
            ys = np.linspace(0, img.shape[0] - 1, h).round().astype(int)
            xs = np.linspace(0, img.shape[1] - 1, w).round().astype(int)
            img = img[ys][:, xs]
        out[border:border + h, border:border + w] = img[..., :3]
    return out


def render_answer(query: np.ndarray, answered: np.ndarray | None, true_match: np.ndarray | None,
                  outcome: str | None) -> np.ndarray:
    """The three panels side by side as one ``uint8`` RGB image.

    Args:
        query: the query frame ``H x W x 3``.
        answered: the answered database image, or ``None`` (abstained / nothing answered yet).
        true_match: a database image among the positives, or ``None`` (no positive / not yet revealed).
        outcome: ``"TP" | "FP" | "FN" | "TN"`` or ``None`` before the first answer.
    """
    h, w = np.asarray(query).shape[:2]
    border = max(2, min(h, w) // 32)
    answer_colour = {"TP": GREEN, "FP": RED}.get(outcome or "", GREY)
    panels = [_panel(query, (h, w), GREY, border),
              _panel(answered, (h, w), answer_colour, border),
              _panel(true_match, (h, w), GREEN if true_match is not None else GREY, border)]
    return np.concatenate(panels, axis=1)
