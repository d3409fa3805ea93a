"""The network (encoders and update operator) and its weights files.

Weights are safetensors files (no pickle: loading a file cannot run code) whose metadata
holds the architecture (``salientvo.network``: the :class:`NetworkConfig` as JSON), so a
weights file alone rebuilds its network, and the frame size it was trained at
(``salientvo.training_size``, ``WIDTHxHEIGHT``; absent in files of other origins), from
which the odometry's working size follows (salientvo.data.transform.working_size).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import torch
from torch import nn

from salientvo.nn.config import NetworkConfig
from salientvo.nn.encoder import context_encoder, matching_encoder, normalise_images
from salientvo.nn.grid import FEATURE_STRIDE, check_image_size
from salientvo.nn.structure import patch_axes
from salientvo.nn.update import UpdateOperator

METADATA_KEY = "salientvo.network"
FORMAT_KEY = "salientvo.format"
FORMAT_VERSION = "1"
TRAINING_SIZE_KEY = "salientvo.training_size"


class WeightsError(ValueError):
    """A weights file is missing, corrupt, or does not fit the network it describes."""


@dataclass(frozen=True)
class EncodedFrames:
    matching: torch.Tensor  # (N, feature_dim, H/4, W/4)
    context: torch.Tensor  # (N, context_dim, H/4, W/4)


class SalientVONet(nn.Module):
    def __init__(self, config: NetworkConfig) -> None:
        super().__init__()
        self.config = config
        #: (width, height) of the frames the weights were trained on, where known
        self.training_size: tuple[int, int] | None = None
        self.fnet = matching_encoder(config)
        self.inet = context_encoder(config)
        self.update = UpdateOperator(config)

    def encode(
        self, images: torch.Tensor, matching_grad: bool = True, context_grad: bool = True
    ) -> EncodedFrames:
        """Images (N, 3, H, W), RGB, uint8 or float in [0, 255], H and W multiples of the
        stride (normalised to the architecture's ``input_range``); an encoder whose
        ``*_grad`` is False runs without gradient (a frozen encoder)."""
        if images.ndim != 4 or images.shape[1] != 3:
            raise ValueError(f"images must have shape (N, 3, H, W), got {tuple(images.shape)}")
        check_image_size(images.shape[2], images.shape[3])
        x = normalise_images(images, self.config.input_range)
        with torch.set_grad_enabled(matching_grad and torch.is_grad_enabled()):
            matching = self.fnet(x)
        with torch.set_grad_enabled(context_grad and torch.is_grad_enabled()):
            context = self.inet(x)
        return EncodedFrames(matching=matching, context=context)

    def patch_axes(self, images: torch.Tensor, centres: torch.Tensor) -> torch.Tensor | None:
        """(N, M, 2, 2) the axes each patch's confidence applies along, from the images
        (N, 3, H, W) and the patch centres (N, M, 2) (feature pixels); None for a network
        whose confidence is on the image's x and y (``NetworkConfig.orientation_footprint``)."""
        if not self.config.oriented:
            return None
        return patch_axes(images, centres, FEATURE_STRIDE, self.config.orientation_footprint)


def random_network(config: NetworkConfig, seed: int = 0) -> SalientVONet:
    """A network with a seeded random initialisation (the same weights for the same seed)."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return SalientVONet(config)


def save_weights(
    model: SalientVONet, path: str | os.PathLike[str], metadata: dict[str, str] | None = None
) -> None:
    from safetensors.torch import save_file

    meta = {METADATA_KEY: model.config.to_json(), FORMAT_KEY: FORMAT_VERSION}
    if model.training_size is not None:
        meta[TRAINING_SIZE_KEY] = "{}x{}".format(*model.training_size)
    meta.update(metadata or {})
    state = {k: v.detach().contiguous().cpu() for k, v in model.state_dict().items()}
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    save_file(state, str(tmp), metadata=meta)
    os.replace(tmp, path)


def load_weights(path: str | os.PathLike[str], device: torch.device | str = "cpu") -> SalientVONet:
    """Rebuild the network a weights file describes; clear errors for files that do not fit."""
    from safetensors import SafetensorError, safe_open

    path = Path(path)
    if not path.is_file():
        raise WeightsError(f"{path}: weights file not found")
    try:
        with safe_open(str(path), framework="pt", device="cpu") as handle:
            metadata = handle.metadata() or {}
            state = {key: handle.get_tensor(key) for key in handle.keys()}  # noqa: SIM118
    except (SafetensorError, OSError, ValueError) as exc:
        raise WeightsError(f"{path}: not a readable safetensors weights file ({exc})") from None
    if METADATA_KEY not in metadata:
        raise WeightsError(f"{path}: no '{METADATA_KEY}' architecture in the file's metadata")
    try:
        config = NetworkConfig.from_json(metadata[METADATA_KEY])
    except (json.JSONDecodeError, TypeError, ValueError) as exc:
        raise WeightsError(f"{path}: invalid architecture metadata ({exc})") from None
    model = SalientVONet(config)
    expected = model.state_dict()
    missing = sorted(set(expected) - set(state))
    unexpected = sorted(set(state) - set(expected))
    wrong = sorted(k for k in set(expected) & set(state) if expected[k].shape != state[k].shape)
    if missing or unexpected or wrong:
        details = []
        if missing:
            details.append(f"{len(missing)} missing (e.g. {missing[0]})")
        if unexpected:
            details.append(f"{len(unexpected)} unexpected (e.g. {unexpected[0]})")
        if wrong:
            k = wrong[0]
            details.append(
                f"{len(wrong)} of the wrong shape (e.g. {k}: {tuple(state[k].shape)} in the file, "
                f"{tuple(expected[k].shape)} for its architecture)"
            )
        raise WeightsError(
            f"{path}: tensors do not fit the architecture in its metadata: " + "; ".join(details)
        )
    model.load_state_dict(state)
    model.training_size = _training_size(path, metadata.get(TRAINING_SIZE_KEY))
    return model.to(device)


def _training_size(path: Path, text: str | None) -> tuple[int, int] | None:
    if text is None:
        return None
    try:
        width, height = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise WeightsError(f"{path}: invalid {TRAINING_SIZE_KEY} {text!r} (WIDTHxHEIGHT)") from None
    if min(width, height) <= 0:
        raise WeightsError(f"{path}: invalid {TRAINING_SIZE_KEY} {text!r} (WIDTHxHEIGHT)")
    return (width, height)
