"""The ROS domains of the benchmarks that run `patrol launch`."""

from __future__ import annotations

import os

from patrol_msgs_py.protocol import decimal_int

from patrol_sim.cli import CLIError


def launch_domains(count: int) -> list[int]:
    """A ROS domain for each of `count` launches run one after another: the caller's
    ROS_DOMAIN_ID and the ones after it when it is set (on a shared machine each user keeps to
    their own), else a first one drawn from this process's id, as `./dev` draws one. Each launch
    gets a domain of its own, so that it cannot hear nodes of the one before that are still
    going away. Domains the nodes would refuse (over 232, where Fast DDS's ports run out) are
    refused here, before any launch."""
    from patrol_msgs_py.ros.runtime import MAX_DOMAIN_ID, domain_id_problem

    problem = domain_id_problem()
    if problem is not None:
        raise CLIError(problem)
    given = os.environ.get("ROS_DOMAIN_ID", "").strip()
    if given:
        first = decimal_int(given)
    else:  # 1 and up: 0 is every unconfigured ROS 2 machine's default
        first = 1 + os.getpid() % max(MAX_DOMAIN_ID - count + 1, 1)
    last = first + count - 1
    if last > MAX_DOMAIN_ID:
        source = f"ROS_DOMAIN_ID={given}: " if given else ""
        raise CLIError(f"{source}{count} launches need the domains {first}-{last}, and above "
                       f"{MAX_DOMAIN_ID} the DDS ports run out")
    return list(range(first, last + 1))
