from glob import glob

from setuptools import find_packages, setup

package_name = "microflu_fluigent_driver"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml", "LICENSE"]),
        ("share/" + package_name + "/config", sorted(glob("config/*.yaml"))),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="microflu developers",
    maintainer_email="microflu-dev@example.org",
    description="Fluigent pressure controller and flow unit driver with a safety envelope.",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "fluigent_node = microflu_fluigent_driver.fluigent_node:main",
        ],
    },
)
