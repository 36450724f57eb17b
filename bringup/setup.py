import glob

from setuptools import find_packages, setup

package_name = "heli_bringup"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/scenarios", glob.glob("scenarios/*.yaml")),
        ("share/" + package_name + "/config", glob.glob("config/*.xml")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="heli-sil developers",
    maintainer_email="maintainers@heli-sil.org",
    description="heli-sil bringup: scenario files, process supervisor, MCAP recorder, in-process reference loop.",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "recorder = heli_bringup.recorder:main",
            "run_scenario = heli_bringup.run:main",
            "player = heli_bringup.player:main",
            "replay = heli_bringup.replay:main",
            "plant_monitor = heli_bringup.plant_monitor:main",
            "estop = heli_bringup.estop:main",
        ],
        # the sweeps' graph backend (heli_sweep.graph_tasks finds it here; the sweep does not import the bringup)
        "heli_sil.sweep_backends": [
            "graph = heli_bringup.sweep_backend:GRAPH",
        ],
        "heli_sil.scenarios": [
            "heli_bringup = heli_bringup.shipped:shipped_dir",
        ],
    },
)
