"""k-NN: the paper's recommendation score, the weather vote, the index (exact and projected)."""
import math

import numpy as np
import pytest

from cadenet_common.conditions import SOURCE_CLIP, SOURCE_GROUND_TRUTH, SOURCE_HEURISTIC, SOURCE_KNN
from cadenet_experience.knn import EmbeddingIndex, knn_query, recommend, recommendation_scores, top_k, weather_vote
from cadenet_experience.sed import SceneEmbeddingDatabase, SceneEntry


def test_recommendation_score_on_a_hand_made_neighbour_set():
    similarities = [0.95, 0.90, 0.80, 0.70, 0.60]
    delta_f1 = [-0.10, 0.00, 0.20, 0.50, math.nan]   # the two most similar did not improve detection
    scores = recommendation_scores(similarities, delta_f1)
    assert np.isneginf(scores[[0, 1, 4]]).all()      # filtered: delta <= 0 or unknown
    assert scores[2] == pytest.approx(0.80 * math.exp(2 * 0.20))
    assert scores[3] == pytest.approx(0.70 * math.exp(2 * 0.50))
    assert recommend(similarities, delta_f1) == 3    # 1.903 beats 1.193: a larger gain outweighs similarity
    # with the paper's gain 0 the most similar improving neighbour would win instead
    assert recommend(similarities, delta_f1, gain=0.0) == 2
    assert recommend(similarities, [0.0, -0.2, 0.0, -0.01, math.nan]) is None


def test_weather_vote_probabilities_are_similarity_softmax_votes():
    estimate = weather_vote([0.90, 0.85, 0.50], ["fog", "rain", "fog"], ("fog", "rain", "snow"), temperature=0.05)
    weights = np.exp((np.array([0.90, 0.85, 0.50]) - 0.90) / 0.05)
    expected_fog = (weights[0] + weights[2]) / weights.sum()
    assert estimate.conditions == ("fog", "rain", "snow")
    assert estimate.probabilities == pytest.approx([expected_fog, weights[1] / weights.sum(), 0.0])
    assert estimate.condition == "fog" and estimate.source == SOURCE_KNN and estimate.neighbours == 3
    assert estimate.top2_spread == pytest.approx(expected_fog - weights[1] / weights.sum())
    # a high temperature is a majority vote; a low one the nearest neighbour's label
    flat = weather_vote([0.90, 0.89, 0.88], ["rain", "fog", "fog"], temperature=100.0)
    assert flat.condition == "fog" and flat.probabilities == pytest.approx([2 / 3, 1 / 3], abs=1e-3)
    sharp = weather_vote([0.90, 0.89, 0.88], ["rain", "fog", "fog"], temperature=1e-3)
    assert sharp.condition == "rain"
    assert weather_vote([], []) is None


def test_weather_vote_severity_is_the_winners_weighted_mean():
    estimate = weather_vote([0.9, 0.9, 0.9], ["fog", "fog", "rain"], severities=[0.2, 0.6, 1.0])
    assert estimate.condition == "fog" and estimate.severity == pytest.approx(0.4)
    unknown = weather_vote([0.9], ["fog"], severities=[math.nan])
    assert math.isnan(unknown.severity)


def test_top_k_returns_the_largest_first():
    values = np.array([0.1, 0.9, 0.5, 0.7, 0.3])
    assert top_k(values, 3).tolist() == [1, 3, 2]
    assert top_k(values, 10).tolist() == [1, 3, 2, 4, 0]
    assert top_k(values, 0).tolist() == []


def clustered(rng, count, dimension, clusters=20, spread=0.3):
    """Return unit vectors around random centres: like scene embeddings, unlike isotropic noise."""
    centres = rng.standard_normal((clusters, dimension)).astype(np.float32)
    vectors = centres[rng.integers(0, clusters, count)] + spread * rng.standard_normal((count, dimension))
    return (vectors / np.linalg.norm(vectors, axis=1, keepdims=True)).astype(np.float32)


def test_projected_search_finds_the_exact_neighbours_with_exact_similarities():
    rng = np.random.default_rng(0)
    vectors = clustered(rng, 3000, 256)
    index = EmbeddingIndex(256, exact_limit=1000, reduced_dimension=32, candidates=256)
    index.add(vectors)
    assert index.approximate and index.projection is not None
    hits = 0
    for query in clustered(rng, 30, 256):
        exact_slots, exact_sims = index.search(query, 5, exact=True)
        slots, sims = index.search(query, 5)
        hits += len(set(slots.tolist()) & set(exact_slots.tolist()))
        np.testing.assert_allclose(sims, vectors[slots] @ query, rtol=1e-5)  # re-ranked exactly
        assert np.all(np.diff(sims) <= 1e-7)
    assert hits / (30 * 5) >= 0.95


def test_index_excludes_removed_and_left_out_slots():
    rng = np.random.default_rng(1)
    vectors = clustered(rng, 20, 8)
    index = EmbeddingIndex(8)
    slots = index.add(vectors)
    query = vectors[3]
    assert index.search(query, 1)[0].tolist() == [slots[3]]
    assert slots[3] not in index.search(query, 5, exclude=[slots[3]])[0].tolist()
    index.remove([slots[3]])
    assert slots[3] not in index.search(query, 20)[0].tolist() and len(index) == 19
    assert index.add(vectors[3:4]).tolist() == [slots[3]]  # the freed slot is reused
    with pytest.raises(KeyError):
        index.remove([999])


