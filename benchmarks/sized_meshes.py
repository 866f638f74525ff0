"""Generated meshes of about the vertex counts a benchmark asks for (the demo generator's marching cubes, whose
vertex count grows as the square of its grid resolution), shared by the benchmark scripts."""

from __future__ import annotations

from pathlib import Path

#: Grid resolution of the demo generator's biped for about this many vertices.
RESOLUTION = {1000: 34, 5000: 74, 10000: 104, 40000: 212, 50000: 232}


def sized_meshes(folder: Path, targets: tuple[int, ...], seed: int) -> dict[int, Path]:
    """One biped per target vertex count under ``folder``: {its actual vertex count: its OFF file}."""
    from owks_cli.demo.generator import generate_dataset
    from owks_cli.io.mesh_io import read_mesh

    out = {}
    for target in targets:
        generate_dataset(folder / str(target), classes=["biped"], poses=1, resolution=RESOLUTION[target], seed=seed)
        path = next((folder / str(target)).glob("*.off"))
        out[len(read_mesh(path)[0])] = path
    return out
