"""Weights converted from DPVO (princeton-vl/DPVO): its checkpoint → a salientvo weights file.

DPVO's checkpoint (``dpvo.pth``) is a pickled state dict of its ``VONet``, keys perhaps
prefixed ``module.`` (saved from a data-parallel wrapper). It is read with
``torch.load(weights_only=True)`` only, which unpickles tensors and plain containers and
refuses anything else (a pickle can run code), and only here: the odometry reads
safetensors files alone. Its 94 network tensors map one to one onto the ``paper``
network's, shapes equal (:data:`DPVO_KEY_MAP`; docs/dpvo.md); the released file also holds
4 tensors of an unused head (``update.lmbda.*``), which DPVO's own loader drops, as does
this one. Three weight transforms make DPVO's computation ours, exactly:

* the stems' input channels are reversed: DPVO's network reads BGR images, ours RGB;
* the encoders' 1×1 heads are divided by 4: DPVO divides both encoders' outputs by 4;
* the columns of ``update.corr.0.weight`` are permuted: DPVO orders an edge's 882
  correlation features (x offset, y offset, patch row, patch column, level), the level
  fastest; ours (level, patch row, patch column, y offset, x offset), the x offset fastest.

What the weights cannot hold, the converted file's architecture does (``DPVO_NETWORK``:
DPVO's input range, feature grid and pooled-level lookup); the file also records the
frame size DPVO was trained at (640×480) and the checkpoint's SHA-256.
"""

from __future__ import annotations

import hashlib
import io
import math
import os
import pickle
import re
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path

import torch

from salientvo.nn.config import DPVO_NETWORK
from salientvo.nn.network import SalientVONet, WeightsError, save_weights

#: the prefix a data-parallel wrapper gives every key (removed)
PARALLEL_PREFIX = "module."
#: keys containing this are the released file's unused head, dropped (as DPVO's loader does)
LEGACY_KEY_MARK = "update.lmbda"
#: the frame size DPVO was trained at (its 640×480 TartanAir crops)
DPVO_TRAINING_SIZE = (640, 480)
#: metadata of a converted file (besides the architecture, format and training size)
CONVERTED_FROM_KEY = "salientvo.converted_from"
SOURCE_FILE_KEY = "salientvo.source_file"
SOURCE_SHA256_KEY = "salientvo.source_sha256"


class CheckpointError(WeightsError):
    """A DPVO checkpoint that cannot be read or does not hold DPVO's network."""


class Transform(StrEnum):
    """What a DPVO tensor undergoes on its way to salientvo's."""

    COPY = "copy"
    #: reverse the input-channel axis (dim 1) of a stem convolution: BGR → RGB
    BGR_TO_RGB = "bgr-to-rgb"
    #: divide by 4 (an encoder head: DPVO divides the encoder's output by 4)
    QUARTER = "quarter"
    #: permute the 882 input columns of the correlation MLP's first layer
    CORR_COLUMNS = "corr-columns"


COPY, BGR_TO_RGB, QUARTER, CORR_COLUMNS = (
    Transform.COPY,
    Transform.BGR_TO_RGB,
    Transform.QUARTER,
    Transform.CORR_COLUMNS,
)


@dataclass(frozen=True)
class KeyMapping:
    #: the key in DPVO's state dict (after the ``module.`` prefix is removed)
    dpvo: str
    #: the key in salientvo's
    salientvo: str
    #: the shape, the same on both sides
    shape: tuple[int, ...]
    transform: Transform


