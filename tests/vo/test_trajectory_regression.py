"""Regression guard: the shipped model's trajectories, bit for bit.

The odometry with the shipped weights and the ``cpu`` preset (``salientvo eval`` defaults
but ``--resize none``, the native image size; trial 0) on the four shared real sequences,
and ``salientvo demo``, must give exactly the trajectories recorded in
``tests/vo/expected/`` (TUM files written with ``repr`` floats, so equal text is equal
float64 values). A change of the odometry or the network code that is meant to leave the
computation alone must pass this unchanged; a change that is meant to alter it rewrites the
files (``pytest --update-expected``) in a commit of its own, with its measured effect.

Floating-point results depend on the CPU's vector instruction set, the torch build and the
thread count: the exact comparison runs where those match the recording
(``expected/fingerprint.json``); elsewhere the test checks that the trajectory has every
frame and stays close (``FOREIGN_MACHINE_TOLERANCE_M``), and warns that it is not exact.
"""

from __future__ import annotations

import json
import shutil
import warnings
from pathlib import Path

import pytest
import torch

from salientvo.cli.main import main
from salientvo.geometry.trajectory import Trajectory
from tests.helpers import shared_sequence

EXPECTED = Path(__file__).with_name("expected")
FINGERPRINT_FILE = EXPECTED / "fingerprint.json"
#: on a machine other than the recording one: largest position difference (metres,
#: unaligned, both trajectories in the odometry's own frame) that still passes
FOREIGN_MACHINE_TOLERANCE_M = 0.05

#: case name → (dataset, sequence folder under ../shared/data/sequences)
SHARED_CASES = {
    "tartanair_hospital_p000": ("tartanair", "tartanair_hospital_p000"),
    "kitti_06_first51": ("kitti", "kitti_odometry_06_first51/sequences/06"),
    "euroc_v1_01_easy_first95": ("euroc", "euroc_v1_01_easy_first95"),
    "tum_fr3_long_office_household_17": ("tum", "tum_fr3_long_office_household_17"),
}
DEMO_CASE = "demo"


def machine_fingerprint() -> dict[str, object]:
    return {
        "torch": torch.__version__,
        "cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "threads": torch.get_num_threads(),
    }


def _run_shared(name: str, tmp_path: Path) -> Path:
    dataset, folder = SHARED_CASES[name]
    root = shared_sequence(folder.split("/")[0]).parent / folder
    out = tmp_path / "eval"
    args = ["eval", "--dataset", dataset, "--root", str(root), "--resize", "none"]
    assert main([*args, "--out", str(out)]) == 0
    (found,) = out.glob("*/trial_0.txt")
    return found


def _run_demo(tmp_path: Path) -> Path:
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out)]) == 0
    return out / "trajectory.txt"


def _produce(name: str, tmp_path: Path) -> Path:
    return _run_demo(tmp_path) if name == DEMO_CASE else _run_shared(name, tmp_path)


def _max_position_difference(a: Path, b: Path) -> float:
    ta, tb = Trajectory.load_tum(a), Trajectory.load_tum(b)
    assert len(ta) == len(tb), f"{len(ta)} poses against {len(tb)} expected"
    return float((ta.positions - tb.positions).norm(dim=-1).max())


#: the full-size runs of the longer sequences take minutes: marked slow
SLOW_CASES = ("tartanair_hospital_p000", "kitti_06_first51")


@pytest.mark.parametrize(
    "name",
    [
        pytest.param(name, marks=[pytest.mark.slow] if name in SLOW_CASES else [])
        for name in (DEMO_CASE, *SHARED_CASES)
    ],
)
def test_trajectory_matches_recording(name: str, tmp_path: Path, request) -> None:
    produced = _produce(name, tmp_path)
    expected = EXPECTED / f"{name}.txt"
    if request.config.getoption("--update-expected"):
        EXPECTED.mkdir(exist_ok=True)
        shutil.copyfile(produced, expected)
        FINGERPRINT_FILE.write_text(json.dumps(machine_fingerprint(), indent=2) + "\n")
        return
    recorded = json.loads(FINGERPRINT_FILE.read_text())
    if recorded == machine_fingerprint():
        same = produced.read_text() == expected.read_text()
        assert same, (
            f"{name}: the trajectory changed (largest position difference "
            f"{_max_position_difference(produced, expected):.3g} m)"
        )
        return
    difference = _max_position_difference(produced, expected)
    assert difference <= FOREIGN_MACHINE_TOLERANCE_M, (
        f"{name}: {difference:.3g} m from the recording (made on {recorded}, this machine "
        f"is {machine_fingerprint()})"
    )
    warnings.warn(
        f"{name}: not bit-compared (recorded on {recorded}, this machine is "
        f"{machine_fingerprint()}); within {difference:.2g} m of the recording",
        stacklevel=1,
    )
