"""
The weather conditions and weather-estimate sources of CADENet, defined once.

``CONDITIONS`` is the paper's W without "clear" (DAWN's four folders); the source ids are the
values of ``cadenet_msgs/WeatherState.SOURCE_*`` (a test checks they agree), kept here so that
ROS-free code can use them.
"""
CONDITIONS = ("fog", "rain", "sand", "snow")
CONDITIONS_WITH_CLEAR = CONDITIONS + ("clear",)

SOURCE_HEURISTIC = 0     # the quality stream's WEM threshold rules
SOURCE_CLIP = 1          # CLIP zero-shot prompts
SOURCE_KNN = 2           # k nearest scenes of the scene embedding database
SOURCE_GROUND_TRUTH = 3  # a dataset label
SOURCE_CLASSIFIER = 4    # the experience stream's weather classifier, trained on labelled scenes (seed_sed)
SOURCE_NAMES = {SOURCE_HEURISTIC: "heuristic", SOURCE_CLIP: "clip", SOURCE_KNN: "knn",
                SOURCE_GROUND_TRUTH: "ground_truth", SOURCE_CLASSIFIER: "classifier"}
