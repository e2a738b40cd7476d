"""Make the Pioneer 3-DX chassis mesh: ``assets/chassis.stl``.

The chassis is the robot's body outline seen from above, extruded between the body's underside
and its top plate. The outline is the union of two discs, a nose disc and a tail disc, as the
Pioneer's front and rear sonar rings are arcs, with a rectangular well cut into each side for the
drive wheels. All lengths are metres, in the robot frame: origin on the ground under the midpoint
of the wheel axle, x forward, y left, z up.

    python models/pioneer3dx/make_chassis.py            # rewrite assets/chassis.stl
    python models/pioneer3dx/make_chassis.py -o X.stl   # write elsewhere

The output is deterministic (same bytes on every run); tests check that the committed mesh is what
this script makes.
"""

from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path

import numpy as np
import trimesh

HERE = Path(__file__).resolve().parent
DEFAULT_OUT = HERE / "assets" / "chassis.stl"

FRONT_X = 0.1825
"""x of the nose tip, m. FRONT_X - REAR_X = 0.455 m, the datasheet length."""
REAR_X = -0.2725
"""x of the tail tip, m. The axle sits 4.5 cm ahead of the body's middle, as in the Webots model
(its front sonars reach x = +0.16 m, its rear ones x = -0.26 m about the axle)."""
NOSE_RADIUS = 0.20
"""Radius of the nose arc, m (the Webots model's front top plate is a 0.2 m disc)."""
TAIL_RADIUS = 0.18
"""Radius of the tail arc, m (the Webots model's rear top plate is a 0.18 m disc)."""
WELL_HALF_LENGTH = 0.115
"""Half the length of each wheel well along x, m: the 0.0975 m wheel plus 1.75 cm."""
WELL_INNER_Y = 0.13
"""|y| of the well's inner wall, m; the wheel's inner face is at 0.165 - 0.0235 = 0.1415 m."""
BOTTOM_Z = 0.06
"""Underside of the body above the ground, m (assumed)."""
TOP_Z = 0.237
"""Top of the body above the ground, m: the datasheet height."""
ARC_SEGMENT = np.radians(7.5)
"""Largest angle between outline vertices on an arc, rad."""


def _arc(cx: float, radius: float, t0: float, t1: float) -> np.ndarray:
    """Points (x, y) on the circle about (cx, 0) from angle t0 to t1 (rad), both ends included."""
    n = max(1, int(np.ceil(abs(t1 - t0) / ARC_SEGMENT)))
    t = np.linspace(t0, t1, n + 1)
    return np.column_stack([cx + radius * np.cos(t), radius * np.sin(t)])


def outline() -> np.ndarray:
    """The chassis outline, (n, 2) vertices in metres, counter-clockwise, no vertex repeated.

    Upper (y > 0) half from the nose tip to the tail tip, then its mirror image back.
    """
    nose_cx = FRONT_X - NOSE_RADIUS
    tail_cx = REAR_X + TAIL_RADIUS
    # The nose arc runs until the front wall of the well, the tail arc from its rear wall.
    t_nose = np.arccos((WELL_HALF_LENGTH - nose_cx) / NOSE_RADIUS)
    t_tail = np.arccos((-WELL_HALF_LENGTH - tail_cx) / TAIL_RADIUS)
    upper = np.vstack(
        [
            _arc(nose_cx, NOSE_RADIUS, 0.0, t_nose),
            [[WELL_HALF_LENGTH, WELL_INNER_Y], [-WELL_HALF_LENGTH, WELL_INNER_Y]],
            _arc(tail_cx, TAIL_RADIUS, t_tail, np.pi),
        ]
    )
    lower = upper[-2:0:-1] * [1.0, -1.0]  # mirror, without the two tips already in `upper`
    points = np.vstack([upper, lower])
    points[np.abs(points) < 1e-12] = 0.0
    return points


def _is_convex(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> bool:
    return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]) > 1e-12


def _inside(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> bool:
    """True if p lies inside or on triangle abc (counter-clockwise)."""
    d = [
        (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0]),
        (c[0] - b[0]) * (p[1] - b[1]) - (c[1] - b[1]) * (p[0] - b[0]),
        (a[0] - c[0]) * (p[1] - c[1]) - (a[1] - c[1]) * (p[0] - c[0]),
    ]
    return min(d) >= -1e-12


def triangulate(points: np.ndarray) -> np.ndarray:
    """Ear-clipping triangulation of a simple counter-clockwise polygon, (n - 2, 3) indices."""
    remaining = list(range(len(points)))
    triangles = []
    while len(remaining) > 3:
        for k in range(len(remaining)):
            i, j, l = remaining[k - 1], remaining[k], remaining[(k + 1) % len(remaining)]
            a, b, c = points[i], points[j], points[l]
            if not _is_convex(a, b, c):
                continue
            if any(_inside(points[m], a, b, c) for m in remaining if m not in (i, j, l)):
                continue
            triangles.append((i, j, l))
            remaining.pop(k)
            break
        else:
            raise ValueError("outline is not a simple counter-clockwise polygon")
    triangles.append(tuple(remaining))
    return np.array(triangles, dtype=np.int64)


def chassis_mesh() -> trimesh.Trimesh:
    """The chassis as a closed triangle mesh, metres, robot frame."""
    points = outline()
    mesh = trimesh.creation.extrude_triangulation(points, triangulate(points), TOP_Z - BOTTOM_Z)
    mesh.apply_translation([0.0, 0.0, BOTTOM_Z])
    if not (mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0):
        raise RuntimeError("chassis mesh is not a closed, outward-facing solid")
    return mesh


def sweep_radius(mesh: trimesh.Trimesh) -> float:
    """Largest horizontal distance of the mesh from the axle midpoint, m: the radius of the disc
    the chassis sweeps when the robot turns in place."""
    return float(np.max(np.hypot(mesh.vertices[:, 0], mesh.vertices[:, 1])))


def write_chassis(path: str | os.PathLike = DEFAULT_OUT) -> Path:
    """Write the chassis as binary STL to ``path`` (atomically) and return the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    data = trimesh.exchange.stl.export_stl(chassis_mesh())
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    os.chmod(tmp, 0o644)
    os.replace(tmp, path)
    return path


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-o", "--out", default=str(DEFAULT_OUT), help="output STL path")
    args = parser.parse_args(argv)
    path = write_chassis(args.out)
    mesh = chassis_mesh()
    lo, hi = mesh.bounds
    print(
        f"wrote {path}: {len(mesh.faces)} faces, {hi[0] - lo[0]:.3f} x {hi[1] - lo[1]:.3f} x "
        f"{hi[2] - lo[2]:.3f} m, volume {mesh.volume * 1e3:.2f} L, sweep radius {sweep_radius(mesh):.4f} m"
    )


if __name__ == "__main__":
    main()
