"""DPVO checkpoints for the tests: state dicts with the key names and shapes of DPVO's
``VONet`` (princeton-vl/DPVO, dpvo/net.py at 859bbbf), random values, saved as DPVO saves
them (``torch.save`` of the state dict). The table is written here from DPVO's layer
definitions, independently of the converter's own table."""

from __future__ import annotations

from pathlib import Path

import torch

#: BasicEncoder4 (width 32): (layer, weight shape), each with a bias of shape[:1]
_ENCODER_LAYERS = (
    ("conv1", (32, 3, 7, 7)),
    ("layer1.0.conv1", (32, 32, 3, 3)),
    ("layer1.0.conv2", (32, 32, 3, 3)),
    ("layer1.1.conv1", (32, 32, 3, 3)),
    ("layer1.1.conv2", (32, 32, 3, 3)),
    ("layer2.0.conv1", (64, 32, 3, 3)),
    ("layer2.0.conv2", (64, 64, 3, 3)),
    ("layer2.0.downsample.0", (64, 32, 1, 1)),
    ("layer2.1.conv1", (64, 64, 3, 3)),
    ("layer2.1.conv2", (64, 64, 3, 3)),
)
D = 384
#: Update (DIM 384, patch size 3): (layer, weight shape), each with a bias of shape[:1];
#: in registration order (c1, c2, norm, agg_kk, agg_ij, gru, corr, d, w)
_UPDATE_LAYERS = (
    ("c1.0", (D, D)),
    ("c1.2", (D, D)),
    ("c2.0", (D, D)),
    ("c2.2", (D, D)),
    ("norm", (D,)),
    *((f"agg_{g}.{f}", (D, D)) for g in ("kk", "ij") for f in "fgh"),
    ("gru.0", (D,)),
    ("gru.1.gate.0", (D, D)),
    ("gru.1.res.0", (D, D)),
    ("gru.1.res.2", (D, D)),
    ("gru.2", (D,)),
    ("gru.3.gate.0", (D, D)),
    ("gru.3.res.0", (D, D)),
    ("gru.3.res.2", (D, D)),
    ("corr.0", (D, 2 * 49 * 3 * 3)),
    ("corr.2", (D, D)),
    ("corr.3", (D,)),
    ("corr.5", (D, D)),
    ("d.1", (2, D)),
    ("w.1", (2, D)),
)
_LAYER_NORM_WEIGHTS = {f"update.{name}.weight" for name in ("norm", "gru.0", "gru.2", "corr.3")}
#: the released file's unused head (dropped by DPVO's loader and by the converter)
LEGACY_SHAPES = {
    "update.lmbda.0.weight": (D, D),
    "update.lmbda.0.bias": (D,),
    "update.lmbda.2.weight": (1, D),
    "update.lmbda.2.bias": (1,),
}


def _with_biases(prefix: str, layers) -> dict[str, tuple[int, ...]]:
    shapes: dict[str, tuple[int, ...]] = {}
    for name, shape in layers:
        shapes[f"{prefix}.{name}.weight"] = shape
        shapes[f"{prefix}.{name}.bias"] = shape[:1]
    return shapes


def dpvo_shapes() -> dict[str, tuple[int, ...]]:
    """DPVO's network tensors in its state dict's order: key → shape."""
    fnet = _with_biases("patchify.fnet", [*_ENCODER_LAYERS, ("conv2", (128, 64, 1, 1))])
    inet = _with_biases("patchify.inet", [*_ENCODER_LAYERS, ("conv2", (D, 64, 1, 1))])
    return {**fnet, **inet, **_with_biases("update", _UPDATE_LAYERS)}


def dpvo_state_dict(
    seed: int = 0, prefix: str = "", legacy: bool = True, dtype: torch.dtype = torch.float32
) -> dict[str, torch.Tensor]:
    """Random tensors under DPVO's keys (with ``prefix``, e.g. ``module.``), the 4 legacy
    tensors included where ``legacy``. Values are scaled to keep a random network's
    activations moderate."""
    g = torch.Generator().manual_seed(seed)
    shapes = dict(dpvo_shapes())
    if legacy:
        shapes.update(LEGACY_SHAPES)
    state = {}
    for key, shape in shapes.items():
        fan_in = max(1, int(torch.tensor(shape[1:]).prod()) if len(shape) > 1 else 1)
        scale = 1.0 / fan_in**0.5 if len(shape) > 1 else 0.1
        value = torch.randn(shape, generator=g, dtype=torch.float64) * scale
        if key in _LAYER_NORM_WEIGHTS:
            value = 1.0 + value
        state[prefix + key] = value.to(dtype)
    return state


def save_dpvo_checkpoint(path: Path, state: dict[str, torch.Tensor]) -> Path:
    """Save as DPVO's training script does (``torch.save`` of the state dict)."""
    torch.save(state, path)
    return path
