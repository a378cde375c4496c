"""Model files: weights + the config and metadata needed to rebuild and trust them.

A checkpoint is a plain dict saved with torch.save and read with `weights_only=True` (only
tensors, numbers, strings, lists and dicts, never pickled code):

    format: "patrol_policy.gat_mat", version: CHECKPOINT_VERSION,
    net: NetConfig fields (feature set, d_h, heads, blocks, ...), weights: state_dict,
    meta: {map, robots, episodes, seed, wall_s, command, ...},
    train: optional trainer state for resuming (optimizer, target critic, rng states, config).

Anything wrong (missing, unreadable, not a checkpoint, other version, weights that do not fit
the config or are not finite) raises CheckpointError with one line naming the file.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import torch

from patrol_sim.cli import first_line
from patrol_sim.files import write_atomically

from patrol_policy.features import FEATURE_SETS
from patrol_policy.network import GatMatNet, NetConfig

FORMAT = "patrol_policy.gat_mat"
CHECKPOINT_VERSION = 1


class CheckpointError(ValueError):
    pass


def save_checkpoint(path, net: GatMatNet, meta: dict, train_state: dict | None = None) -> None:
    """Written to a temporary file in the same folder and renamed: complete or not at all."""
    path = Path(path)
    data = {"format": FORMAT, "version": CHECKPOINT_VERSION, "net": net.cfg.as_dict(),
            "weights": {k: v.detach().clone() for k, v in net.state_dict().items()},
            "meta": dict(meta)}
    if train_state is not None:
        data["train"] = train_state
    write_atomically(path, lambda tmp: torch.save(data, tmp))


def read_checkpoint(path) -> dict:
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"model file '{path}' does not exist")
    if path.suffix == ".npz":  # inference_model.py: weights and metadata only
        raise CheckpointError(f"model file '{path}' is an inference file, which only gat_mat "
                              f"reads; give the model file (.pt) it was exported from")
    if not zipfile.is_zipfile(path):  # torch.save writes a zip archive
        raise CheckpointError(f"model file '{path}' is not a readable checkpoint (not a file "
                              f"that torch.save wrote)")
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:
        first = first_line(exc)
        raise CheckpointError(f"model file '{path}' is not a readable checkpoint ({first})") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise CheckpointError(f"model file '{path}' is not a gat_mat checkpoint")
    if data.get("version") != CHECKPOINT_VERSION:
        raise CheckpointError(f"model file '{path}' has checkpoint version {data.get('version')!r}, "
                              f"this code reads version {CHECKPOINT_VERSION}")
    for key in ("net", "weights", "meta"):
        if not isinstance(data.get(key), dict):
            raise CheckpointError(f"model file '{path}' lacks '{key}'")
    bad = non_finite_weights(data["weights"])
    if bad:  # a diverged training's weights: a policy would act on NaN logits
        raise CheckpointError(f"model file '{path}' has weights that are not finite "
                              f"({', '.join(bad[:3])}{', ...' if len(bad) > 3 else ''})")
    return data


def net_from_checkpoint(data: dict, path="<checkpoint>") -> GatMatNet:
    try:
        cfg = NetConfig(**data["net"])
        if cfg.feature_set not in FEATURE_SETS:
            raise ValueError(f"unknown feature set '{cfg.feature_set}'")
        net = GatMatNet(cfg)
        net.load_state_dict(data["weights"])
    except (TypeError, ValueError, RuntimeError, KeyError) as exc:
        first = first_line(exc, 160)
        raise CheckpointError(f"model file '{path}' does not fit the network: {first}") from None
    net.eval()
    return net


def non_finite_weights(weights: dict) -> list[str]:
    """The names of the floating-point tensors of a state dict holding a NaN or an infinity."""
    return [k for k, v in weights.items() if isinstance(v, torch.Tensor) and v.is_floating_point()
            and not bool(torch.isfinite(v).all())]


def load_model(path) -> tuple[GatMatNet, dict]:
    """(network in eval mode, metadata) from a model file."""
    data = read_checkpoint(path)
    return net_from_checkpoint(data, path), data["meta"]
