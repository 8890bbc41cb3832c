from setuptools import find_packages, setup

package_name = "formation_tools"

setup(
    name=package_name,
    version="0.2.0",
    packages=find_packages(exclude=["test", "test.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="Formation maintainers",
    maintainer_email="formation@example.org",
    description="Command line, launcher, evaluation, figures and rosbag2 tools of the UAV formation.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "probe_node = formation_tools.probe_node:main",
            "bag_recorder = formation_tools.bags.record:record_main",
            "formation_pod = formation_tools.pod:main",
            "foxglove_bridge = formation_tools.foxglove_bridge:main",
        ],
    },
)
