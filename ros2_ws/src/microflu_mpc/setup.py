from glob import glob

from setuptools import find_packages, setup

package_name = "microflu_mpc"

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
    description="Model predictive flow controller (OSQP), PI baseline and setpoint profiles.",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "mpc_node = microflu_mpc.mpc_node:main",
            "pi_node = microflu_mpc.pi_node:main",
            "reference_node = microflu_mpc.reference_node:main",
            "adaptive_node = microflu_mpc.adaptive_node:main",
        ],
    },
)
