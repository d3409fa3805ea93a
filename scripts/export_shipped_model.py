"""Copy a trained model into the package with one manifest of everything it was trained on.

    python scripts/export_shipped_model.py RUNS_DIR
    python scripts/export_shipped_model.py --after-shipped STAGE RUN_DIR [--after-shipped ...]

RUNS_DIR holds pretrain/feature, pretrain/flow, pose and refine run folders, and
optionally pose-extend (a second pose stage, recipe `small-extend`, between pose and
refine) and refine-slow (a second refining stage on sequences rendered at 30 frames/s,
after refine). The last stage present gives the weights.

``--after-shipped STAGE RUN_DIR``: RUN_DIR is one more stage trained from the shipped
weights (``--init`` the packaged file); its weights replace the shipped ones and the
stage, named STAGE, is added to the shipped manifest (whose earlier stages' run folders
need not exist any more). Repeated, the stages follow one another in the order given
(each trained from the one before it) and the last one's weights are shipped.

Writes src/salientvo/models/salientvo-cpu-small.safetensors (the recipe and step counts
added to the metadata) and ...manifest.json (into ``--out DIR`` instead, e.g. to keep a
candidate beside its record before it ships): photo paths relative to their data root,
sequence names, folders, frame rates and renderer seeds, per stage.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from salientvo.data.synthetic.sequence import CONFIG_FILE as SYNTH_CONFIG
from salientvo.data.synthetic.sequence import SynthConfig
from salientvo.models import CPU_MODEL_FILE
from salientvo.nn.network import load_weights, save_weights

STAGES = ("pretrain/feature", "pretrain/flow", "pose", "pose-extend", "refine", "refine-slow")
OPTIONAL_STAGES = {"pose-extend", "refine-slow"}
MODELS = Path(__file__).resolve().parents[1] / "src" / "salientvo" / "models"
MANIFEST = MODELS / CPU_MODEL_FILE.replace(".safetensors", ".manifest.json")
#: the frame rate of the sequences of manifests written before frame rates were recorded
#: (the first shipped models' training sets were rendered at the renderer's default)
LEGACY_FPS = 10.0


def _relative(path: str, marker: str) -> str:
    """The part of a path from ``marker`` on (machine-independent)."""
    i = path.find(marker)
    return path[i:] if i >= 0 else path


def _rendered_with(folder: Path) -> tuple[float | None, int | None]:
    """A synthetic sequence's frame rate and seed (None, None for other sequences)."""
    config = folder / SYNTH_CONFIG
    if not config.is_file():
        return None, None
    synth = SynthConfig.from_json(config.read_text())
    return synth.motion.fps, synth.seed


class _Manifest:
    """The union of several stages' manifests; a sequence is its name, frame rate and seed
    (the same scene rendered at two frame rates has one name, and datasets of two seeds
    share names)."""

    def __init__(self) -> None:
        self.stages: dict[str, dict[str, Any]] = {}
        self.photos: set[str] = set()
        self.entries: dict[str, dict[tuple[str, float | None, int | None], dict]] = {
            "sequences": {},
            "validation": {},
        }

    def add_stage(self, stage: str, folder: Path) -> None:
        manifest = json.loads((folder / "manifest.json").read_text())
        config = json.loads((folder / "config.json").read_text())
        steps = sum(1 for _ in (folder / "metrics.csv").open()) - 1
        self.stages[stage] = {"recipe": config["recipe"], "steps": steps}
        self.photos.update(_relative(p, "photos/") for p in manifest.get("photos", []))
        for key, entries in self.entries.items():
            for s in manifest.get(key, []):
                fps, seed = _rendered_with(Path(s["folder"]))
                entries[(s["name"], fps, seed)] = {
                    "name": s["name"],
                    "frames": s["frames"],
                    "folder": Path(s["folder"]).name,
                    "fps": fps,
                    "seed": seed,
                }

    def add_exported(self, exported: dict[str, Any]) -> None:
        self.stages.update(exported["stages"])
        self.photos.update(exported["photos"])
        for key, entries in self.entries.items():
            for s in exported.get(key, []):
                entry = {**s, "fps": s.get("fps", LEGACY_FPS), "seed": s.get("seed")}
                entries[(entry["name"], entry["fps"], entry["seed"])] = entry

    def as_json(self) -> dict[str, Any]:
        def ordered(entries: dict) -> list[dict]:
            def order(key: tuple) -> tuple:
                name, fps, seed = key
                return name, fps or 0.0, -1 if seed is None else seed

            return [entries[k] for k in sorted(entries, key=order)]

        return {
            "model": CPU_MODEL_FILE,
            "stages": self.stages,
            "photos": sorted(self.photos),
            **{key: ordered(entries) for key, entries in self.entries.items()},
        }


def _write(weights: Path, manifest: _Manifest, last_stage: str, out: Path) -> None:
    model = load_weights(weights)
    recipe = manifest.stages[last_stage]["recipe"]
    metadata = {"salientvo.recipe": recipe, "salientvo.stages": json.dumps(manifest.stages)}
    out.mkdir(parents=True, exist_ok=True)
    save_weights(model, out / CPU_MODEL_FILE, metadata=metadata)
    manifest_file = out / MANIFEST.name
    manifest_file.write_text(json.dumps(manifest.as_json(), indent=1) + "\n")
    size = (out / CPU_MODEL_FILE).stat().st_size / 2**20
    print(f"{out / CPU_MODEL_FILE} ({size:.1f} MiB), {manifest_file}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="?", help="RUNS_DIR")
    parser.add_argument(
        "--after-shipped", nargs=2, action="append", metavar=("STAGE", "RUN_DIR"), default=[]
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=MODELS,
        help="folder for the weights and manifest (default: the package's models folder)",
    )
    args = parser.parse_args()
    manifest = _Manifest()
    if args.after_shipped:
        if args.runs is not None:
            parser.error("give RUNS_DIR or --after-shipped, not both")
        manifest.add_exported(json.loads(MANIFEST.read_text()))
        for stage, folder in args.after_shipped:
            if stage in manifest.stages:
                parser.error(f"the manifest already has a stage {stage!r}")
            manifest.add_stage(stage, Path(folder))
        stage, folder = args.after_shipped[-1]
        _write(Path(folder) / "weights.safetensors", manifest, stage, args.out)
        return
    if args.runs is None:
        parser.error("give RUNS_DIR or --after-shipped STAGE RUN_DIR")
    present = [s for s in STAGES if s not in OPTIONAL_STAGES or (args.runs / s).is_dir()]
    for stage in present:
        manifest.add_stage(stage, args.runs / stage)
    _write(args.runs / present[-1] / "weights.safetensors", manifest, present[-1], args.out)


if __name__ == "__main__":
    main()
