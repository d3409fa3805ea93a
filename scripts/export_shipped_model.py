"""Copy a trained model into the package with one manifest of everything it was trained on.

    python scripts/export_shipped_model.py RUNS_DIR

RUNS_DIR holds pretrain/feature, pretrain/flow, pose and refine run folders, and
optionally pose-extend (a second pose stage, recipe `small-extend`, between pose and refine).

Writes src/salientvo/models/salientvo-cpu-small.safetensors (the refine stage's weights,
with the recipe and step counts added to the metadata) and ...manifest.json: photo paths
relative to their data root, sequence names and folders, per stage.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from salientvo.models import CPU_MODEL_FILE
from salientvo.nn.network import load_weights, save_weights

STAGES = ("pretrain/feature", "pretrain/flow", "pose", "pose-extend", "refine")
OPTIONAL_STAGES = {"pose-extend"}
MODELS = Path(__file__).resolve().parents[1] / "src" / "salientvo" / "models"


def _relative(path: str, marker: str) -> str:
    """The part of a path from ``marker`` on (machine-independent)."""
    i = path.find(marker)
    return path[i:] if i >= 0 else path


def main() -> None:
    runs = Path(sys.argv[1])
    photos: set[str] = set()
    sequences: dict[str, dict] = {}
    validation: dict[str, dict] = {}
    stages = {}
    for stage in STAGES:
        folder = runs / stage
        if stage in OPTIONAL_STAGES and not folder.is_dir():
            continue
        manifest = json.loads((folder / "manifest.json").read_text())
        config = json.loads((folder / "config.json").read_text())
        steps = sum(1 for _ in (folder / "metrics.csv").open()) - 1
        stages[stage] = {"recipe": config["recipe"], "steps": steps}
        photos.update(_relative(p, "photos/") for p in manifest.get("photos", []))
        for key, target in (("sequences", sequences), ("validation", validation)):
            for s in manifest.get(key, []):
                target[s["name"]] = {"frames": s["frames"], "folder": Path(s["folder"]).name}
    model = load_weights(runs / "refine" / "weights.safetensors")
    recipe = stages["refine"]["recipe"]
    metadata = {"salientvo.recipe": recipe, "salientvo.stages": json.dumps(stages)}
    save_weights(model, MODELS / CPU_MODEL_FILE, metadata=metadata)
    manifest = {
        "model": CPU_MODEL_FILE,
        "stages": stages,
        "photos": sorted(photos),
        "sequences": [{"name": k, **v} for k, v in sorted(sequences.items())],
        "validation": [{"name": k, **v} for k, v in sorted(validation.items())],
    }
    out = MODELS / CPU_MODEL_FILE.replace(".safetensors", ".manifest.json")
    out.write_text(json.dumps(manifest, indent=1) + "\n")
    size = (MODELS / CPU_MODEL_FILE).stat().st_size / 2**20
    print(f"{MODELS / CPU_MODEL_FILE} ({size:.1f} MiB), {out}")


if __name__ == "__main__":
    main()
