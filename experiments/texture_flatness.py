"""How featureless the renderer's textures are: the share of flat texels (a brightness step
to a neighbour below ``FLAT_STEP``) of the building finishes against the other surface
textures (the photos of ../shared/data/photos when present, else the bundled images), and
the procedural ones.

    python experiments/texture_flatness.py [--photos DIR] [--seed N]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from salientvo.data.synthetic.textures import DEFAULT_PHOTOS, FLAT_STEP, TextureLibrary, flat_share


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--photos", type=Path, default=DEFAULT_PHOTOS)
    parser.add_argument("--seed", type=int, default=3)
    args = parser.parse_args()
    photos = args.photos if args.photos.is_dir() else None
    library = TextureLibrary.build(photos, seed=args.seed, with_finishes=True)
    groups: dict[str, list[float]] = {"finishes": [], "procedural": [], library.source: []}
    for texture in library.textures[: library.sky]:
        if texture.name.startswith("finish-"):
            group = "finishes"
        elif texture.name.startswith("procedural-"):
            group = "procedural"
        else:
            group = library.source
        groups[group].append(flat_share(texture.levels[0]))
    print(f"share of flat texels (step < {FLAT_STEP}), seed {args.seed}")
    print("| textures | count | median | min | max |\n|---|---|---|---|---|")
    for name, shares in groups.items():
        if shares:
            values = np.array(shares)
            print(f"| {name} | {len(values)} | {np.median(values):.2f} | {values.min():.2f} "
                  f"| {values.max():.2f} |")  # fmt: skip


if __name__ == "__main__":
    main()
