import glob

from setuptools import find_packages, setup

package_name = "cadenet_quality"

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
    description=("CADENet quality stream (Thread Q): weather estimation (WEM), patch entropy (PEE), condition-adaptive"
                 " enhancement (CAPE), re-detection and entropy-guided NMS."),
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "quality_node = cadenet_quality.quality_node:main",
        ],
    },
)
