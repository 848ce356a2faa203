from setuptools import find_packages, setup

package_name = "cadenet_evaluation"

setup(
    name=package_name,
    version="0.2.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="CADENet developers",
    maintainer_email="cadenet@example.org",
    description="Offline evaluation and benchmarks of CADENet",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "benchmark_safety = cadenet_evaluation.benchmark_safety:main",
            "benchmark_isolation = cadenet_evaluation.benchmark_isolation:main",
            "benchmark_load = cadenet_evaluation.benchmark_load:main",
            "benchmark_tracker = cadenet_evaluation.benchmark_tracker:main",
            "detector_noise = cadenet_evaluation.detector_noise:main",
            "motion_error = cadenet_evaluation.motion_error:main",
            "evaluate_tracks_dawn = cadenet_evaluation.evaluate_tracks_dawn:main",
            "render_tracks = cadenet_evaluation.render_tracks:main",
            "benchmark_compressed = cadenet_evaluation.benchmark_compressed:main",
            "benchmark_quality = cadenet_evaluation.benchmark_quality:main",
            "benchmark_knn = cadenet_evaluation.benchmark_knn:main",
            "evaluate_wem = cadenet_evaluation.evaluate_wem:main",
            "evaluate_dawn = cadenet_evaluation.dawn.cli:main",
            "evaluate_graph = cadenet_evaluation.evaluate_graph:main",
            "evaluate_clips = cadenet_evaluation.evaluate_clips:main",
            "tracker_replay = cadenet_evaluation.tracker_replay:main",
            "export_detector = cadenet_evaluation.export_detector:main",
            "evaluate_pipeline = cadenet_evaluation.evaluate_pipeline:main",
            "evaluate_weather = cadenet_evaluation.evaluate_weather:main",
            "evaluate_descriptors = cadenet_evaluation.evaluate_descriptors:main",
            "cape_panels = cadenet_evaluation.cape_panels:main",
            "cadenet_soak = cadenet_evaluation.soak:main",
        ],
    },
)
