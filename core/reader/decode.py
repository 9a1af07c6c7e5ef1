"""Token probabilities back to one character span per reference part."""

from __future__ import annotations

import numpy as np


def best_run(score: np.ndarray, allowed: np.ndarray) -> tuple[int, int] | None:
    """[i, j) of the contiguous run of ``allowed`` tokens with the largest positive sum of
    ``score`` (maximum subarray), or None when no token scores above 0."""
    best, best_ij = 0.0, None
    run, start = 0.0, 0
    for k in range(len(score)):
        if not allowed[k]:
            run, start = 0.0, k + 1
            continue
        if run <= 0:
            run, start = 0.0, k
        run += float(score[k])
        if run > best:
            best, best_ij = run, (start, k + 1)
    return best_ij


def char_span(offsets: np.ndarray, i: int, j: int, text: str) -> tuple[int, int]:
    """Characters of tokens [i, j), widened to whole words of ``text``."""
    s, e = int(offsets[i][0]), int(offsets[j - 1][1])
    while s > 0 and text[s - 1].isalnum():
        s -= 1
    while e < len(text) and (text[e].isalnum() or text[e] in "-'"):
        e += 1
    return s, e
