"""The one test of "an integer" the core applies to counts, steps, seeds and node indices: a
Python or numpy integer, and not a bool (which Python counts as one)."""

from __future__ import annotations

import numpy as np


def is_integer(x) -> bool:
    if type(x) is int:  # the usual case, and cheap: the engine asks it for every decision
        return True
    return isinstance(x, (int, np.integer)) and not isinstance(x, (bool, np.bool_))
