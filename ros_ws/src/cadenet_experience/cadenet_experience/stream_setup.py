"""
The experience stream as the node builds it from its parameter values, ROS-free.

:class:`StreamConfig` is what the stream reads of experience_node's parameters, typed, made once from their values
(a mapping: the node's declared values, or an offline evaluator's reading of the node's YAML file through
``cadenet_common.parameters.values_from_parameter_file``). One function, :func:`make_stream`, turns it into the
:class:`ExperienceStream` the node runs: scene embedder, scene database, weather classifier and the k-NN settings.
So an offline evaluation runs exactly what the node runs.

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

from dataclasses import dataclass, field, fields
import os
import pathlib
from typing import Mapping


@dataclass(frozen=True)
class StreamConfig:
    """The experience stream's settings: experience_node's parameters of the same names (node_parameters)."""

    sed_path: str
    max_entries: int
    sed_synchronous: str
    backbone: str
    descriptor: str
    embedding_weights: str
    input_size: int
    k: int
    weather_k: int
    weather_temperature: float
    recommendation_gain: float
    weather_vote_sources: tuple[int, ...]
    weather_conditions: tuple[str, ...]
    weather_source: str
    cache_size: int
    classifier_enabled: bool
    weather_classifier: str

    @classmethod
    def from_values(cls, values: Mapping) -> StreamConfig:
        """Return the settings from the node's parameter values (a KeyError names those missing)."""
        missing = [f.name for f in fields(cls) if f.name not in values]
        if missing:
            raise KeyError(f"experience stream settings without {missing}")
        items = {f.name: values[f.name] for f in fields(cls)}
        items["weather_vote_sources"] = tuple(int(v) for v in items["weather_vote_sources"])
        items["weather_conditions"] = tuple(str(c) for c in items["weather_conditions"])
        return cls(**items)

    @classmethod
    def defaults(cls) -> StreamConfig:
        """Return the settings the node declares by default."""
        from cadenet_experience.node_parameters import PARAMETERS

        return cls.from_values({spec.name: spec.default for spec in PARAMETERS})

    @property
    def sed_file(self) -> pathlib.Path:
        """Return the SED file: ``sed_path``, else ``$CADENET_SED``, else the default path."""
        from cadenet_experience.sed import default_sed_path

        return pathlib.Path(os.path.expanduser(self.sed_path or str(default_sed_path())))

    @property
    def classifier_file(self) -> tuple[pathlib.Path, bool]:
        """(weights path, whether it was configured explicitly) for the weather classifier."""
        from cadenet_experience.weather_classifier import classifier_path_for

        if self.weather_classifier:
            return pathlib.Path(os.path.expanduser(self.weather_classifier)), True
        return classifier_path_for(self.sed_file), False

    @property
    def vote_sources(self) -> list[int] | None:
        """Return the WeatherState sources whose SED labels vote; None: all (``[-1]``)."""
        return None if -1 in self.weather_vote_sources else list(self.weather_vote_sources)

    @property
    def conditions(self) -> list[str]:
        """Return the conditions the k-NN vote reports; empty: those in the SED."""
        return [c.strip().lower() for c in self.weather_conditions if c.strip()]


@dataclass
class StreamSetup:
    stream: object | None                       # ExperienceStream, or None without an embedder
    classifier: object | None = None            # WeatherClassifier, also when there is no stream
    status: dict = field(default_factory=dict)  # one-line states: embedder, sed, classifier
    errors: list = field(default_factory=list)  # (error kind, message): count and log as errors
    warnings: list = field(default_factory=list)
    infos: list = field(default_factory=list)


def load_weather_classifier(config: StreamConfig, setup: StreamSetup):
    """Return the classifier the settings name (or the one beside the SED), or None with the reason in ``setup``."""
    if not config.classifier_enabled:
        setup.status["classifier"] = "disabled (classifier_enabled false)"
        return None
    from cadenet_experience.weather_classifier import ClassifierUnavailableError, load_classifier

    path, explicit = config.classifier_file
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


def make_stream(config: StreamConfig) -> StreamSetup:
    """Build what experience_node runs from its settings; see the module doc."""
    from cadenet_experience.embedding import EmbeddingWeightsError, EmbeddingWeightsNotFoundError, SceneEmbedder
    from cadenet_experience.experience import ExperienceStream
    from cadenet_experience.sed import SceneEmbeddingDatabase

    setup = StreamSetup(None)
    try:
        embedder = SceneEmbedder(config.backbone, config.embedding_weights, config.input_size,
                                 descriptor=config.descriptor)
    except (EmbeddingWeightsNotFoundError, EmbeddingWeightsError, ValueError, OSError) as error:
        setup.status["embedder"] = f"unavailable: {error}"
        setup.errors.append(("embedding_weights", f"scene embedding unavailable, no k-NN and no SED this run: "
                                                  f"{error}"))
        setup.classifier = load_weather_classifier(config, setup)
        return setup
    setup.status["embedder"] = (f"{embedder.descriptor_id} {embedder.dimension}-d"
                                + (f" from {embedder.weights}" if embedder.weights else ""))
    path = config.sed_file
    try:
        database = SceneEmbeddingDatabase(path, embedder.descriptor_id, embedder.dimension, config.max_entries,
                                          config.sed_synchronous)
        setup.status["sed"] = f"{path} ({config.sed_synchronous})"
    except Exception as error:  # SedError, OSError, sqlite3.DatabaseError (a file that is not a database)
        setup.errors.append(("sed", f"SED {path} unusable ({type(error).__name__}: {error}); keeping this run's "
                                    f"scenes in memory only"))
        database = SceneEmbeddingDatabase(":memory:", embedder.descriptor_id, embedder.dimension,
                                          config.max_entries)
        setup.status["sed"] = f"in memory only: {error}"
    setup.infos.append(f"scene embedding {setup.status['embedder']}; SED {setup.status['sed']}: {len(database)} "
                       f"entries {database.count_by_condition()}"
                       + (f", {database.other_backbone_rows} of other descriptors ignored"
                          if database.other_backbone_rows else ""))
    if len(database) == 0 and database.other_backbone_rows:
        setup.warnings.append(
            f"the SED holds no {embedder.descriptor_id} rows, only {database.other_backbone_rows} of other "
            f"descriptors: seed it for this one (seed_sed --descriptor {embedder.descriptor}) or set the "
            f"descriptor parameter to the one it was seeded with")
    classifier = load_weather_classifier(config, setup)
    setup.classifier = classifier
    setup.stream = ExperienceStream(embedder, database, None, config.k, config.weather_k, config.weather_temperature,
                                    config.recommendation_gain, config.vote_sources, config.conditions,
                                    config.weather_source, config.cache_size, classifier)
    return setup
