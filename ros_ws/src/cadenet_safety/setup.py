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
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="CADENet developers",
    maintainer_email="cadenet@example.org",
    description=("CADENet safety stream (Thread S): YOLO11n on the newest camera frame, never waiting for anything "
                 "else."),
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "safety_node = cadenet_safety.safety_node:main",
        ],
    },
)
