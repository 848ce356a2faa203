"""The experience stream without ROS: empty state, k-NN estimate, feedback matched by stamp."""
import math

import numpy as np
import pytest

from cadenet_common.conditions import SOURCE_CLIP, SOURCE_GROUND_TRUTH, SOURCE_KNN
from cadenet_experience.experience import ExperienceStream, FEEDBACK_CACHED, FEEDBACK_LAZY, FEEDBACK_UNMATCHED
from cadenet_experience.sed import SceneEmbeddingDatabase, SceneEntry
from cadenet_experience.weather_estimate import WeatherEstimate


class MeanColourEmbedder:
    """A stand-in embedder: the frame's mean BGR colour, unit norm (the stream only needs the API)."""

    backbone, dimension, input_size = "mean_colour", 3, 8

    def __init__(self):
        self.calls = 0

    def resize(self, bgr):
        return bgr[:8, :8].copy()

    def embed(self, bgr):
        self.calls += 1
        vector = bgr.reshape(-1, 3).mean(axis=0).astype(np.float32) + 1e-3
        return vector / np.linalg.norm(vector)


def frame(bgr):
    return np.full((16, 16, 3), bgr, np.uint8)


@pytest.fixture
def stream(tmp_path):
    database = SceneEmbeddingDatabase(tmp_path / "sed.sqlite3", "mean_colour", 3, max_entries=100)
    yield ExperienceStream(MeanColourEmbedder(), database, cache_size=4)
    database.close()


def test_an_empty_sed_and_no_clip_give_no_estimate(stream):
    result = stream.process(1, frame((200, 10, 10)))
    assert result.estimate is None and result.recommendation is None
    assert result.embedding.shape == (3,)


def test_the_knn_estimate_and_recommendation_come_from_the_sed(stream):
    embed = stream.embedder.embed
    stream.database.append_many([
        SceneEntry(embed(frame((250, 20, 20))), "snow", SOURCE_GROUND_TRUTH, "clahe_lab", {"clip_limit": 2.0},
                   delta_f1=0.1),
        SceneEntry(embed(frame((20, 20, 250))), "sand", SOURCE_GROUND_TRUTH, "clahe_lab", {"clip_limit": 3.0},
                   delta_f1=0.2)])
    result = stream.process(2, frame((240, 30, 30)))
    assert result.estimate.source == SOURCE_KNN and result.estimate.condition == "snow"
    assert result.recommendation is not None and result.recommendation.filter_name == "clahe_lab"
    assert "knn" in result.times and "embed" in result.times


def test_clip_serves_when_loaded_and_knn_still_recommends(stream):
    class FixedClip:
        def classify(self, bgr):
            return WeatherEstimate.from_scores(("fog", "rain"), [0.3, 0.7], SOURCE_CLIP)

    stream.database.append(SceneEntry(stream.embedder.embed(frame((9, 9, 9))), "fog", SOURCE_GROUND_TRUTH,
                                      "dark_channel_dehaze", {"alpha": 0.7}, delta_f1=0.1))
    stream.clip = FixedClip()
    result = stream.process(3, frame((9, 9, 9)))
    assert result.estimate.source == SOURCE_CLIP and result.estimate.condition == "rain"
    assert result.estimate.neighbours == 1
    assert result.recommendation.filter_name == "dark_channel_dehaze"
    stream.weather_source = "knn"
    assert stream.process(4, frame((9, 9, 9))).estimate.source == SOURCE_KNN


def test_feedback_is_matched_by_stamp_cached_lazy_or_unmatched(stream):
    processed = frame((100, 150, 200))
    stream.remember_frame(10, processed)
    stream.process(10, processed)
    calls = stream.embedder.calls
    entry_id, how = stream.add_feedback(10, "Fog", SOURCE_KNN, "dark_channel_dehaze", {"alpha": 0.6}, 0.05,
                                        severity=0.3, stamp_seconds=1e-8)
    assert how == FEEDBACK_CACHED and stream.embedder.calls == calls  # no second embedding
    stored = stream.database.entry(entry_id)
    assert stored.condition == "fog" and stored.condition_source == SOURCE_KNN
    assert stored.confidence_delta == pytest.approx(0.05) and math.isnan(stored.delta_f1)
    assert stored.origin == "feedback" and stored.filter_parameters == {"alpha": 0.6}
    np.testing.assert_allclose(stored.embedding, stream.embedder.embed(processed), atol=1e-6)

    skipped = frame((10, 200, 10))  # offered but never processed (the worker was busy)
    stream.remember_frame(11, skipped)
    _, how = stream.add_feedback(11, "rain", SOURCE_KNN, "morphological_derain", {}, -0.01)
    assert how == FEEDBACK_LAZY

    for stamp in range(20, 25):  # push stamp 10 and 11 out of the 4-frame caches
        stream.remember_frame(stamp, skipped)
    entry_id, how = stream.add_feedback(12, "rain", SOURCE_KNN, "morphological_derain", {}, 0.0)
    assert (entry_id, how) == (None, FEEDBACK_UNMATCHED)
    assert len(stream.database) == 2


def test_bad_feedback_is_rejected(stream):
    stream.remember_frame(1, frame((1, 2, 3)))
    with pytest.raises(ValueError, match="condition"):
        stream.add_feedback(1, "  ", SOURCE_KNN, "identity", {}, 0.0)
    with pytest.raises(ValueError, match="not finite"):
        stream.add_feedback(1, "fog", SOURCE_KNN, "identity", {"alpha": float("nan")}, 0.0)
    assert len(stream.database) == 0


def test_the_classifier_serves_first_in_auto_and_is_not_run_for_knn(stream):
    from cadenet_common.conditions import SOURCE_CLASSIFIER

    class CountingClassifier:
        input_size = 8

        def __init__(self):
            self.views = []

        def classify(self, bgr):
            self.views.append(bgr.shape)
            return WeatherEstimate.from_scores(("fog", "snow"), [0.2, 0.8], SOURCE_CLASSIFIER)

    class FixedClip:
        def classify(self, bgr):
            raise AssertionError("CLIP must not run while the classifier serves")

    stream.database.append(SceneEntry(stream.embedder.embed(frame((9, 9, 9))), "fog", SOURCE_GROUND_TRUTH))
    stream.classifier, stream.clip = CountingClassifier(), FixedClip()
    big = frame((9, 9, 9))
    result = stream.process(5, big, stream.remember_frame(5, big))
    assert result.estimate.source == SOURCE_CLASSIFIER and result.estimate.condition == "snow"
    assert result.classifier is result.estimate and result.knn.estimate.condition == "fog"
    assert result.estimate.neighbours == 1 and stream.classifier.views == [(8, 8, 3)]  # the small copy, reused
    stream.weather_source = "knn"
    assert stream.process(6, big).estimate.source == SOURCE_KNN and len(stream.classifier.views) == 1
