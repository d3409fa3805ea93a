"""scripts/export_shipped_model.py: stages trained one after another from the shipped model
are added, in order, to the shipped manifest, and the last stage's weights are written."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest
import torch
from safetensors import safe_open

from salientvo.models import CPU_MODEL_FILE
from salientvo.nn.config import CPU_NETWORK
from salientvo.nn.network import load_weights, random_network, save_weights

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "export_shipped_model.py"


def _script():
    spec = importlib.util.spec_from_file_location("export_shipped_model", SCRIPT)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _stage(folder: Path, recipe: str, steps: int, seed: int, manifest: dict) -> Path:
    folder.mkdir(parents=True)
    save_weights(random_network(CPU_NETWORK, seed=seed), folder / "weights.safetensors")
    (folder / "config.json").write_text(json.dumps({"recipe": recipe}))
    (folder / "manifest.json").write_text(json.dumps(manifest))
    rows = ["step,loss", *(f"{i},1.0" for i in range(steps))]
    (folder / "metrics.csv").write_text("\n".join(rows) + "\n")
    return folder


def test_stages_after_the_shipped_model_are_added_in_order(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    script = _script()
    shipped = json.loads(script.MANIFEST.read_text())
    flow = _stage(tmp_path / "flow", "long-flow-photo", 5, 1, {"photos": ["/x/photos/a/1.jpg"]})
    real = {"name": "redkitchen", "frames": 30, "folder": "/data/train/sevenscenes_rk"}
    pose = _stage(tmp_path / "pose", "long-flow-confidence", 3, 2, {"sequences": [real]})
    out = tmp_path / "out"
    argv = ["export", "--after-shipped", "flow-a", str(flow), "--after-shipped", "conf-b"]
    monkeypatch.setattr(sys, "argv", [*argv, str(pose), "--out", str(out)])
    script.main()

    manifest = json.loads((out / script.MANIFEST.name).read_text())
    assert list(manifest["stages"]) == [*shipped["stages"], "flow-a", "conf-b"]
    assert manifest["stages"]["flow-a"] == {"recipe": "long-flow-photo", "steps": 5}
    assert manifest["stages"]["conf-b"] == {"recipe": "long-flow-confidence", "steps": 3}
    assert "photos/a/1.jpg" in manifest["photos"] and "photos/a/1.jpg" not in shipped["photos"]
    names = {(s["name"], s["folder"]) for s in manifest["sequences"]}
    assert ("redkitchen", "sevenscenes_rk") in names
    # the last stage's weights, with the stages in their metadata
    written = load_weights(out / CPU_MODEL_FILE)
    last = load_weights(pose / "weights.safetensors")
    for name, value in last.state_dict().items():
        assert torch.equal(written.state_dict()[name], value)
    with safe_open(str(out / CPU_MODEL_FILE), "pt") as handle:
        metadata = handle.metadata()
    assert json.loads(metadata["salientvo.stages"]) == manifest["stages"]
    assert metadata["salientvo.recipe"] == "long-flow-confidence"


def test_a_stage_the_manifest_already_has_is_refused(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    script = _script()
    existing = next(iter(json.loads(script.MANIFEST.read_text())["stages"]))
    flow = _stage(tmp_path / "flow", "long-flow-photo", 2, 1, {})
    argv = ["export", "--after-shipped", existing, str(flow), "--out", str(tmp_path / "out")]
    monkeypatch.setattr(sys, "argv", argv)
    with pytest.raises(SystemExit):
        script.main()
    assert not (tmp_path / "out").exists()
