"""The shape of a gat_mat network (`NetConfig`), apart from network.py so that what reads a
model's shape without training it (the numpy inference in fast_forward.py, inference model
files) needs no torch."""

from __future__ import annotations

from dataclasses import asdict, dataclass

from patrol_policy.features import FEATURE_SETS


@dataclass
class NetConfig:
    feature_set: str = "paper"
    d_model: int = 32  # d_h
    heads: int = 4  # K
    gat_blocks: int = 1
    d_ff: int = 64
    tanh_clip: float = 10.0  # C
    critic_time: bool = False  # the value head also reads t / T
    global_blocks: int = 0  # self-attention blocks over all nodes after the GAT blocks
    weight_input: bool = False  # one more node column: the H_G reward's λ (features.py)
    exclusive_targets: bool = False  # mask neighbours claimed in the buffer (unclaimed_slots)

    @property
    def in_features(self) -> int:
        return FEATURE_SETS[self.feature_set] + int(self.weight_input)

    def as_dict(self) -> dict:
        return asdict(self)
