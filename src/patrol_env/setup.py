"""patrol_env: the patrol simulator as a PettingZoo environment (ament_python; no torch, no ROS)."""

from setuptools import find_packages, setup

package_name = "patrol_env"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{package_name}"]),
        (f"share/{package_name}", ["package.xml"]),
    ],
    # pettingzoo and gymnasium are this package's own: the rest of the stack never needs them
    install_requires=["numpy", "patrol_sim", "pettingzoo>=1.24", "gymnasium>=1.0"],
    zip_safe=False,
    maintainer="patrol developers",
    maintainer_email="patrol@example.org",
    description="The patrol simulator as a PettingZoo environment (AEC and parallel).",
    license="Apache-2.0",
)
