from setuptools import find_packages, setup

package_name = "cadenet_training"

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
    description="Offline training of the experience stream: seed_sed, DAWN embeddings, the classifier's training",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "seed_sed = cadenet_training.seed:main",
        ],
    },
)
