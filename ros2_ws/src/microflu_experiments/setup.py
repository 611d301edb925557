import os

from setuptools import find_packages, setup

package_name = "microflu_experiments"
# The parameter files live once, in the repository's config/ folder.
config_dir = os.path.join("..", "..", "..", "config")  # relative: setuptools wants that

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config",
         [os.path.join(config_dir, f)
          for f in ("recorder.yaml", "replay.yaml", "excitation.yaml", "live.yaml")]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="microflu developers",
    maintainer_email="microflu-dev@example.org",
    description="MCAP recording, bag replay, offline analysis and the paper's experiments.",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "recorder = microflu_experiments.recorder_node:main",
            "replay = microflu_experiments.replay:main",
            "analyze = microflu_experiments.analyze:main",
            "bag2csv = microflu_experiments.bag2csv:main",
            "live = microflu_experiments.live_node:main",
            "run_experiments = microflu_experiments.run_experiments:main",
            "identify_fit = microflu_experiments.identification.cli:main",
            "excitation = microflu_experiments.excitation_node:main",
            "identify = microflu_experiments.identify:main",
        ],
    },
)
