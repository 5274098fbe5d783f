"""ament_python package cell_injection (also installable with plain pip)."""

from pathlib import Path

from setuptools import find_packages, setup

package_name = "cell_injection"
_here = Path(__file__).resolve().parent


def _files(pattern):
    # data_files paths must be relative to setup.py; sorted for reproducible installs
    return sorted(str(p.relative_to(_here)) for p in _here.glob(pattern))


setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(include=[package_name, package_name + ".*"]),
    # stored tension-field states (the collocation solver's cold start)
    package_data={package_name + ".mechanics": ["data/*.npz"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", _files("config/*.yaml")),
        ("share/" + package_name + "/launch", _files("launch/*.py")),
    ],
    install_requires=["setuptools"],
    extras_require={"test": ["pytest"]},
    python_requires=">=3.10",
    zip_safe=True,
    maintainer="cell_injection maintainers",
    maintainer_email="maintainers@cell-injection.org",
    description="Membrane-theory model of robotic cell microinjection, and its ROS 2 nodes.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "cell-injection = cell_injection.cli:main",
            "model_node = cell_injection.nodes.model_node:main",
            "stage_node = cell_injection.nodes.stage_node:main",
            "sensor_node = cell_injection.nodes.sensor_node:main",
            "supervisor_node = cell_injection.nodes.supervisor_node:main",
        ],
    },
)