#: (DPVO key, salientvo key, shape, transform) for every tensor of DPVO's VONet, in the
#: order of DPVO's state dict (docs/dpvo.md holds the same table)
_KEY_TABLE: tuple[tuple[str, str, tuple[int, ...], Transform], ...] = (
    ("patchify.fnet.conv1.weight", "fnet.stem.0.weight", (32, 3, 7, 7), BGR_TO_RGB),
    ("patchify.fnet.conv1.bias", "fnet.stem.0.bias", (32,), COPY),
    ("patchify.fnet.layer1.0.conv1.weight", "fnet.stage1.0.conv1.weight", (32, 32, 3, 3), COPY),
    ("patchify.fnet.layer1.0.conv1.bias", "fnet.stage1.0.conv1.bias", (32,), COPY),
    ("patchify.fnet.layer1.0.conv2.weight", "fnet.stage1.0.conv2.weight", (32, 32, 3, 3), COPY),
    ("patchify.fnet.layer1.0.conv2.bias", "fnet.stage1.0.conv2.bias", (32,), COPY),
    ("patchify.fnet.layer1.1.conv1.weight", "fnet.stage1.1.conv1.weight", (32, 32, 3, 3), COPY),
    ("patchify.fnet.layer1.1.conv1.bias", "fnet.stage1.1.conv1.bias", (32,), COPY),
    ("patchify.fnet.layer1.1.conv2.weight", "fnet.stage1.1.conv2.weight", (32, 32, 3, 3), COPY),
    ("patchify.fnet.layer1.1.conv2.bias", "fnet.stage1.1.conv2.bias", (32,), COPY),
    ("patchify.fnet.layer2.0.conv1.weight", "fnet.stage2.0.conv1.weight", (64, 32, 3, 3), COPY),
    ("patchify.fnet.layer2.0.conv1.bias", "fnet.stage2.0.conv1.bias", (64,), COPY),
    ("patchify.fnet.layer2.0.conv2.weight", "fnet.stage2.0.conv2.weight", (64, 64, 3, 3), COPY),
    ("patchify.fnet.layer2.0.conv2.bias", "fnet.stage2.0.conv2.bias", (64,), COPY),
    (
        "patchify.fnet.layer2.0.downsample.0.weight",
        "fnet.stage2.0.skip.0.weight",
        (64, 32, 1, 1),
        COPY,
    ),
    ("patchify.fnet.layer2.0.downsample.0.bias", "fnet.stage2.0.skip.0.bias", (64,), COPY),
    ("patchify.fnet.layer2.1.conv1.weight", "fnet.stage2.1.conv1.weight", (64, 64, 3, 3), COPY),
    ("patchify.fnet.layer2.1.conv1.bias", "fnet.stage2.1.conv1.bias", (64,), COPY),
    ("patchify.fnet.layer2.1.conv2.weight", "fnet.stage2.1.conv2.weight", (64, 64, 3, 3), COPY),
    ("patchify.fnet.layer2.1.conv2.bias", "fnet.stage2.1.conv2.bias", (64,), COPY),
    ("patchify.fnet.conv2.weight", "fnet.head.weight", (128, 64, 1, 1), QUARTER),
    ("patchify.fnet.conv2.bias", "fnet.head.bias", (128,), QUARTER),
    ("patchify.inet.conv1.weight", "inet.stem.0.weight", (32, 3, 7, 7), BGR_TO_RGB),
    ("patchify.inet.conv1.bias", "inet.stem.0.bias", (32,), COPY),
    ("patchify.inet.layer1.0.conv1.weight", "inet.stage1.0.conv1.weight", (32, 32, 3, 3), COPY),
    ("patchify.inet.layer1.0.conv1.bias", "inet.stage1.0.conv1.bias", (32,), COPY),
    ("patchify.inet.layer1.0.conv2.weight", "inet.stage1.0.conv2.weight", (32, 32, 3, 3), COPY),
    ("patchify.inet.layer1.0.conv2.bias", "inet.stage1.0.conv2.bias", (32,), COPY),
    ("patchify.inet.layer1.1.conv1.weight", "inet.stage1.1.conv1.weight", (32, 32, 3, 3), COPY),
    ("patchify.inet.layer1.1.conv1.bias", "inet.stage1.1.conv1.bias", (32,), COPY),
    ("patchify.inet.layer1.1.conv2.weight", "inet.stage1.1.conv2.weight", (32, 32, 3, 3), COPY),
    ("patchify.inet.layer1.1.conv2.bias", "inet.stage1.1.conv2.bias", (32,), COPY),
    ("patchify.inet.layer2.0.conv1.weight", "inet.stage2.0.conv1.weight", (64, 32, 3, 3), COPY),
    ("patchify.inet.layer2.0.conv1.bias", "inet.stage2.0.conv1.bias", (64,), COPY),
    ("patchify.inet.layer2.0.conv2.weight", "inet.stage2.0.conv2.weight", (64, 64, 3, 3), COPY),
    ("patchify.inet.layer2.0.conv2.bias", "inet.stage2.0.conv2.bias", (64,), COPY),
    (
        "patchify.inet.layer2.0.downsample.0.weight",
        "inet.stage2.0.skip.0.weight",
        (64, 32, 1, 1),
        COPY,
    ),
    ("patchify.inet.layer2.0.downsample.0.bias", "inet.stage2.0.skip.0.bias", (64,), COPY),
    ("patchify.inet.layer2.1.conv1.weight", "inet.stage2.1.conv1.weight", (64, 64, 3, 3), COPY),
    ("patchify.inet.layer2.1.conv1.bias", "inet.stage2.1.conv1.bias", (64,), COPY),
    ("patchify.inet.layer2.1.conv2.weight", "inet.stage2.1.conv2.weight", (64, 64, 3, 3), COPY),
    ("patchify.inet.layer2.1.conv2.bias", "inet.stage2.1.conv2.bias", (64,), COPY),
    ("patchify.inet.conv2.weight", "inet.head.weight", (384, 64, 1, 1), QUARTER),
    ("patchify.inet.conv2.bias", "inet.head.bias", (384,), QUARTER),
    ("update.c1.0.weight", "update.prev.0.weight", (384, 384), COPY),
    ("update.c1.0.bias", "update.prev.0.bias", (384,), COPY),
    ("update.c1.2.weight", "update.prev.2.weight", (384, 384), COPY),
    ("update.c1.2.bias", "update.prev.2.bias", (384,), COPY),
    ("update.c2.0.weight", "update.next.0.weight", (384, 384), COPY),
    ("update.c2.0.bias", "update.next.0.bias", (384,), COPY),
    ("update.c2.2.weight", "update.next.2.weight", (384, 384), COPY),
    ("update.c2.2.bias", "update.next.2.bias", (384,), COPY),
    ("update.norm.weight", "update.norm.weight", (384,), COPY),
    ("update.norm.bias", "update.norm.bias", (384,), COPY),
    ("update.agg_kk.f.weight", "update.agg_patch.f.weight", (384, 384), COPY),
    ("update.agg_kk.f.bias", "update.agg_patch.f.bias", (384,), COPY),
    ("update.agg_kk.g.weight", "update.agg_patch.g.weight", (384, 384), COPY),
    ("update.agg_kk.g.bias", "update.agg_patch.g.bias", (384,), COPY),
    ("update.agg_kk.h.weight", "update.agg_patch.h.weight", (384, 384), COPY),
    ("update.agg_kk.h.bias", "update.agg_patch.h.bias", (384,), COPY),
    ("update.agg_ij.f.weight", "update.agg_pair.f.weight", (384, 384), COPY),
    ("update.agg_ij.f.bias", "update.agg_pair.f.bias", (384,), COPY),
    ("update.agg_ij.g.weight", "update.agg_pair.g.weight", (384, 384), COPY),
    ("update.agg_ij.g.bias", "update.agg_pair.g.bias", (384,), COPY),
    ("update.agg_ij.h.weight", "update.agg_pair.h.weight", (384, 384), COPY),
    ("update.agg_ij.h.bias", "update.agg_pair.h.bias", (384,), COPY),
    ("update.gru.0.weight", "update.gru.0.weight", (384,), COPY),
    ("update.gru.0.bias", "update.gru.0.bias", (384,), COPY),
    ("update.gru.1.gate.0.weight", "update.gru.1.gate.0.weight", (384, 384), COPY),
    ("update.gru.1.gate.0.bias", "update.gru.1.gate.0.bias", (384,), COPY),
    ("update.gru.1.res.0.weight", "update.gru.1.res.0.weight", (384, 384), COPY),
    ("update.gru.1.res.0.bias", "update.gru.1.res.0.bias", (384,), COPY),
    ("update.gru.1.res.2.weight", "update.gru.1.res.2.weight", (384, 384), COPY),
    ("update.gru.1.res.2.bias", "update.gru.1.res.2.bias", (384,), COPY),
    ("update.gru.2.weight", "update.gru.2.weight", (384,), COPY),
    ("update.gru.2.bias", "update.gru.2.bias", (384,), COPY),
    ("update.gru.3.gate.0.weight", "update.gru.3.gate.0.weight", (384, 384), COPY),
    ("update.gru.3.gate.0.bias", "update.gru.3.gate.0.bias", (384,), COPY),
    ("update.gru.3.res.0.weight", "update.gru.3.res.0.weight", (384, 384), COPY),
    ("update.gru.3.res.0.bias", "update.gru.3.res.0.bias", (384,), COPY),
    ("update.gru.3.res.2.weight", "update.gru.3.res.2.weight", (384, 384), COPY),
    ("update.gru.3.res.2.bias", "update.gru.3.res.2.bias", (384,), COPY),
    ("update.corr.0.weight", "update.corr.0.weight", (384, 882), CORR_COLUMNS),
    ("update.corr.0.bias", "update.corr.0.bias", (384,), COPY),
    ("update.corr.2.weight", "update.corr.2.weight", (384, 384), COPY),
    ("update.corr.2.bias", "update.corr.2.bias", (384,), COPY),
    ("update.corr.3.weight", "update.corr.3.weight", (384,), COPY),
    ("update.corr.3.bias", "update.corr.3.bias", (384,), COPY),
    ("update.corr.5.weight", "update.corr.5.weight", (384, 384), COPY),
    ("update.corr.5.bias", "update.corr.5.bias", (384,), COPY),
    ("update.d.1.weight", "update.delta.1.weight", (2, 384), COPY),
    ("update.d.1.bias", "update.delta.1.bias", (2,), COPY),
    ("update.w.1.weight", "update.weight.1.weight", (2, 384), COPY),
    ("update.w.1.bias", "update.weight.1.bias", (2,), COPY),
)
DPVO_KEY_MAP: tuple[KeyMapping, ...] = tuple(KeyMapping(*row) for row in _KEY_TABLE)
#: the tensors of DPVO's network and the values they hold (the legacy head excluded)
DPVO_TENSORS = len(DPVO_KEY_MAP)
DPVO_VALUES = sum(math.prod(m.shape) for m in DPVO_KEY_MAP)


