"""LangSplat / LERF relevancy of embeddings to a text query (CoRef-GS §III-C, docs/METHOD.md §4.4).

For an embedding φ (a leaf's or a pixel's), a query embedding q and canonical negatives c_i ∈
{"object", "things", "stuff", "texture"} (LangSplat `eval/openclip_encoder.py`):

    rel(φ, q) = min_i softmax(T·[cos(φ, q), cos(φ, c_i)])[0]                       (LERF Eq. 2)
              = min_i σ(T·(cos(φ, q) − cos(φ, c_i))) = σ(T·(cos(φ, q) − max_i cos(φ, c_i)))

with temperature T = 10. The sigmoid form is what is computed (one pass, stable); the tests
check it against the softmax definition. LangSplat's T = 10 is tuned for CLIP cosines; in the
MiniLM stand-in space the cosines spread differently (docs/METHOD.md §4.4), so T is a parameter.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from coquad.errors import CoquadError

if TYPE_CHECKING:  # pragma: no cover
    from methods.corefgs.text_encoder import TextEncoder


class RelevancyError(CoquadError):
    """Embeddings of mismatched widths or an empty negative set."""


#: LangSplat's canonical negative phrases.
CANONICAL_NEGATIVES: tuple[str, ...] = ("object", "things", "stuff", "texture")
#: LangSplat's softmax temperature.
TEMPERATURE = 10.0


def _unit(x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    return x / np.maximum(np.linalg.norm(x, axis=-1, keepdims=True), 1e-12)


def relevancy(
    phi: np.ndarray, query: np.ndarray, negatives: np.ndarray, temperature: float = TEMPERATURE
) -> np.ndarray:
    """LERF/LangSplat relevancy (module doc) of embeddings `phi` (..., D) to one query (D,) →
    shape (...), or to several queries (m, D) → (..., m). `negatives` (k, D), k ≥ 1. Inputs need
    not be normalised (cosines are taken)."""
    phi, q, neg = _unit(phi), _unit(query), _unit(negatives)
    if neg.ndim != 2 or len(neg) == 0:
        raise RelevancyError(f"negatives must be (k, D) with k ≥ 1, got shape {neg.shape}")
    if not (phi.shape[-1] == q.shape[-1] == neg.shape[-1]):
        raise RelevancyError(f"embedding widths differ: phi {phi.shape}, query {q.shape}, negatives {neg.shape}")
    cq = phi @ q.T  # (...,) or (..., m)
    cn = (phi @ neg.T).max(axis=-1)  # (...)
    if q.ndim == 2:
        cn = cn[..., None]
    x = float(temperature) * (cq - cn)
    # σ(x) without overflow for large |x|
    return np.where(x >= 0, 1.0 / (1.0 + np.exp(-np.abs(x))), np.exp(-np.abs(x)) / (1.0 + np.exp(-np.abs(x))))


class RelevancyScorer:
    """Relevancy of embeddings to query texts, with the negatives encoded once by `encoder`."""

    def __init__(
        self, encoder: TextEncoder, negatives: Sequence[str] = CANONICAL_NEGATIVES, temperature: float = TEMPERATURE
    ) -> None:
        if not negatives:
            raise RelevancyError("at least one negative phrase is needed")
        self.encoder = encoder
        self.negatives = tuple(negatives)
        self.negative_embeddings = encoder.encode(list(self.negatives))
        self.temperature = float(temperature)

    def score(self, phi: np.ndarray, text: str) -> np.ndarray:
        """rel(φ, text) for embeddings `phi` (..., D) → (...)."""
        return relevancy(phi, self.encoder.encode([text])[0], self.negative_embeddings, self.temperature)

    def score_many(self, phi: np.ndarray, texts: Sequence[str]) -> np.ndarray:
        """rel for several texts: (..., len(texts))."""
        return relevancy(phi, self.encoder.encode(list(texts)), self.negative_embeddings, self.temperature)


def top_candidates(scores: np.ndarray, k: int, min_score: float = 0.0) -> np.ndarray:
    """Indices of the ≤ k highest scores that are ≥ min_score, best first (ties: lower index)."""
    s = np.asarray(scores, dtype=np.float64).reshape(-1)
    order = np.lexsort((np.arange(len(s)), -s))
    return order[s[order] >= min_score][: max(0, int(k))]


__all__ = ["CANONICAL_NEGATIVES", "RelevancyError", "RelevancyScorer", "TEMPERATURE", "relevancy", "top_candidates"]
