"""Each stage trains (a few CPU steps reduce its loss), resumes exactly, and never needs
depth; the manifest lists what was read."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from salientvo.cli.main import main
from salientvo.data.sequence import DatasetFormatError
from salientvo.data.synthetic.sequence import SynthConfig, render_sequence
from salientvo.data.tartanair import read_tartanair
from salientvo.nn.network import load_weights, random_network
from salientvo.train.clips import DataSource, read_training_sequences
from salientvo.train.config import PerturbedStart, PhotoFlowConfig
from salientvo.train.distributed import DistInfo
from salientvo.train.loop import CHECKPOINT_DIR, WEIGHTS_FILE, TrainingError
from salientvo.train.recipes import MICRO_RECIPE, Recipe, with_seed
from salientvo.train.stages import (
    PoseTask,
    PretrainTask,
    TrainingMonitor,
    run_pose_stage,
    run_pretrain,
)
from tests.helpers import SEQUENCES

REPO = Path(__file__).resolve().parents[2]


def _overfit(task, steps: int, lr: float, batch: int = 1) -> list[float]:
    """Train on a fixed batch (the same samples and seeds every step); the batch losses."""
    optimiser = torch.optim.Adam(task.parameters(), lr=lr)
    losses = []
    torch.use_deterministic_algorithms(True)
    try:
        for _ in range(steps):
            optimiser.zero_grad()
            total = 0.0
            for b in range(batch):
                out = task.sample_loss(0, b, torch.Generator().manual_seed(b))
                (out.loss / batch).backward()
                total += float(out.loss.detach()) / batch
            optimiser.step()
            losses.append(total)
    finally:
        torch.use_deterministic_algorithms(False)
    return losses


@pytest.mark.parametrize("sub_stage", ["feature", "flow"])
def test_pretraining_steps_reduce_the_loss(photo_folder: Path, sub_stage: str) -> None:
    config = getattr(MICRO_RECIPE, sub_stage)
    task = PretrainTask(random_network(MICRO_RECIPE.network, seed=1), config, photo_folder)
    losses = _overfit(task, 12, 1e-3)
    # The salient patches are chosen anew on the changing features every step, so single
    # steps are noisy (±10 %): compare the first and the last four steps' means.
    assert sum(losses[-4:]) < 0.95 * sum(losses[:4]), losses


@pytest.mark.parametrize("stage", ["pose", "refine", "pose with the motion prior"])
def test_pose_steps_reduce_the_loss(sequence_root: Path, stage: str) -> None:
    if stage == "pose with the motion prior":
        config = replace(MICRO_RECIPE.pose, translation_damping=0.9, rotation_damping=0.5)
    else:
        config = getattr(MICRO_RECIPE, stage)
    sequences = read_training_sequences(sequence_root / "train")
    task = PoseTask(random_network(MICRO_RECIPE.network, seed=1), config, sequences, [], DistInfo())
    losses = _overfit(task, 20, 1e-3, batch=3)
    # The unroll's loss is noisy from step to step (BA, patch selection on changing
    # features); its level falls.
    # (measured: 0.64 of the start for pose training, 0.85 for refining)
    assert np.mean(losses[-4:]) < 0.95 * np.mean(losses[:4]), losses


def test_a_disturbed_start_begins_near_the_truth_and_trains_the_network(
    sequence_root: Path,
) -> None:
    """From the disturbed ground truth the unroll starts with the disturbance's error, far
    below the identity start's whole motion, and the pose loss reaches the network.

    (Not an overfitting test like the one above: near the truth a random network's loss
    is a coin flip from step to step, even along its own gradient; measured: 20 steps at
    lr 1e-3 end 7 % above the start on one thread and below it on two.)"""
    sequences = read_training_sequences(sequence_root / "train")
    losses = {}
    for name, start in (("identity", None), ("disturbed", PerturbedStart())):
        config = replace(MICRO_RECIPE.pose, start=start)
        net = random_network(MICRO_RECIPE.network, seed=1)
        task = PoseTask(net, config, sequences, [], DistInfo())
        out = task.sample_loss(0, 0, torch.Generator().manual_seed(0))
        losses[name] = float(out.loss.detach())
        if start is not None:
            out.loss.backward()
            for part in (net.fnet, net.inet, net.update):
                grads = [p.grad for p in part.parameters() if p.grad is not None]
                assert grads and all(bool(torch.isfinite(g).all()) for g in grads)
                assert sum(float(g.abs().sum()) for g in grads) > 0
    assert losses["disturbed"] < 0.5 * losses["identity"], losses


def _short(recipe=MICRO_RECIPE, steps: int = 6):
    pose = replace(recipe.pose, optim=replace(recipe.pose.optim, steps=steps, checkpoint_every=2))
    return replace(recipe, pose=pose)


def test_killed_and_resumed_training_ends_with_the_same_weights(
    sequence_root: Path, tmp_path: Path
) -> None:
    recipe = _short()
    data = sequence_root / "train"
    full = run_pose_stage(recipe, "pose", data, tmp_path / "full")
    part = run_pose_stage(recipe, "pose", data, tmp_path / "part", stop_after=3)
    assert part.steps_done == 3 and not part.weights.exists()
    # A crash after the last checkpoint (step 2) loses steps 2-3; --resume redoes them.
    resumed = run_pose_stage(recipe, "pose", data, tmp_path / "part", resume=True)
    a, b = load_file(full.weights), load_file(resumed.weights)
    assert a.keys() == b.keys()
    assert all(torch.equal(a[k], b[k]) for k in a)
    rows = (tmp_path / "part" / "metrics.csv").read_text().splitlines()
    assert [int(r.split(",")[0]) for r in rows[1:]] == list(range(6))


def test_an_interrupted_run_saves_its_last_step_and_resumes_to_the_same_weights(
    sequence_root: Path, tmp_path: Path
) -> None:
    """Asked to stop after step 3 (between checkpoints: every 2), the run writes a
    checkpoint there, no weights, and --resume ends where an uninterrupted run does."""
    recipe = _short()
    data = sequence_root / "train"
    full = run_pose_stage(recipe, "pose", data, tmp_path / "full")
    asked = iter([False, False, True])
    part = run_pose_stage(
        recipe, "pose", data, tmp_path / "part", interrupted=lambda: next(asked, True)
    )
    assert part.interrupted and part.steps_done == 3 and not part.weights.exists()
    state = json.loads((tmp_path / "part" / CHECKPOINT_DIR / "state.json").read_text())
    assert state["next_step"] == 3  # nothing done is lost
    resumed = run_pose_stage(recipe, "pose", data, tmp_path / "part", resume=True)
    assert not resumed.interrupted and resumed.steps_done == 6
    a, b = load_file(full.weights), load_file(resumed.weights)
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_pose_and_refine_run_without_depth_and_list_their_data(
    sequence_root: Path, tmp_path: Path
) -> None:
    recipe = _short(steps=2)
    refine = replace(recipe.refine, optim=replace(recipe.refine.optim, steps=2))
    recipe = replace(recipe, refine=refine)
    assert not list(sequence_root.rglob("*depth*"))
    pose = run_pose_stage(
        recipe, "pose", sequence_root / "train", tmp_path / "pose", validation=sequence_root / "val"
    )
    refined = run_pose_stage(
        recipe, "refine", sequence_root / "train", tmp_path / "refine", init=pose.weights
    )
    assert refined.weights.is_file()
    manifest = json.loads((tmp_path / "pose" / "manifest.json").read_text())
    assert [s["name"] for s in manifest["sequences"]] == ["a_room", "b_corridor"]
    assert [s["name"] for s in manifest["validation"]] == ["c_room"]
    config = json.loads((tmp_path / "refine" / "config.json").read_text())
    assert config["stage"] == "refine" and config["settings"]["num_salient"] == 12
    digest = hashlib.sha256(pose.weights.read_bytes()).hexdigest()
    assert config["init"] == {"path": str(pose.weights.resolve()), "sha256": digest}
    assert json.loads((tmp_path / "pose" / "config.json").read_text())["init"] is None
    metrics = (tmp_path / "pose" / "metrics.csv").read_text()
    assert "val_ate" in metrics.splitlines()[0]
    # the weights record the frame size they were trained at
    clip = recipe.pose.clip
    assert load_weights(pose.weights).training_size == (clip.width, clip.height)


def _with_photo_flow(recipe, weight: float = 1.0):
    pose = replace(recipe.pose, photo_flow=PhotoFlowConfig(stage=recipe.flow, weight=weight))
    return replace(recipe, pose=pose)


def test_the_photo_flow_term_adds_the_homography_loss_of_the_photos(
    sequence_root: Path, photo_folder: Path
) -> None:
    sequences = read_training_sequences(sequence_root / "train")
    model = random_network(MICRO_RECIPE.network, seed=1)
    recipe = _with_photo_flow(MICRO_RECIPE, weight=0.5)
    plain = PoseTask(model, MICRO_RECIPE.pose, sequences, [], DistInfo())
    mixed = PoseTask(model, recipe.pose, sequences, [], DistInfo(), photo_folder)
    photos = PretrainTask(model, recipe.flow, photo_folder, recipe.pose.optim.batch_size)
    torch.use_deterministic_algorithms(True)
    try:
        a = plain.sample_loss(3, 0, torch.Generator().manual_seed(7))
        b = mixed.sample_loss(3, 0, torch.Generator().manual_seed(7))
        # The pose unroll draws from the generator first; the homography sample continues it.
        generator = torch.Generator().manual_seed(7)
        plain.sample_loss(3, 0, generator)
        c = photos.sample_loss(3, 0, generator)
    finally:
        torch.use_deterministic_algorithms(False)
    assert b.metrics["loss"] == a.metrics["loss"]  # the pose part is unchanged
    assert b.metrics["photo_loss"] == pytest.approx(c.metrics["loss"], rel=1e-6)
    expected = float(a.loss.detach()) + 0.5 * float(c.loss.detach())
    assert float(b.loss.detach()) == pytest.approx(expected, rel=1e-5)
    assert c.metrics["flow"] > 0


def test_a_photo_flow_stage_lists_its_photos_and_needs_them(
    sequence_root: Path, photo_folder: Path, tmp_path: Path
) -> None:
    recipe = _with_photo_flow(_short(steps=2))
    data = sequence_root / "train"
    with pytest.raises(TrainingError, match="photos"):
        run_pose_stage(recipe, "pose", data, tmp_path / "none")
    result = run_pose_stage(recipe, "pose", data, tmp_path / "pose", photos=photo_folder)
    assert result.weights.is_file()
    manifest = json.loads((tmp_path / "pose" / "manifest.json").read_text())
    assert len(manifest["photos"]) == 4 and len(manifest["sequences"]) == 2
    header = (tmp_path / "pose" / "metrics.csv").read_text().splitlines()[0].split(",")
    assert {"loss", "photo_loss", "photo_flow"} <= set(header)


def _one_step_pretraining() -> Recipe:
    """`micro` with one step in each pre-training sub-stage."""
    return replace(
        MICRO_RECIPE,
        feature=replace(MICRO_RECIPE.feature, optim=replace(MICRO_RECIPE.feature.optim, steps=1)),
        flow=replace(MICRO_RECIPE.flow, optim=replace(MICRO_RECIPE.flow.optim, steps=1)),
    )


def test_manifest_holds_no_evaluation_sequence(photo_folder: Path, tmp_path: Path) -> None:
    recipe = _one_step_pretraining()
    run_pretrain(recipe, photo_folder, tmp_path / "pre")
    for sub in ("feature", "flow"):
        text = (tmp_path / "pre" / sub / "manifest.json").read_text()
        assert len(json.loads(text)["photos"]) == 4
        assert str(SEQUENCES) not in text and "shared/data/sequences" not in text


def test_flow_only_pretraining_continues_given_weights(photo_folder: Path, tmp_path: Path) -> None:
    recipe = _one_step_pretraining()
    with pytest.raises(TrainingError, match="--init"):
        run_pretrain(recipe, photo_folder, tmp_path / "none", flow_only=True)
    first = run_pretrain(recipe, photo_folder, tmp_path / "first")
    more = run_pretrain(recipe, photo_folder, tmp_path / "more", init=first.weights, flow_only=True)
    assert more.weights == tmp_path / "more" / "flow" / WEIGHTS_FILE
    assert not (tmp_path / "more" / "feature").exists()
    config = json.loads((tmp_path / "more" / "flow" / "config.json").read_text())
    assert config["init"]["path"] == str(first.weights)
    a, b = load_file(first.weights), load_file(more.weights)
    assert any(not torch.equal(a[k], b[k]) for k in a)  # it trained on from them


def test_pretraining_stopped_early_resumes_to_the_same_weights(
    photo_folder: Path, tmp_path: Path
) -> None:
    def short(stage):
        return replace(stage, optim=replace(stage.optim, steps=3, checkpoint_every=1))

    recipe = replace(
        MICRO_RECIPE, feature=short(MICRO_RECIPE.feature), flow=short(MICRO_RECIPE.flow)
    )
    full = run_pretrain(recipe, photo_folder, tmp_path / "full")
    part = run_pretrain(recipe, photo_folder, tmp_path / "part", stop_after=2)
    # stopped inside the feature sub-stage: no weights yet, the flow sub-stage not begun
    assert part.steps_done == 2 and not (tmp_path / "part" / "feature" / WEIGHTS_FILE).exists()
    assert not (tmp_path / "part" / "flow").exists()
    resumed = run_pretrain(recipe, photo_folder, tmp_path / "part", resume=True)
    assert resumed.weights == tmp_path / "part" / "flow" / WEIGHTS_FILE
    a, b = load_file(full.weights), load_file(resumed.weights)
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_a_run_resumes_only_with_the_settings_and_data_it_began_with(
    sequence_root: Path, tmp_path: Path
) -> None:
    recipe = _short(steps=4)
    data = sequence_root / "train"
    run_pose_stage(recipe, "pose", data, tmp_path, stop_after=2)
    with pytest.raises(TrainingError, match="another settings"):
        run_pose_stage(with_seed(recipe, 1), "pose", data, tmp_path, resume=True)
    subset = tmp_path.parent / f"{tmp_path.name}_subset"
    subset.mkdir()
    first = sorted(p for p in data.iterdir() if p.is_dir())[0]
    shutil.copytree(first, subset / first.name)
    with pytest.raises(TrainingError, match="another data"):
        run_pose_stage(recipe, "pose", subset, tmp_path, resume=True)
    assert run_pose_stage(recipe, "pose", data, tmp_path, resume=True).steps_done == 4


def test_a_setting_added_since_a_run_began_does_not_block_its_resume_at_its_default(
    sequence_root: Path, tmp_path: Path
) -> None:
    recipe = _short(steps=4)
    data = sequence_root / "train"
    run_pose_stage(recipe, "pose", data, tmp_path, stop_after=2)
    config_file = next(tmp_path.rglob("config.json"))
    written = json.loads(config_file.read_text())
    # as a run written before these settings existed: one of the stage, one nested deeper
    del written["settings"]["confidence_only"]
    del written["settings"]["clip"]["max_pose_distance"]
    config_file.write_text(json.dumps(written))
    # the same setting away from its default is another run
    other = replace(recipe, pose=replace(recipe.pose, confidence_only=True))
    with pytest.raises(TrainingError, match="another settings"):
        run_pose_stage(other, "pose", data, tmp_path, resume=True)
    assert run_pose_stage(recipe, "pose", data, tmp_path, resume=True).steps_done == 4


def test_the_seed_option_sets_every_stage_and_is_recorded(
    sequence_root: Path, tmp_path: Path
) -> None:
    seeded = with_seed(MICRO_RECIPE, 7)
    stages = (seeded.feature, seeded.flow, seeded.pose, seeded.refine)
    assert {stage.optim.seed for stage in stages} == {7}
    args = ["train", "pose", "--recipe", "micro", "--data", str(sequence_root / "train")]
    assert main([*args, "--out", str(tmp_path / "r"), "--seed", "7", "--stop-after", "1"]) == 0
    config = json.loads((tmp_path / "r" / "config.json").read_text())
    assert config["settings"]["optim"]["seed"] == 7


def test_validation_sequences_must_be_held_out(sequence_root: Path, tmp_path: Path) -> None:
    with pytest.raises(TrainingError, match="also a training sequence"):
        run_pose_stage(
            _short(), "pose", sequence_root / "train", tmp_path, validation=sequence_root / "train"
        )


def test_a_checkpoint_holding_code_is_refused(sequence_root: Path, tmp_path: Path) -> None:
    recipe = _short(steps=4)
    run_pose_stage(recipe, "pose", sequence_root / "train", tmp_path, stop_after=2)
    torch.save({"state": np.random.default_rng(0)}, tmp_path / "checkpoint" / "optimizer.pt")
    with pytest.raises(TrainingError, match="cannot resume"):
        run_pose_stage(recipe, "pose", sequence_root / "train", tmp_path, resume=True)


def test_cli_errors_are_one_line(sequence_root: Path, tmp_path: Path, capsys) -> None:
    assert (
        main(
            [
                "train",
                "pose",
                "--recipe",
                "micro",
                "--data",
                str(tmp_path / "no"),
                "--out",
                str(tmp_path / "r"),
            ]
        )
        == 2
    )
    assert "error:" in capsys.readouterr().err
    code = main(
        [
            "train",
            "pose",
            "--recipe",
            "micro",
            "--data",
            str(sequence_root / "train"),
            "--out",
            str(tmp_path / "r2"),
            "--resume",
        ]
    )
    assert code == 2 and "no checkpoint" in capsys.readouterr().err


def _cli(args: list[str], processes: int) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    launcher = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--standalone",
        f"--nproc-per-node={processes}",
    ]
    cmd = (
        [*launcher, "-m", "salientvo", *args]
        if processes > 1
        else [sys.executable, "-m", "salientvo", *args]
    )
    return subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300, cwd=REPO)


def test_sigterm_ends_the_command_with_its_checkpoint_and_status(
    sequence_root: Path, tmp_path: Path
) -> None:
    out = tmp_path / "run"
    args = ["train", "pose", "--recipe", "micro", "--data", str(sequence_root / "train")]
    cmd = [sys.executable, "-m", "salientvo", *args, "--out", str(out)]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(cmd, env=env, cwd=REPO, stderr=subprocess.PIPE, text=True)
    metrics = out / "metrics.csv"
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and proc.poll() is None:
        if metrics.is_file() and len(metrics.read_text().splitlines()) >= 2:  # a step done
            break
        time.sleep(0.2)
    assert proc.poll() is None, "the run ended before it could be interrupted"
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    assert "interrupted after step" in err and "--resume" in err and "Traceback" not in err
    state = json.loads((out / CHECKPOINT_DIR / "state.json").read_text())
    steps_logged = len(metrics.read_text().splitlines()) - 1
    assert state["next_step"] == steps_logged >= 1  # every finished step is kept
    assert not (out / WEIGHTS_FILE).exists()


def test_two_processes_match_one_with_the_same_total_batch(
    sequence_root: Path, tmp_path: Path
) -> None:
    """torchrun with 2 CPU (gloo) processes, each with half the batch, ends with the weights
    of 1 process with the whole batch, up to the order of float32 sums."""
    weights = {}
    for processes in (1, 2):
        out = tmp_path / f"p{processes}"
        args = [
            "train",
            "pose",
            "--recipe",
            "micro",
            "--data",
            str(sequence_root / "train"),
            "--out",
            str(out),
            "--stop-after",
            "3",
        ]
        done = _cli(args, processes)
        assert done.returncode == 0, done.stderr[-2000:]
        weights[processes] = load_file(out / "checkpoint" / "model.safetensors")
    one, two = weights[1], weights[2]
    worst = max(float((one[k] - two[k]).abs().max()) for k in one)
    changed = max(
        float((one[k] - random_network(MICRO_RECIPE.network).state_dict()[k]).abs().max())
        for k in one
    )
    assert worst < 1e-5 and changed > 1e-4, (worst, changed)


def test_a_monitor_measures_the_model_and_its_stop_ends_the_run_resumably(
    sequence_root: Path, tmp_path: Path
) -> None:
    seen: list[bool] = []

    def measure(model) -> dict[str, float]:
        seen.append(model.training)
        return {"probe": float(len(seen))}

    monitor = TrainingMonitor(
        every=2, measure=measure, stop=lambda m: "enough" if m["probe"] >= 2 else None
    )
    pose = MICRO_RECIPE.pose
    pose = replace(pose, validate_every=0, optim=replace(pose.optim, steps=6))
    recipe = replace(MICRO_RECIPE, pose=pose)
    out = tmp_path / "run"
    result = run_pose_stage(recipe, "pose", sequence_root / "train", out, monitor=monitor)
    # measured after steps 2 and 4 (in eval mode), stopped after the second
    assert seen == [False, False] and result.stopped == "enough" and result.steps_done == 4
    assert (out / "stopped.txt").read_text() == "stopped after step 4: enough\n"
    assert not (out / WEIGHTS_FILE).exists()
    rows = (out / "metrics.csv").read_text().splitlines()
    assert len(rows) == 1 + 4 and "probe" in rows[0]
    # the checkpoint of step 4 is there: the run resumes from it without the monitor
    resumed = run_pose_stage(recipe, "pose", sequence_root / "train", out, resume=True)
    assert resumed.stopped is None and resumed.steps_done == recipe.pose.optim.steps


def test_the_flow_gate_stops_a_network_that_corrects_no_flow(tmp_path: Path, capsys) -> None:
    """A random network corrects nothing: its 4-pixel residual stays near 4 > 1."""
    val = tmp_path / "val"
    render_sequence(SynthConfig(frames=8, seed=21, width=128, height=96), val / "v")
    train = tmp_path / "train"
    render_sequence(SynthConfig(frames=12, seed=22, width=128, height=96), train / "t")
    args = ["train", "pose", "--recipe", "micro", "--data", str(train), "--val", str(val)]
    args += ["--out", str(tmp_path / "run"), "--flow-gate-every", "2"]
    assert main(args) == 3
    said = capsys.readouterr().out
    assert "stopped after step 2: flow gate: a 4-pixel displacement is left at" in said
    assert (tmp_path / "run" / "stopped.txt").is_file()


def _as_sevenscenes(tartanair: Path, out: Path, every: int = 1) -> Path:
    """A rendered sequence rewritten in 7-Scenes' layout (every ``every``-th pose kept:
    the others are tracking failures)."""
    seq = read_tartanair(tartanair)
    out.mkdir(parents=True)
    fx, fy, cx, cy = seq.calibration.intrinsics
    np.savetxt(out / "camera-intrinsics.txt", [[fx, 0, cx], [0, fy, cy], [0, 0, 1]])
    matrices = seq.ground_truth.T_world_cam.matrix().numpy()
    for i, path in enumerate(seq.image_paths):
        shutil.copyfile(path, out / f"frame-{i:06d}.color{path.suffix}")
        pose = matrices[i] if i % every == 0 else np.full((4, 4), np.inf)
        np.savetxt(out / f"frame-{i:06d}.pose.txt", pose)
    return out


def test_training_reads_other_layouts_and_mixes_sources_by_weight(
    sequence_root: Path, tmp_path: Path
) -> None:
    kitchen = _as_sevenscenes(sequence_root / "train" / "a_room", tmp_path / "7s" / "kitchen")
    recipe = _short(steps=2)
    sources = [DataSource(sequence_root / "train"), DataSource(tmp_path / "7s", weight=3.0)]
    run_pose_stage(recipe, "pose", sources, tmp_path / "run")
    manifest = json.loads((tmp_path / "run" / "manifest.json").read_text())
    names = [s["name"] for s in manifest["sequences"]]
    assert names == ["a_room", "b_corridor", "kitchen"]
    assert manifest["sequences"][2]["folder"] == str(kitchen.parent)
    # the 7-Scenes source gets 3/4 of the clips
    sequences = read_training_sequences(sequence_root / "train")
    sequences += read_training_sequences(tmp_path / "7s")
    task = PoseTask(
        random_network(MICRO_RECIPE.network),
        recipe.pose,
        sequences,
        [],
        DistInfo(),
        sources=[0, 0, 1],
        weights=[1.0, 3.0],
    )
    rng = np.random.default_rng(0)
    picks = np.bincount([task.pick_sequence(rng) for _ in range(2000)], minlength=3)
    assert picks[2] / 2000 == pytest.approx(0.75, abs=0.03)
    assert picks[0] / 2000 == pytest.approx(0.125, abs=0.03)


def test_a_sequence_with_too_few_posed_frames_is_an_error_naming_it(
    sequence_root: Path, tmp_path: Path
) -> None:
    _as_sevenscenes(sequence_root / "train" / "a_room", tmp_path / "7s" / "sparse", every=5)
    with pytest.raises(DatasetFormatError, match=r"sparse: 5 of its 24 frames have a pose"):
        run_pose_stage(_short(steps=2), "pose", tmp_path / "7s", tmp_path / "run")
    assert not (tmp_path / "run").exists()


def test_a_start_may_differ_from_the_recipe_in_its_confidence_axes_alone(tmp_path: Path) -> None:
    from salientvo.nn.network import save_weights
    from salientvo.train.stages import _initial_model

    weights = tmp_path / "plain.safetensors"
    save_weights(random_network(MICRO_RECIPE.network, seed=3), weights)
    oriented = replace(MICRO_RECIPE, network=replace(MICRO_RECIPE.network, orientation_footprint=3))
    model = _initial_model(oriented, weights, seed=0, training_size=(96, 64))
    assert model.config == oriented.network
    start = load_weights(weights).state_dict()
    assert all(torch.equal(v, start[k]) for k, v in model.state_dict().items())
    wider = replace(MICRO_RECIPE, network=replace(MICRO_RECIPE.network, corr_radius=2))
    with pytest.raises(TrainingError, match="its architecture"):
        _initial_model(wider, weights, seed=0, training_size=(96, 64))