@dataclass(frozen=True)
class DPVOCheckpoint:
    """A DPVO checkpoint's network tensors as read, before conversion."""

    #: the network's tensors under DPVO's keys (prefix removed), float32
    state: dict[str, torch.Tensor]
    #: tensors and values in the file (the legacy head included)
    tensors_in_file: int
    values_in_file: int
    #: the keys dropped as the unused legacy head, as spelled in the file
    dropped_keys: tuple[str, ...]
    #: whether the keys carried the data-parallel ``module.`` prefix
    parallel_prefix: bool
    #: SHA-256 (hex) of the file's bytes
    sha256: str


@dataclass(frozen=True)
class ConversionReport:
    checkpoint_path: Path
    checkpoint: DPVOCheckpoint
    output: Path
    tensors_written: int
    values_written: int


def read_dpvo_checkpoint(path: str | os.PathLike[str]) -> DPVOCheckpoint:
    """Read and check a DPVO checkpoint (``torch.load(weights_only=True)`` only); a
    :class:`CheckpointError` with one line naming the problem otherwise."""
    path = Path(path)
    data = _read_bytes(path)
    raw = _load_tensors_only(path, data)
    network = _network_tensors(path, raw)
    return DPVOCheckpoint(
        state=network.state,
        tensors_in_file=len(raw),
        values_in_file=sum(t.numel() for t in raw.values()),
        dropped_keys=network.dropped_keys,
        parallel_prefix=network.parallel_prefix,
        sha256=hashlib.sha256(data).hexdigest(),
    )


