"""
The experience stream as the node builds it from its parameter values, ROS-free.

One function, :func:`make_stream`, turns the values of experience_node's parameters (a mapping:
the node's declared values, or an offline evaluator's reading of the node's YAML file through
``cadenet_common.parameters.values_from_parameter_file``) into the :class:`ExperienceStream` the
node runs: scene embedder, scene database, weather classifier and the k-NN settings. So an
offline evaluation runs exactly what the node runs.

Nothing here raises for a bad file: what cannot be used is reported in the returned
:class:`StreamSetup` (``errors``: counter kind and message, for the node's error counter and log;
``warnings`` and ``infos`` for its log) and the stream degrades:

- no scene embedder (missing or corrupt ``embedding_weights``): no stream, no SED, no k-NN; the
  weather classifier alone still serves where it loads (``classifier``);
- an unusable SED file: an in-memory SED for this run;
- no weather classifier (none beside the SED: a warning; a configured or corrupt file: an error):
  the k-NN (or CLIP) serves.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import os
import pathlib
from typing import Mapping


@dataclass
class StreamSetup:
    stream: object | None                       # ExperienceStream, or None without an embedder
    classifier: object | None = None            # WeatherClassifier, also when there is no stream
    status: dict = field(default_factory=dict)  # one-line states: embedder, sed, classifier
    errors: list = field(default_factory=list)  # (error kind, message): count and log as errors
    warnings: list = field(default_factory=list)
    infos: list = field(default_factory=list)


def resolve_sed_path(values: Mapping) -> pathlib.Path:
    from cadenet_experience.sed import default_sed_path

    return pathlib.Path(os.path.expanduser(values["sed_path"] or str(default_sed_path())))


def classifier_path(values: Mapping) -> tuple[pathlib.Path, bool]:
    """(weights path, whether it was configured explicitly) for the weather classifier."""
    from cadenet_experience.weather_classifier import classifier_path_for

    if values["weather_classifier"]:
        return pathlib.Path(os.path.expanduser(values["weather_classifier"])), True
    return classifier_path_for(resolve_sed_path(values)), False


def load_weather_classifier(values: Mapping, setup: StreamSetup):
    """Return the classifier the values name (or the one beside the SED), or None with the reason in ``setup``."""
    if not values["classifier_enabled"]:
        setup.status["classifier"] = "disabled (classifier_enabled false)"
        return None
    from cadenet_experience.weather_classifier import ClassifierUnavailableError, load_classifier

    path, explicit = classifier_path(values)
    if not path.is_file() and not explicit:
        setup.status["classifier"] = f"none at {path}"
        setup.warnings.append(f"no weather classifier at {path} (seed_sed trains one beside the SED); the "
                              f"k-NN serves the weather")
        return None
    try:
        classifier = load_classifier(path)
    except ClassifierUnavailableError as error:
        setup.status["classifier"] = f"unavailable: {error}"
        setup.errors.append(("classifier_weights", f"{error}; the k-NN serves the weather"))
        return None
    cv = classifier.metadata.cross_validation.get("accuracy")
    setup.status["classifier"] = classifier.description + (f", cross-validated accuracy {cv:.3f}" if cv else "")
    setup.infos.append(f"weather classifier ready: {setup.status['classifier']}; classes "
                       f"{', '.join(classifier.conditions)}, temperature {classifier.temperature:.3f}")
    return classifier


def make_stream(values: Mapping) -> StreamSetup:
    """Build what experience_node runs from its parameter values; see the module doc."""
    from cadenet_experience.embedding import EmbeddingWeightsError, EmbeddingWeightsNotFoundError, SceneEmbedder
    from cadenet_experience.experience import ExperienceStream
    from cadenet_experience.sed import SceneEmbeddingDatabase

    setup = StreamSetup(None)
    try:
        embedder = SceneEmbedder(values["backbone"], values["embedding_weights"], values["input_size"],
                                 descriptor=values["descriptor"])
    except (EmbeddingWeightsNotFoundError, EmbeddingWeightsError, ValueError, OSError) as error:
        setup.status["embedder"] = f"unavailable: {error}"
        setup.errors.append(("embedding_weights", f"scene embedding unavailable, no k-NN and no SED this run: "
                                                  f"{error}"))
        setup.classifier = load_weather_classifier(values, setup)
        return setup
    setup.status["embedder"] = (f"{embedder.descriptor_id} {embedder.dimension}-d"
                                + (f" from {embedder.weights}" if embedder.weights else ""))
    path = resolve_sed_path(values)
    try:
        database = SceneEmbeddingDatabase(path, embedder.descriptor_id, embedder.dimension, values["max_entries"],
                                          values["sed_synchronous"])
        setup.status["sed"] = f"{path} ({values['sed_synchronous']})"
    except Exception as error:  # SedError, OSError, sqlite3.DatabaseError (a file that is not a database)
        setup.errors.append(("sed", f"SED {path} unusable ({type(error).__name__}: {error}); keeping this run's "
                                    f"scenes in memory only"))
        database = SceneEmbeddingDatabase(":memory:", embedder.descriptor_id, embedder.dimension,
                                          values["max_entries"])
        setup.status["sed"] = f"in memory only: {error}"
    sources = None if -1 in values["weather_vote_sources"] else list(values["weather_vote_sources"])
    conditions = [c.strip().lower() for c in values["weather_conditions"] if c.strip()]
    setup.infos.append(f"scene embedding {setup.status['embedder']}; SED {setup.status['sed']}: {len(database)} "
                       f"entries {database.count_by_condition()}"
                       + (f", {database.other_backbone_rows} of other descriptors ignored"
                          if database.other_backbone_rows else ""))
    if len(database) == 0 and database.other_backbone_rows:
        setup.warnings.append(
            f"the SED holds no {embedder.descriptor_id} rows, only {database.other_backbone_rows} of other "
            f"descriptors: seed it for this one (seed_sed --descriptor {embedder.descriptor}) or set the "
            f"descriptor parameter to the one it was seeded with")
    classifier = load_weather_classifier(values, setup)
    setup.classifier = classifier
    setup.stream = ExperienceStream(embedder, database, None, values["k"], values["weather_k"],
                                    values["weather_temperature"], values["recommendation_gain"], sources,
                                    conditions, values["weather_source"], values["cache_size"], classifier)
    return setup
