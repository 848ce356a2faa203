import glob

from setuptools import find_packages, setup

package_name = "cadenet_bringup"

setup(
    name=package_name,
    version="0.2.0",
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
    description="Running the CADENet graph",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "cadenet_launch = cadenet_bringup.launcher:main",
            "cadenet_demo = cadenet_bringup.demo:main",
            "cadenet_fastdds_profile = cadenet_bringup.fastdds_profile:main",
        ],
    },
)
