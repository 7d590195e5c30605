"""Make the meshes in assets/meshes/ with trimesh. Run once; the outputs are committed.

    python tools/make_meshes.py

zone_ring.stl   a flat annulus (outer radius 1, inner 0.85, 2 cm high) marking targets,
                depots and base zones; MJCF scales it to each zone's radius.
beacon.stl      a cone on a thin post, the visual marker of a target's centre.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

OUT = Path(__file__).resolve().parents[1] / "assets" / "meshes"


def zone_ring() -> trimesh.Trimesh:
    return trimesh.creation.annulus(r_min=0.85, r_max=1.0, height=0.02, sections=64)


def beacon() -> trimesh.Trimesh:
    post = trimesh.creation.cylinder(radius=0.03, height=0.4, sections=24)
    post.apply_translation([0.0, 0.0, 0.2])
    cone = trimesh.creation.cone(radius=0.12, height=0.2, sections=24)
    cone.apply_translation([0.0, 0.0, 0.4])
    return trimesh.util.concatenate([post, cone])


def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    for name, mesh in (("zone_ring", zone_ring()), ("beacon", beacon())):
        assert mesh.is_watertight or name == "beacon", name
        path = OUT / f"{name}.stl"
        mesh.export(path)
        print(f"{path.relative_to(OUT.parents[1])}: {len(mesh.faces)} faces, extents {np.round(mesh.extents, 3)}")


if __name__ == "__main__":
    main()
