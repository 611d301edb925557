from setuptools import find_packages, setup

package_name = "microflu_common"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml", "LICENSE"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="microflu developers",
    maintainer_email="microflu-dev@example.org",
    description="Shared, rclpy-free microflu code and the one rclpy edge module.",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "param_load = microflu_common.param_load_node:main",
        ],
    },
)
