"""patrol_baselines: classic patrol strategies as policy plugins (ament_python)."""

from setuptools import find_packages, setup

package_name = "patrol_baselines"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{package_name}"]),
        (f"share/{package_name}", ["package.xml"]),
    ],
    install_requires=["numpy", "networkx", "patrol_sim"],
    zip_safe=False,
    maintainer="patrol developers",
    maintainer_email="patrol@example.org",
    description="Classic patrol strategies: random, greedy, cbls, cyclic, softmax and patrolling_sim's "
                "cr, hcr, hpcc, msp, gbs, sebs, dtag, plus a uniform Markov walk.",
    license="Apache-2.0",
    entry_points={
        "patrol.policies": [
            "random = patrol_baselines.random_walk:RandomPolicy",
            "greedy = patrol_baselines.greedy:GreedyPolicy",
            "cbls = patrol_baselines.cbls:CBLSPolicy",
            "cyclic = patrol_baselines.cyclic:CyclicPolicy",
            # patrolling_sim's CGG (cyclic algorithm on a TSP tour) is what `cyclic` does
            "cgg = patrol_baselines.cyclic:CyclicPolicy",
            "cr = patrol_baselines.conscientious:ConscientiousReactivePolicy",
            "hcr = patrol_baselines.conscientious:HeuristicConscientiousReactivePolicy",
            "hpcc = patrol_baselines.hpcc:HPCCPolicy",
            "msp = patrol_baselines.msp:MSPPolicy",
            "gbs = patrol_baselines.bayesian:GBSPolicy",
            "sebs = patrol_baselines.bayesian:SEBSPolicy",
            "dtag = patrol_baselines.dtag:DTAGreedyPolicy",
            "markov = patrol_baselines.markov:MarkovPolicy",
            "softmax = patrol_baselines.softmax:SoftmaxPolicy",
        ],
    },
)