def convert_dpvo_state(state: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """DPVO's network tensors (its keys, checked: :func:`read_dpvo_checkpoint`) →
    salientvo's state dict for ``DPVO_NETWORK``, every transform of :data:`DPVO_KEY_MAP`
    applied."""
    return {m.salientvo: _transformed(state[m.dpvo], m.transform) for m in DPVO_KEY_MAP}


def dpvo_network(checkpoint: DPVOCheckpoint) -> SalientVONet:
    """The salientvo network computing what the checkpoint's DPVO network computes."""
    with torch.random.fork_rng(devices=[]):  # the initialisation is overwritten
        model = SalientVONet(DPVO_NETWORK)
    model.load_state_dict(convert_dpvo_state(checkpoint.state))
    model.training_size = DPVO_TRAINING_SIZE
    return model


def convert_dpvo_checkpoint(
    path: str | os.PathLike[str], out: str | os.PathLike[str]
) -> ConversionReport:
    """Convert a DPVO checkpoint into a salientvo weights file at ``out`` (safetensors, the
    architecture, DPVO's training size and the checkpoint's name and SHA-256 in the
    metadata)."""
    path, out = Path(path), Path(out)
    if out.exists() and path.exists() and out.resolve() == path.resolve():
        raise CheckpointError(f"{out}: the output would overwrite the checkpoint itself")
    checkpoint = read_dpvo_checkpoint(path)
    model = dpvo_network(checkpoint)
    metadata = {
        CONVERTED_FROM_KEY: "dpvo",
        SOURCE_FILE_KEY: path.name,
        SOURCE_SHA256_KEY: checkpoint.sha256,
    }
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        save_weights(model, out, metadata=metadata)
    except OSError as exc:
        raise CheckpointError(f"{out}: cannot write ({exc.strerror or exc})") from None
    state = model.state_dict()
    return ConversionReport(
        checkpoint_path=path,
        checkpoint=checkpoint,
        output=out,
        tensors_written=len(state),
        values_written=sum(t.numel() for t in state.values()),
    )


# ----------------------------------------------------------------------------- reading


def _read_bytes(path: Path) -> bytes:
    if not path.exists():
        raise CheckpointError(f"{path}: checkpoint not found")
    if path.is_dir():
        raise CheckpointError(f"{path}: is a folder, not a checkpoint file")
    try:
        return path.read_bytes()
    except OSError as exc:
        raise CheckpointError(f"{path}: cannot read ({exc.strerror or exc})") from None


#: the weights-only unpickler's reason, inside torch's long message
_UNPICKLER_REASON = re.compile(r"WeightsUnpickler error:\s*(.+)")
_REFUSED_GLOBAL = re.compile(r"Unsupported global: GLOBAL ([\w.]+)")


def _load_tensors_only(path: Path, data: bytes) -> Mapping[str, torch.Tensor]:
    """The checkpoint's state dict, unpickled by torch's weights-only unpickler (which
    builds tensors and plain containers, nothing that runs code)."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # e.g. about the pickle protocol
            raw = torch.load(io.BytesIO(data), weights_only=True, map_location="cpu")
    except pickle.UnpicklingError as exc:
        message = str(exc)
        refused = _REFUSED_GLOBAL.search(message)
        if refused is not None:
            raise CheckpointError(
                f"{path}: refused: the checkpoint holds a pickled {refused.group(1)} object, "
                "not only tensors (unpickling it could run code; save the network's "
                "state_dict() instead)"
            ) from None
        reason = _UNPICKLER_REASON.search(message)
        detail = reason.group(1).strip() if reason else _first_line(exc)
        raise CheckpointError(
            f"{path}: not a PyTorch checkpoint of tensors (the weights-only unpickler "
            f"stopped: {detail})"
        ) from None
    except Exception as exc:  # torch.load of damaged bytes raises many kinds of error
        raise CheckpointError(
            f"{path}: not a readable PyTorch checkpoint ({_first_line(exc)})"
        ) from None
    return _check_state_dict(path, raw)


def _first_line(exc: BaseException) -> str:
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
    text = lines[0] if lines else type(exc).__name__
    return text if len(text) <= 160 else text[:157] + "..."


def _check_state_dict(path: Path, raw: object) -> Mapping[str, torch.Tensor]:
    if not isinstance(raw, Mapping):
        raise CheckpointError(
            f"{path}: holds a {type(raw).__name__}, not a state dict (key → tensor)"
        )
    for key, value in raw.items():
        if not isinstance(key, str):
            raise CheckpointError(f"{path}: a state dict has text keys, found {key!r}")
        if not isinstance(value, torch.Tensor):
            raise CheckpointError(
                f"{path}: key {key!r} holds a {type(value).__name__}, not a tensor (a "
                "training checkpoint? DPVO's network weights are a flat state dict)"
            )
    return raw


@dataclass(frozen=True)
class _NetworkTensors:
    state: dict[str, torch.Tensor]
    dropped_keys: tuple[str, ...]
    parallel_prefix: bool


def _network_tensors(path: Path, raw: Mapping[str, torch.Tensor]) -> _NetworkTensors:
    """The network's tensors under DPVO's keys (prefix removed, legacy head dropped,
    every key and shape checked), the dropped keys, and whether keys were prefixed."""
    state: dict[str, torch.Tensor] = {}
    dropped = []
    prefixed = False
    for key, tensor in raw.items():
        name = key
        while name.startswith(PARALLEL_PREFIX):
            name = name[len(PARALLEL_PREFIX) :]
            prefixed = True
        if LEGACY_KEY_MARK in name:
            dropped.append(key)
            continue
        if name in state:
            raise CheckpointError(f"{path}: key {name!r} appears twice (with and without prefix)")
        state[name] = tensor
    _check_keys(path, state)
    for m in DPVO_KEY_MAP:
        tensor = state[m.dpvo]
        if tuple(tensor.shape) != m.shape:
            raise CheckpointError(
                f"{path}: key {m.dpvo!r} has shape {tuple(tensor.shape)}, DPVO's network "
                f"has {m.shape}"
            )
        if not tensor.is_floating_point():
            raise CheckpointError(f"{path}: key {m.dpvo!r} holds {tensor.dtype}, not floats")
        if not bool(torch.isfinite(tensor).all()):
            raise CheckpointError(f"{path}: key {m.dpvo!r} holds non-finite values")
        state[m.dpvo] = tensor.to(torch.float32).contiguous()
    return _NetworkTensors(state, tuple(dropped), prefixed)


def _check_keys(path: Path, state: Mapping[str, torch.Tensor]) -> None:
    known = {m.dpvo for m in DPVO_KEY_MAP}
    unknown = [k for k in state if k not in known]
    missing = [m.dpvo for m in DPVO_KEY_MAP if m.dpvo not in state]
    problems = []
    if unknown:
        problems.append(f"unknown key {unknown[0]!r} ({len(unknown)} not in DPVO's network)")
    if missing:
        problems.append(f"missing key {missing[0]!r} ({len(missing)} of its {DPVO_TENSORS} absent)")
    if problems:
        raise CheckpointError(f"{path}: not DPVO's network: " + "; ".join(problems))


# -------------------------------------------------------------------------- transforms


def _transformed(tensor: torch.Tensor, transform: Transform) -> torch.Tensor:
    if transform is Transform.BGR_TO_RGB:
        return tensor.flip(1).contiguous()
    if transform is Transform.QUARTER:
        return tensor / 4.0
    if transform is Transform.CORR_COLUMNS:
        return corr_columns_to_salientvo(tensor)
    return tensor.clone()


def corr_columns_to_salientvo(weight: torch.Tensor) -> torch.Tensor:
    """The (out, 882) weight of a layer reading DPVO's correlation features → the weight
    reading salientvo's: DPVO's column ((((ox·W + oy)·P + py)·P + px)·L + level) becomes
    column ((((level·P + py)·P + px)·W + oy)·W + ox) (W = 7 window offsets, P = 3 patch
    pixels a side, L = 2 levels)."""
    config = DPVO_NETWORK
    window = 2 * config.corr_radius + 1
    P, L = config.patch_size, len(config.corr_levels)
    out = weight.shape[0]
    by_axis = weight.reshape(out, window, window, P, P, L)  # (out, ox, oy, py, px, level)
    return by_axis.permute(0, 5, 3, 4, 2, 1).reshape(out, -1).contiguous()
