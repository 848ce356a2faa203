import glob

from setuptools import find_packages, setup

package_name = "cadenet_experience"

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
    description=("CADENet experience stream (Thread E): zero-shot CLIP weather, scene embeddings, a persistent scene "
                 "embedding database (SQLite) and k-NN filter recommendations."),
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "experience_node = cadenet_experience.experience_node:main",
        ],
    },
)