def sed_with(entries, dimension):
    database = SceneEmbeddingDatabase(":memory:", "test", dimension, max_entries=1000)
    database.append_many(entries)
    return database


def direction(angle_degrees):
    """Return a unit vector in the plane of the first two axes of 4-d space: cos(angle) to [1, 0, 0, 0]."""
    angle = math.radians(angle_degrees)
    return np.array([math.cos(angle), math.sin(angle), 0.0, 0.0], np.float32)


def test_knn_query_recommends_and_votes_from_the_database():
    # query = [1, 0, 0, 0]; neighbours at known cosine similarities
    entries = [
        SceneEntry(direction(10), "fog", SOURCE_GROUND_TRUTH, "dark_channel_dehaze", {"alpha": 0.6}, delta_f1=-0.05),
        SceneEntry(direction(20), "fog", SOURCE_GROUND_TRUTH, "dark_channel_dehaze", {"alpha": 0.8}, delta_f1=0.10),
        SceneEntry(direction(30), "rain", SOURCE_GROUND_TRUTH, "morphological_derain", {"gamma": 1.2}, delta_f1=0.30),
        SceneEntry(direction(80), "snow", SOURCE_GROUND_TRUTH, "clahe_lab", {"clip_limit": 2.0}, delta_f1=0.90),
    ]
    database = sed_with(entries, 4)
    query = direction(0)
    result = knn_query(database, query, k=3, weather_k=3, temperature=0.05)
    # among the 3 nearest (10, 20, 30 degrees) the derain entry scores highest: cos30 * e^0.6
    assert result.recommendation.filter_name == "morphological_derain"
    assert result.recommendation.parameters == {"gamma": 1.2}
    assert result.recommendation.score == pytest.approx(math.cos(math.radians(30)) * math.exp(0.6), rel=1e-5)
    assert result.neighbour_ids == [entries[0].id, entries[1].id, entries[2].id]
    assert result.estimate.condition == "fog"
    assert result.estimate.conditions == ("fog", "rain")
    assert result.estimate.probabilities.sum() == pytest.approx(1.0)
    # the snow entry (80 degrees) is not among k = 3, so its large delta does not count
    # leave-one-out: without the two fog entries, rain wins
    without_fog = knn_query(database, query, k=3, weather_k=2, exclude_ids=[entries[0].id, entries[1].id])
    assert without_fog.estimate.condition == "rain"
    assert entries[0].id not in without_fog.neighbour_ids


def test_only_trusted_labels_vote_on_the_weather():
    entries = [SceneEntry(direction(5), "snow", SOURCE_HEURISTIC, "clahe_lab", {}, confidence_delta=0.2),
               SceneEntry(direction(8), "snow", SOURCE_KNN, "clahe_lab", {}, confidence_delta=0.2),
               SceneEntry(direction(40), "fog", SOURCE_GROUND_TRUTH, "dark_channel_dehaze", {}, delta_f1=0.1),
               SceneEntry(direction(45), "fog", SOURCE_CLIP, "dark_channel_dehaze", {}, delta_f1=0.1)]
    database = sed_with(entries, 4)
    trusted = knn_query(database, direction(0), k=2, weather_k=2, weather_sources=(SOURCE_CLIP, SOURCE_GROUND_TRUTH))
    assert trusted.estimate.condition == "fog" and trusted.estimate.neighbours == 2
    # ... while the recommendation still uses the nearest scenes, whoever labelled them
    assert trusted.recommendation.filter_name == "clahe_lab"
    everyone = knn_query(database, direction(0), k=2, weather_k=2, weather_sources=None)
    assert everyone.estimate.condition == "snow"


def test_the_projection_is_refitted_as_the_store_grows_and_churns():
    rng = np.random.default_rng(2)
    index = EmbeddingIndex(16, exact_limit=100, reduced_dimension=8, max_capacity=400)
    index.add(clustered(rng, 100, 16))
    assert index.projection is None                    # exact search up to exact_limit
    index.add(clustered(rng, 1, 16))
    assert index.fitted_count == 101                   # fitted once past it
    index.add(clustered(rng, 99, 16))
    assert index.fitted_count == 101                   # not yet: 99 < 101 added since
    index.add(clustered(rng, 2, 16))
    assert index.fitted_count == 202                   # doubled
    # full and evicting: the projection follows the new scenes after as many additions
    for _ in range(202):
        index.remove([int(np.flatnonzero(index.valid)[0])])
        index.add(clustered(rng, 1, 16))
    assert index.added_since_fit < 202 and len(index) == 202


def test_the_batched_vote_of_the_evaluations_equals_the_nodes_weather_vote():
    from cadenet_experience.knn import vote_matrix

    rng = np.random.default_rng(3)
    similarities = rng.uniform(-1, 1, (30, 50))
    similarities[:, :3] = -np.inf          # left out (the query itself, its duplicates)
    names = ("fog", "rain", "sand", "snow")
    codes = rng.integers(0, 4, 50)
    for k, temperature in ((1, 0.05), (7, 0.05), (20, 0.2)):
        votes = vote_matrix(similarities, codes, 4, k, temperature)
        np.testing.assert_allclose(votes.sum(axis=1), 1.0)
        for row, probabilities in zip(similarities, votes):
            nearest = top_k(row, k)
            estimate = weather_vote(row[nearest], [names[c] for c in codes[nearest]], names, temperature)
            np.testing.assert_allclose(probabilities, estimate.probabilities, atol=1e-12)
    with pytest.raises(ValueError, match="temperature"):
        vote_matrix(similarities, codes, 4, 5, 0.0)
