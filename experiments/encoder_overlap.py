"""Does encoding the next frame in a worker thread, while the current frame's update runs,
make the online odometry faster on a 2-core CPU? And how much does a second thread buy?

    python experiments/encoder_overlap.py [--sequence SEQUENCE_FOLDER]

Tracks the sequence (CPU preset, shipped model, the model's working size, frames prepared
beforehand as ``benchmarks/bench_vo.py --real`` does) four ways in one process: 2 threads,
1 thread, and with the encoder overlapped at 1 and at 2 threads; prints frames per second,
the stage times, and whether the overlap leaves the trajectory bit-identical. The overlap is
a predictor defined here (not in the package): ``NetworkPredictor`` whose ``add_frame``
takes the encoding started for that image during the previous frame's update.
Record: docs/experiments/encoder-overlap.md.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

from bench_vo import STAGES, _real_frames
from salientvo.data.datasets import read_sequence_folder
from salientvo.data.transform import FrameSize
from salientvo.models import shipped_weights
from salientvo.nn.config import CPU_NETWORK
from salientvo.nn.network import EncodedFrames, load_weights
from salientvo.nn.precision import network_precision
from salientvo.vo import predictor as predictor_module
from salientvo.vo.config import PRESETS
from salientvo.vo.factory import build_odometry

DEFAULT_SEQUENCE = (
    Path(__file__).resolve().parents[2] / "shared/data/sequences/tartanair_hospital_p000"
)


class OverlappingPredictor(predictor_module.NetworkPredictor):
    """The network predictor with ``prefetch(image)``: the encoding of a frame the odometry
    will be given next runs in a worker thread; ``add_frame`` takes it from there."""

    def __init__(self, inner: predictor_module.NetworkPredictor) -> None:
        super().__init__(
            inner.network,
            inner.num_patches,
            inner.salient,
            inner.salient_config.nms_radius,
            inner.precision,
        )
        self.worker = ThreadPoolExecutor(max_workers=1)
        self.pending: deque[tuple[torch.Tensor, Future[EncodedFrames]]] = deque()
        self._encode_now = self.network.encode
        self.network.encode = self._take  # what add_frame calls

    @torch.no_grad()
    def _run(self, images: torch.Tensor) -> EncodedFrames:
        with network_precision(self.precision, self.device):
            return self._encode_now(images)

    def prefetch(self, image: torch.Tensor) -> None:
        self.pending.append((image, self.worker.submit(self._run, image[None])))

    def _take(self, images: torch.Tensor) -> EncodedFrames:
        while self.pending:
            image, future = self.pending.popleft()
            if torch.equal(image[None], images):
                return future.result()
        return self._encode_now(images)


@dataclass(frozen=True)
class Timing:
    frames_per_second: float
    stage_ms: dict[str, float]
    T_world_cam: torch.Tensor


def track(images: list[torch.Tensor], stamps: list[float], K: torch.Tensor, overlap: bool):
    setup = build_odometry(replace(PRESETS["cpu"], seed=0), None)
    vo = setup.odometry
    if overlap:
        vo.predictor = OverlappingPredictor(vo.predictor)
    tic = time.perf_counter()
    for i, (image, stamp) in enumerate(zip(images, stamps, strict=True)):
        if overlap:
            if i == 0:
                vo.predictor.prefetch(image)
            if i + 1 < len(images):
                vo.predictor.prefetch(images[i + 1])
        vo.track(image, stamp, K)
    seconds = time.perf_counter() - tic
    stages = {**vo.stage_seconds, **vo.predictor.stage_seconds}
    n = len(images)
    return Timing(
        n / seconds,
        {k: 1000 * stages.get(k, 0.0) / n for k in STAGES},
        vo.finish().T_world_cam.data,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sequence", type=Path, default=DEFAULT_SEQUENCE)
    args = parser.parse_args()
    _, seq = read_sequence_folder(args.sequence)
    training_size = load_weights(shipped_weights(CPU_NETWORK)).training_size
    images, K, size = _real_frames(seq, FrameSize.parse("auto"), training_size)
    stamps = [float(t) for t in seq.timestamps]
    print(f"{args.sequence.name}: {len(images)} frames at {size[0]}x{size[1]}")
    trajectories = {}
    for threads, overlap in ((2, False), (1, False), (1, True), (2, True)):
        torch.set_num_threads(threads)
        timing = track(images, stamps, K, overlap)
        trajectories[threads, overlap] = timing.T_world_cam
        stages = ", ".join(f"{k} {v:.1f}" for k, v in timing.stage_ms.items())
        print(
            f"threads {threads}, overlap {'yes' if overlap else 'no'}: "
            f"{timing.frames_per_second:.2f} frames/s ({stages} ms per frame)",
            flush=True,
        )
    for threads in (1, 2):
        same = torch.equal(trajectories[threads, True], trajectories[threads, False])
        print(f"{threads} thread(s): overlap leaves the trajectory bit-identical: {same}")


if __name__ == "__main__":
    main()
