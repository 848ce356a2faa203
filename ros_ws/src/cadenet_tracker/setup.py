import glob

from setuptools import find_packages, setup

package_name = "cadenet_tracker"

setup(
    name=package_name,
    version="0.2.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob.glob("config/*.yaml") + glob.glob("config/*.xml")),
        ("share/" + package_name + "/config/presets", glob.glob("config/presets/*.yaml")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="CADENet developers",
    maintainer_email="cadenet@example.org",
    description="The Kalman temporal tracker (KTT)",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "tracker_node = cadenet_tracker.tracker_node:main",
        ],
    },
)
