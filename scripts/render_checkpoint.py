"""Render the shapes saved so far in a collapse checkpoint (PNG, two views), for a
run still going: ``python scripts/render_checkpoint.py CKPT.npz LEVEL SLENDERNESS``.

The reference limit surface is rebuilt from the mesh level (serial); the colour is
the radial displacement in units of h.  Writes ``<ckpt stem>_dV<value>.png``.
"""

from __future__ import annotations

import os
import sys

import numpy as np
import petsc4py


def main() -> None:
    petsc4py.init(sys.argv[:1])
    from petsc4py import PETSc

    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    from pshell.options import ImperfectionOptions, MeshOptions, ShellOptions
    from pshell.plots.shapes import render_shape
    from pshell.shell.model import build_model, limit_points

    path, level, rh = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
    model = build_model(ShellOptions(slenderness=rh, poisson_rule="volume"),
                        MeshOptions(level=level), ImperfectionOptions(), PETSc.COMM_SELF)
    X = limit_points(model, np.zeros_like(model.local.points))[:, 0]
    tris = model.global_mesh.triangles
    stem = path[:-len(".ckpt.npz")] if path.endswith(".ckpt.npz") else path
    with np.load(path) as z:
        for key in (k for k in z.files if k.startswith("shape_")):
            disp = z[key]
            radial = np.einsum("ij,ij->i", disp, X / np.linalg.norm(X, axis=1)[:, None])
            label = key[len("shape_"):]
            render_shape(X + disp, tris, radial * rh, f"{stem}_dV{label}.png",
                         title=f"R/h = {rh:g}, level {level}, dV/V0 = {label}")
            print(f"{stem}_dV{label}.png")


if __name__ == "__main__":
    main()
