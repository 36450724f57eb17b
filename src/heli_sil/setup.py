from setuptools import find_packages, setup

package_name = "heli_sil"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="heli-sil developers",
    maintainer_email="maintainers@heli-sil.org",
    description="heli-sil: the heli-sil command (verbs of every package) and the public Python API, above every layer.",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "heli-sil = heli_sil.cli:main",
        ],
    },
)
