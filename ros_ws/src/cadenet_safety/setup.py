import glob

from setuptools import find_packages, setup

package_name = "cadenet_safety"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob.glob("config/*.yaml") + glob.glob("config/*.xml")),
        ("share/" + package_name + "/launch", glob.glob("launch/*.launch.py")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="CADENet developers",
    maintainer_email="cadenet@example.org",
    description="CADENet safety stream (Thread S: YOLO11n on every newest frame), the Kalman temporal tracker, the DAWN bag tools, the bag player and the launcher; also the detector wrapper, box type and image conversion the other packages share.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "safety_node = cadenet_safety.safety_node:main",
            "tracker_node = cadenet_safety.tracker_node:main",
            "bag_player = cadenet_safety.player_node:main",
            "make_bag = cadenet_safety.make_bag:main",
            "cadenet_launch = cadenet_safety.launcher:main",
            "cadenet_demo = cadenet_safety.demo:main",
            "benchmark_safety = cadenet_safety.benchmark_safety:main",
            "benchmark_tracker = cadenet_safety.benchmark_tracker:main",
        ],
    },
)
