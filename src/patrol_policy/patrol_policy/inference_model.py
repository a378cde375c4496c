"""Inference model files (.npz): a gat_mat model's shape, weights and metadata, read without
torch.

A model file (.pt, checkpoint.py) is what training writes and resumes from; reading it needs
torch, whose import costs a policy process seconds and about 200 MB. Deciding needs only the
numpy mirror of the network (fast_forward.py), so `patrol export` writes the same model as a
numpy archive, read with `allow_pickle=False` (arrays and strings only, never pickled code):

    format: "patrol_policy.gat_mat.inference", version: INFERENCE_VERSION,
    net: NetConfig fields (JSON), meta: the model file's metadata (JSON),
    weights_sha256: digest of the weights, checked on reading,
    weights/<name>: the state dict, float32.

The bundled models ship in both forms, and gat_mat takes the .npz of a bundled one, so a policy
node that runs a bundled model never imports torch. A file that is missing, not such an archive,
of another version, or whose weights do not match their digest (damaged or edited) raises
InferenceModelError with one line naming the file; weights that lack a tensor or hold one of
the wrong shape are found by `NumpyGatMat.probe` where gat_mat reads the file (a bias left out
reads as a layer without one: the digest is what guards against damage). Written to a
temporary file and renamed: complete or not at all.
"""

from __future__ import annotations

import hashlib
import json
import zipfile
from pathlib import Path

import numpy as np

from patrol_sim.cli import first_line
from patrol_sim.files import write_atomically

from patrol_policy.features import FEATURE_SETS
from patrol_policy.net_config import NetConfig

FORMAT = "patrol_policy.gat_mat.inference"
INFERENCE_VERSION = 1
SUFFIX = ".npz"
_WEIGHT = "weights/"


class InferenceModelError(ValueError):
    pass


def weights_digest(weights: dict[str, np.ndarray]) -> str:
    """sha256 over the weights' names, shapes and float32 bytes, in name order."""
    h = hashlib.sha256()
    for name in sorted(weights):
        a = np.ascontiguousarray(weights[name], dtype=np.float32)
        h.update(f"{name}:{a.shape}\n".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def save_inference_model(path, cfg: NetConfig, weights: dict[str, np.ndarray],
                         meta: dict) -> None:
    """Write the model of shape `cfg` with `weights` (its state dict) and `meta` to `path`."""
    path = Path(path)
    if path.suffix != SUFFIX:
        raise InferenceModelError(f"an inference model file ends in {SUFFIX}, got '{path}'")
    arrays = {f"{_WEIGHT}{k}": np.ascontiguousarray(v, dtype=np.float32)
              for k, v in weights.items()}
    arrays.update(format=np.array(FORMAT), version=np.array(INFERENCE_VERSION),
                  net=np.array(json.dumps(cfg.as_dict(), sort_keys=True)),
                  meta=np.array(json.dumps(meta, sort_keys=True)),
                  weights_sha256=np.array(weights_digest(weights)))

    def write(tmp):
        with open(tmp, "wb") as f:  # a file object: savez would add .npz to a name
            np.savez(f, **arrays)

    write_atomically(path, write)


def read_inference_model(path) -> tuple[NetConfig, dict[str, np.ndarray], dict]:
    """(shape, weights, metadata) of an inference model file."""
    path = Path(path)
    if not path.is_file():
        raise InferenceModelError(f"model file '{path}' does not exist")
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        first = first_line(exc)
        raise InferenceModelError(f"model file '{path}' is not a readable inference model "
                                  f"({first})") from None
    if _text(data, "format") != FORMAT:
        raise InferenceModelError(f"model file '{path}' is not a gat_mat inference model")
    version = data["version"].tolist() if "version" in data else None
    if version != INFERENCE_VERSION:
        raise InferenceModelError(f"model file '{path}' has inference version {version!r}, "
                                  f"this code reads version {INFERENCE_VERSION}")
    weights = {k[len(_WEIGHT):]: v for k, v in data.items() if k.startswith(_WEIGHT)}
    if weights_digest(weights) != _text(data, "weights_sha256"):
        raise InferenceModelError(f"model file '{path}': its weights do not match their digest "
                                  f"(a damaged or edited file)")
    bad = [k for k, v in weights.items() if v.dtype.kind == "f" and not np.isfinite(v).all()]
    if bad:
        raise InferenceModelError(f"model file '{path}' has weights that are not finite "
                                  f"({', '.join(sorted(bad)[:3])}{', ...' if len(bad) > 3 else ''})")
    try:
        net = json.loads(_text(data, "net"))
        meta = json.loads(_text(data, "meta"))
        cfg = NetConfig(**net)
        if cfg.feature_set not in FEATURE_SETS:
            raise ValueError(f"unknown feature set '{cfg.feature_set}'")
        if not isinstance(meta, dict):
            raise ValueError("its metadata is not a mapping")
    except (TypeError, ValueError, AttributeError) as exc:
        raise InferenceModelError(f"model file '{path}' does not describe a network: "
                                  f"{str(exc)[:160]}") from None
    return cfg, weights, meta


def _text(data: dict, key: str) -> str | None:
    value = data.get(key)
    return str(value) if value is not None and value.dtype.kind == "U" else None
