"""Element patches, quadrature and precomputed basis tables.

For every triangle of a control mesh this module gathers its Loop patch
(:func:`pshell.shell.subdivision.patch_order`), and for every valence present and
every quadrature point it tabulates the exact limit basis and its first and
second parametric derivatives once.  Evaluation of the limit surface at all
quadrature points is then one batched contraction.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from pshell.shell.mesh import NextCCW, valences
from pshell.shell.subdivision import limit_weight, patch_basis, patch_order

#: Symmetric quadrature rules on the reference triangle {v, w >= 0, v + w <= 1}
#: (weights sum to its area 1/2): name -> (points (q, 2), weights (q,)).
_A6, _B6 = 0.445948490915965, 0.091576213509771
_WA6, _WB6 = 0.223381589678011 / 2, 0.109951743655322 / 2
QUADRATURE = {
    1: (np.array([[1 / 3, 1 / 3]]), np.array([0.5])),
    3: (np.array([[1 / 6, 1 / 6], [2 / 3, 1 / 6], [1 / 6, 2 / 3]]), np.full(3, 1 / 6)),
    6: (np.array([[_A6, _A6], [1 - 2 * _A6, _A6], [_A6, 1 - 2 * _A6],
                  [_B6, _B6], [1 - 2 * _B6, _B6], [_B6, 1 - 2 * _B6]]),
        np.array([_WA6] * 3 + [_WB6] * 3)),
}


@dataclass(frozen=True)
class PatchTables:
    """Patches of a set of triangles and their basis tables.

    Attributes
    ----------
    patches : (ne, nmax) int32
        Control-point indices of each element's patch, padded with the first
        entry (padded columns have zero basis functions).
    size : (ne,) int32
        Number of control points ``N + 6`` of each patch.
    etype : (ne,) int32
        Row of ``basis`` used by each element.
    basis : (ntypes, nq, 6, nmax)
        Basis value, d/dv, d/dw, d2/dv2, d2/dw2, d2/dvdw at each quadrature point.
    weights : (nq,)
        Quadrature weights on the reference triangle (sum 1/2).
    valence_of_type : (ntypes,)
        Valence of the first patch vertex for each type.
    """

    patches: np.ndarray
    size: np.ndarray
    etype: np.ndarray
    basis: np.ndarray
    weights: np.ndarray
    valence_of_type: np.ndarray

    @property
    def n_elements(self) -> int:
        return int(self.patches.shape[0])

    def evaluate(self, x: np.ndarray) -> np.ndarray:
        """Limit surface and its derivatives at all quadrature points.

        Parameters
        ----------
        x : (npts, 3)
            Control point positions (indexed by ``patches``).

        Returns
        -------
        (ne, nq, 6, 3)
            Position, x_v, x_w, x_vv, x_ww, x_vw.
        """
        B = self.basis[self.etype]  # (ne, nq, 6, nmax)
        return np.einsum("eqdi,eik->eqdk", B, x[self.patches], optimize=True)

    def evaluation_matrix(self, n_points: int, deriv: int = 0) -> sp.csr_matrix:
        """Sparse matrix ``(ne * nq, n_points)`` evaluating row ``deriv`` of the basis."""
        B = self.basis[self.etype][:, :, deriv, :]  # (ne, nq, nmax)
        ne, nq, nmax = B.shape
        rows = np.repeat(np.arange(ne * nq), nmax)
        cols = np.repeat(self.patches, nq, axis=0).reshape(-1)
        return sp.csr_matrix((B.reshape(-1), (rows, cols)), shape=(ne * nq, n_points))


def build_patches(tris: np.ndarray, n_points: int, cells: np.ndarray | None = None,
                  quadrature: int = 3, nmax: int | None = None,
                  valence_list: list[int] | None = None) -> PatchTables:
    """Patches and basis tables for the triangles ``tris[cells]``.

    Each triangle is rotated (keeping its orientation) so that its
    extraordinary vertex, if any, comes first.  ``tris`` must contain the full
    one-ring of every vertex of the selected triangles.

    Parameters
    ----------
    tris, n_points
        Oriented (local) control mesh.
    cells
        Triangles to build patches for (default: all).
    quadrature
        Number of points of the symmetric rule (1, 3 or 6).
    nmax, valence_list
        Padding width and the valences to tabulate; pass the global values in
        parallel so that every rank uses identical tables.
    """
    if quadrature not in QUADRATURE:
        raise ValueError(f"quadrature must be one of {sorted(QUADRATURE)}")
    if cells is None:
        cells = np.arange(tris.shape[0])
    t = tris[cells]
    val = valences(tris, n_points)
    extra = val[t] != 6
    if (extra.sum(axis=1) > 1).any():
        raise ValueError("a triangle touches two extraordinary vertices; refine the mesh")
    shift = np.argmax(extra, axis=1)  # 0 if regular
    idx = (shift[:, None] + np.arange(3)[None, :]) % 3
    t = np.take_along_axis(t, idx, axis=1)
    v0val = val[t[:, 0]]
    if valence_list is None:
        valence_list = sorted(set(v0val.tolist()) | {6})
    if nmax is None:
        nmax = max(valence_list) + 6
    nxt = NextCCW(tris, n_points)
    patches = np.zeros((t.shape[0], nmax), dtype=np.int32)
    etype = np.zeros(t.shape[0], dtype=np.int32)
    for k, nval in enumerate(valence_list):
        sel = np.nonzero(v0val == nval)[0]
        etype[sel] = k
        if sel.size:
            pat = patch_order(nxt, t[sel, 0], t[sel, 1], t[sel, 2], nval)
            patches[sel, : nval + 6] = pat
            patches[sel, nval + 6:] = pat[:, :1]
    pts, wts = QUADRATURE[quadrature]
    basis = np.zeros((len(valence_list), len(wts), 6, nmax))
    for k, nval in enumerate(valence_list):
        for q, (v, w) in enumerate(pts):
            basis[k, q, :, : nval + 6] = patch_basis(nval, float(v), float(w))
    size = (np.asarray(valence_list)[etype] + 6).astype(np.int32)
    return PatchTables(patches, size, etype, basis, wts.copy(), np.asarray(valence_list))


def limit_matrix(tris: np.ndarray, n_points: int) -> sp.csr_matrix:
    """Sparse limit-position operator: limit points = ``L @ control points``.

    Row ``v``: ``1 - N chi(N)`` on the diagonal, ``chi(N)`` on each neighbour.
    """
    a = tris.reshape(-1)
    b = np.roll(tris, -1, axis=1).reshape(-1)
    val = valences(tris, n_points)
    chi = np.array([limit_weight(k) if k >= 3 else 0.0 for k in range(int(val.max(initial=0)) + 1)])
    rows = np.concatenate([np.arange(n_points), a])
    cols = np.concatenate([np.arange(n_points), b])
    data = np.concatenate([1.0 - val * chi[val], chi[val[a]]])
    return sp.csr_matrix((data, (rows, cols)), shape=(n_points, n_points))
