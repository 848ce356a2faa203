"""
k nearest scenes (paper, module 6c): the filter recommendation rec* and a k-NN weather vote.

ROS-free, numpy only.

Search. Embeddings are L2-normalised, so cosine similarity is a matrix-vector product. Exact
brute force over all entries while there are at most ``exact_limit`` of them (default 10,000:
about 3 ms for 1280-d float32 on one core here). Above that, brute force over 100,000 x 1280
float32 takes ~33 ms (memory-bound: 512 MB read per query), so :class:`EmbeddingIndex` keeps a
PCA projection of every entry (``reduced_dimension`` = 128, ~2 ms for 100,000), takes the
``candidates`` best by the projected inner product and re-ranks those exactly on the full
vectors: the similarities it returns are exact, only the candidate set is approximate
(``benchmark_knn`` prints its recall against brute force).

Recommendation (paper, eq. of M6c): among the k = 5 nearest entries, those with delta-F1 > 0,
score(c) = sim(c) * exp(2 * c.delta_F1), rec* = argmax score.

Weather vote (ours; the paper's CLIP label has no k-NN counterpart): over the ``weather_k``
nearest entries, p(condition) = sum of w_i over neighbours of that condition / sum of all w_i,
with w_i = exp((sim_i - sim_max) / T), a softmax of the similarities at temperature T
(default 0.05, so a neighbour 0.05 less similar than the best counts e^-1 as much). With
T -> infinity it is a plain majority vote, with T -> 0 the 1-NN label. weather_k = 20 and T were
chosen with the default descriptor on the even-index DAWN images (``evaluate_descriptors``);
``evaluate_weather --loo`` prints the leave-one-out accuracy for a grid of weather_k and T.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import Sequence

import numpy as np

from cadenet_common.conditions import SOURCE_KNN
from cadenet_experience.weather_estimate import WeatherEstimate

DEFAULT_K = 5                  # paper: k = 5 nearest neighbours for rec*
DEFAULT_GAIN = 2.0             # paper: score = sim * exp(2 * delta_F1)
DEFAULT_WEATHER_K = 20         # neighbours voting on the weather (evaluate_descriptors: tuned on even-index DAWN)
DEFAULT_TEMPERATURE = 0.05     # softmax temperature of the similarity-weighted weather vote (same tuning)


def top_k(similarities: np.ndarray, k: int) -> np.ndarray:
    """Return the indices of the ``k`` largest values, largest first (argpartition, then a sort of k)."""
    k = min(int(k), similarities.shape[0])
    if k <= 0:
        return np.zeros(0, np.int64)
    if k < similarities.shape[0]:
        part = np.argpartition(similarities, -k)[-k:]
    else:
        part = np.arange(similarities.shape[0])
    return part[np.argsort(-similarities[part], kind="stable")]


def recommendation_scores(similarities, quality, gain: float = DEFAULT_GAIN,
                          min_quality: float = 0.0) -> np.ndarray:
    """
    Score each entry as sim * exp(gain * quality) where quality > ``min_quality``, else -inf.

    ``quality`` is each neighbour's delta-F1 (or its proxy, the confidence delta); NaN (unknown)
    counts as not improving.
    """
    similarities = np.asarray(similarities, np.float64)
    quality = np.asarray(quality, np.float64)
    with np.errstate(invalid="ignore"):
        eligible = np.isfinite(quality) & (quality > min_quality)
    scores = np.full(similarities.shape, -np.inf)
    scores[eligible] = similarities[eligible] * np.exp(gain * quality[eligible])
    return scores


def recommend(similarities, quality, gain: float = DEFAULT_GAIN, min_quality: float = 0.0) -> int | None:
    """Return the position of rec* among the neighbours, or None if none improved detection."""
    scores = recommendation_scores(similarities, quality, gain, min_quality)
    if scores.size == 0 or not np.isfinite(scores).any():
        return None
    return int(np.argmax(scores))


def weather_vote(similarities, neighbour_conditions: Sequence[str], candidates: Sequence[str] | None = None,
                 temperature: float = DEFAULT_TEMPERATURE, severities=None) -> WeatherEstimate | None:
    """
    Similarity-softmax votes of the neighbours (see the module doc); None with no neighbours.

    ``candidates`` fixes the conditions reported (and their order); by default the neighbours'
    own conditions, sorted. Votes for a condition outside ``candidates`` are dropped. The
    severity is the vote-weighted mean of the winning condition's neighbours' known severities.
    """
    similarities = np.asarray(similarities, np.float64)
    if similarities.size == 0:
        return None
    if temperature <= 0:
        raise ValueError(f"weather vote temperature must be > 0, got {temperature}")
    conditions = np.asarray(list(neighbour_conditions), dtype=object)
    candidates = tuple(candidates) if candidates else tuple(sorted(set(conditions.tolist())))
    weights = np.exp((similarities - similarities.max()) / temperature)
    code = {name: i for i, name in enumerate(candidates)}
    codes = np.array([code.get(c, -1) for c in conditions], np.int64)
    known = codes >= 0
    if not known.any():
        return None
    votes = np.bincount(codes[known], weights=weights[known], minlength=len(candidates))
    estimate = WeatherEstimate.from_scores(candidates, votes, SOURCE_KNN, neighbours=int(known.sum()))
    if severities is not None:
        severities = np.asarray(severities, np.float64)
        winners = known & (codes == estimate.index) & np.isfinite(severities)
        if winners.any():
            estimate.severity = float(np.average(severities[winners], weights=weights[winners]))
    return estimate


def vote_matrix(similarities: np.ndarray, codes: np.ndarray, classes: int, k: int,
                temperature: float = DEFAULT_TEMPERATURE) -> np.ndarray:
    """
    :func:`weather_vote` for many queries at once (evaluations): (Q, classes) probabilities.

    ``similarities``: (Q, N), -inf where a stored entry must not be used (the query itself, its
    near-duplicates); ``codes``: (N,) class index of each stored entry. Each row votes with its
    ``k`` most similar usable entries, weights exp((sim - sim_max) / T), as the node does.
    """
    if temperature <= 0:
        raise ValueError(f"weather vote temperature must be > 0, got {temperature}")
    similarities = np.asarray(similarities, np.float64)
    k = min(int(k), similarities.shape[1])
    nearest = np.argpartition(-similarities, k - 1, axis=1)[:, :k]
    sims = np.take_along_axis(similarities, nearest, axis=1)
    best = sims.max(axis=1, keepdims=True)
    with np.errstate(invalid="ignore"):
        weights = np.where(np.isfinite(sims), np.exp((sims - best) / temperature), 0.0)
    votes = np.zeros((similarities.shape[0], classes))
    np.add.at(votes, (np.repeat(np.arange(similarities.shape[0]), k), np.asarray(codes)[nearest].ravel()),
              weights.ravel())
    return votes / np.maximum(votes.sum(axis=1, keepdims=True), 1e-300)


class EmbeddingIndex:
    """
    Unit embeddings in reusable slots, with exact or PCA-candidate cosine search.

    ``add`` fills freed slots first, so eviction never copies the matrix; a freed slot is zeroed
    and masked out. Memory: capacity x dimension x 4 B for the full vectors (512 MB for
    100,000 x 1280) plus capacity x reduced_dimension x 4 B once the projection is in use.
    """

    def __init__(self, dimension: int, exact_limit: int = 10_000, reduced_dimension: int = 128,
                 candidates: int = 256, max_capacity: int | None = None, fit_sample: int = 4096,
                 seed: int = 0):
        if dimension <= 0:
            raise ValueError(f"embedding dimension must be > 0, got {dimension}")
        self.dimension = int(dimension)
        self.exact_limit = int(exact_limit)
        self.reduced_dimension = int(min(reduced_dimension, dimension))
        self.candidates = int(candidates)
        self.max_capacity = max_capacity
        self.fit_sample = int(fit_sample)
        self._rng = np.random.default_rng(seed)
        self.vectors = np.zeros((0, self.dimension), np.float32)
        self.valid = np.zeros(0, bool)
        self.used = 0                   # slots ever handed out (a prefix of the arrays)
        self._free: list[int] = []
        self.projection: np.ndarray | None = None   # (reduced, dimension)
        self.mean: np.ndarray | None = None
        self.reduced: np.ndarray | None = None      # (capacity, reduced)
        self.fitted_count = 0
        self.added_since_fit = 0

    def __len__(self) -> int:
        return self.used - len(self._free)

    @property
    def approximate(self) -> bool:
        return self.projection is not None and len(self) > self.exact_limit

    def _grow(self, needed: int) -> None:
        capacity = self.vectors.shape[0]
        if needed <= capacity:
            return
        new_capacity = max(needed, 2 * capacity, 1024)
        if self.max_capacity:
            new_capacity = max(needed, min(new_capacity, int(self.max_capacity)))
        vectors = np.zeros((new_capacity, self.dimension), np.float32)
        vectors[:capacity] = self.vectors
        valid = np.zeros(new_capacity, bool)
        valid[:capacity] = self.valid
        self.vectors, self.valid = vectors, valid
        if self.reduced is not None:
            reduced = np.zeros((new_capacity, self.reduced_dimension), np.float32)
            reduced[:capacity] = self.reduced
            self.reduced = reduced

    @property
    def needs_fit(self) -> bool:
        """
        Return True when the projection is due.

        Past ``exact_limit`` without one, or as many vectors added since the fit as it was fitted on (the store doubled,
        or, once full under eviction, was renewed: the projection follows the drift of the scenes).
        """
        return len(self) > self.exact_limit and (self.projection is None or self.added_since_fit >= self.fitted_count)

    def add(self, vectors: np.ndarray, fit: bool = True) -> np.ndarray:
        """
        Store rows (already unit norm); returns their slots.

        Refits the projection when due (~1 s at 1280-d), unless ``fit`` is False (bulk loading: call :meth:`fit` once
        after).
        """
        vectors = np.asarray(vectors, np.float32).reshape(-1, self.dimension)
        count = len(vectors)
        reuse = [self._free.pop() for _ in range(min(count, len(self._free)))]
        fresh = count - len(reuse)
        self._grow(self.used + fresh)
        slots = np.array(reuse + list(range(self.used, self.used + fresh)), np.int64)
        self.used += fresh
        self.added_since_fit += count
        self.vectors[slots] = vectors
        self.valid[slots] = True
        if self.reduced is not None:
            self.reduced[slots] = (vectors - self.mean) @ self.projection.T
        if fit and self.needs_fit:
            self.fit()
        return slots

    def remove(self, slots) -> None:
        slots = np.atleast_1d(np.asarray(slots, np.int64))
        if slots.size == 0:
            return
        if not self.valid[slots].all():
            raise KeyError(f"slots {slots[~self.valid[slots]].tolist()} are not in use")
        self.valid[slots] = False
        self.vectors[slots] = 0.0
        if self.reduced is not None:
            self.reduced[slots] = 0.0
        self._free.extend(int(s) for s in slots)

    def fit(self) -> None:
        """PCA of a random sample (``fit_sample`` rows) of the stored vectors; projects them all."""
        live = np.flatnonzero(self.valid[: self.used])
        if live.size <= self.reduced_dimension:
            return
        sample = live if live.size <= self.fit_sample else self._rng.choice(live, self.fit_sample, replace=False)
        data = self.vectors[sample]
        mean = data.mean(axis=0)
        centred = data - mean
        covariance = (centred.T @ centred).astype(np.float64)  # float32 product: ~0.6 s at 4096 x 1280
        _, eigenvectors = np.linalg.eigh(covariance)  # ascending eigenvalues
        self.projection = np.ascontiguousarray(eigenvectors[:, ::-1][:, : self.reduced_dimension].T, np.float32)
        self.mean = mean
        self.reduced = np.zeros((self.vectors.shape[0], self.reduced_dimension), np.float32)
        self.reduced[live] = (self.vectors[live] - self.mean) @ self.projection.T
        self.fitted_count = int(live.size)
        self.added_since_fit = 0

    def search(self, query: np.ndarray, k: int, exclude=None, allowed: np.ndarray | None = None,
               exact: bool | None = None) -> tuple[np.ndarray, np.ndarray]:
        """
        (slots, similarities) of the ``k`` most similar stored vectors, most similar first.

        ``exclude``: slots never returned (leave-one-out). ``allowed``: a boolean mask over the
        used slots; only those may be returned. ``exact`` forces brute force (True) or the
        projection (False); by default the projection is used above ``exact_limit``.
        The similarities returned are always exact.
        """
        query = np.asarray(query, np.float32).reshape(self.dimension)
        if len(self) == 0 or k <= 0:
            return np.zeros(0, np.int64), np.zeros(0, np.float32)
        use_projection = self.projection is not None and (self.approximate if exact is None else not exact)
        if use_projection:
            scores = self.reduced[: self.used] @ (self.projection @ query)
        else:
            scores = self.vectors[: self.used] @ query
        scores[~self.valid[: self.used]] = -np.inf
        if allowed is not None:
            scores[~np.asarray(allowed, bool)[: self.used]] = -np.inf
        if exclude is not None:
            scores[np.asarray(exclude, np.int64)] = -np.inf
        if use_projection:
            candidates = top_k(scores, max(self.candidates, k))
            candidates = candidates[np.isfinite(scores[candidates])]
            similarities = self.vectors[candidates] @ query
            order = top_k(similarities, k)
            return candidates[order], similarities[order].astype(np.float32)
        order = top_k(scores, k)
        order = order[np.isfinite(scores[order])]
        return order, scores[order].astype(np.float32)


@dataclass
class Recommendation:
    """rec*: the CAPE filter and parameters of the best-scoring improving neighbour."""

    filter_name: str
    parameters: dict
    score: float
    similarity: float
    quality: float
    entry_id: int


@dataclass
class KnnResult:
    estimate: WeatherEstimate | None
    recommendation: Recommendation | None
    neighbour_ids: list[int] = field(default_factory=list)
    similarities: list[float] = field(default_factory=list)


def knn_query(database, embedding: np.ndarray, k: int = DEFAULT_K, weather_k: int = DEFAULT_WEATHER_K,
              temperature: float = DEFAULT_TEMPERATURE, gain: float = DEFAULT_GAIN,
              candidates: Sequence[str] | None = None, weather_sources: Sequence[int] | None = None,
              exclude_ids: Sequence[int] = ()) -> KnnResult:
    """
    rec* from the ``k`` nearest SED entries and the weather vote of the ``weather_k`` nearest.

    ``weather_sources``: only entries whose condition came from one of these WeatherState
    sources vote on the weather (so the stream does not vote with its own past guesses); None
    lets every entry vote. ``exclude_ids``: SED ids never used (leave-one-out evaluation).
    """
    with database.lock:
        exclude = database.slots_of(exclude_ids) if len(exclude_ids) else None
        reach = max(k, weather_k)
        # One search serves both: rec* takes the first k, the vote the first weather_k trusted.
        pool = reach if weather_sources is None else max(reach, 4 * weather_k, 64)
        slots, similarities = database.index.search(embedding, pool, exclude=exclude)
        vote_slots, vote_sims = slots[:weather_k], similarities[:weather_k]
        if weather_sources is not None and weather_k > 0:
            sources = np.asarray(list(weather_sources))
            trusted = np.isin(database.condition_sources[slots], sources)
            vote_slots, vote_sims = slots[trusted][:weather_k], similarities[trusted][:weather_k]
            if len(vote_slots) < weather_k:
                # Trusted entries are rare near this scene: search among them only.
                allowed = np.isin(database.condition_sources[: database.index.used], sources)
                if allowed.sum() > len(vote_slots):
                    vote_slots, vote_sims = database.index.search(embedding, weather_k, exclude=exclude,
                                                                  allowed=allowed)
        estimate = weather_vote(vote_sims, database.conditions[vote_slots], candidates, temperature,
                                database.severities[vote_slots]) if len(vote_slots) else None
        rec_slots, rec_sims = slots[:k], similarities[:k]
        best = recommend(rec_sims, database.quality[rec_slots], gain) if len(rec_slots) else None
        recommendation = None
        if best is not None:
            slot = rec_slots[best]
            quality = float(database.quality[slot])
            recommendation = Recommendation(
                filter_name=str(database.filter_names[slot]), parameters=dict(database.filter_parameters[slot]),
                score=float(rec_sims[best] * math.exp(gain * quality)), similarity=float(rec_sims[best]),
                quality=quality, entry_id=int(database.ids[slot]))
        return KnnResult(estimate, recommendation, [int(i) for i in database.ids[rec_slots]],
                         [float(s) for s in rec_sims])
