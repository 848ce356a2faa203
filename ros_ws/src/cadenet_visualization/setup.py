import glob

from setuptools import find_packages, setup

package_name = "cadenet_visualization"

setup(
    name=package_name,
    version="0.2.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob.glob("config/*.yaml")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="CADENet developers",
    maintainer_email="cadenet@example.org",
    description="Live views of the CADENet graph: the track overlay and the Foxglove bridge",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "overlay_node = cadenet_visualization.overlay_node:main",
            "foxglove_bridge = cadenet_visualization.foxglove_node:main",
        ],
    },
)
