"""The compatibility distance of NEAT, Eq. (1) of Whiteson and Stone 2006.

``delta = c1 * E / N + c2 * D / N + c3 * W``: ``E`` excess genes (innovation numbers
beyond the other genome's largest), ``D`` disjoint genes (the other non-matching
genes), ``W`` the mean absolute weight difference of matching genes (0 when none
match), ``N`` the number of genes of the larger genome (Stanley and Miikkulainen 2002,
Eq. 1). Every connection gene counts, enabled or not, as in Stanley's
implementation; node biases do not (Eq. 1 counts connection genes).

:func:`compatibility_distance` is the readable pairwise form; :func:`distance_matrix`
computes many pairs at once on a dense genes-by-innovation table, which is what
speciation and the searcher's ``distance_matrix`` use.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from evalloc.searchers.neat.config import NEATConfig
from evalloc.searchers.neat.genome import Genome


def compatibility_distance(a: Genome, b: Genome, config: NEATConfig) -> float:
    """Eq. (1) for two genomes.

    Args:
        a, b: the genomes.
        config: supplies c1, c2, c3.

    Returns:
        The distance, >= 0; 0 for identical gene sets with equal weights.
    """
    _, ia, ib = np.intersect1d(a.innovation, b.innovation, assume_unique=True, return_indices=True)
    n_match = ia.shape[0]
    excess = int(np.count_nonzero(a.innovation > b.innovation[-1])) + int(
        np.count_nonzero(b.innovation > a.innovation[-1])
    )
    disjoint = a.n_genes + b.n_genes - 2 * n_match - excess
    n = max(a.n_genes, b.n_genes)
    w = float(np.abs(a.weight[ia] - b.weight[ib]).mean()) if n_match else 0.0
    return (  # Eq. (1)
        config.excess_coefficient * excess / n
        + config.disjoint_coefficient * disjoint / n
        + config.weight_coefficient * w
    )


def distance_matrix(
    rows: Sequence[Genome], cols: Sequence[Genome] | None, config: NEATConfig
) -> np.ndarray:
    """Eq. (1) between every genome of ``rows`` and every genome of ``cols``.

    Args:
        rows: genomes, one per row.
        cols: genomes, one per column; ``None`` for ``rows`` itself (a symmetric matrix).
        config: supplies c1, c2, c3.

    Returns:
        (len(rows), len(cols)) float64, equal to :func:`compatibility_distance` per pair.
    """
    symmetric = cols is None
    everyone = list(rows) if cols is None else [*rows, *cols]
    table = _GeneTable(everyone)
    r = np.arange(len(rows))
    c = r if symmetric else np.arange(len(rows), len(everyone))
    n_match = table.present[r].astype(np.float64) @ table.present[c].T.astype(np.float64)
    w_sum = np.empty((r.shape[0], c.shape[0]))
    present_c, weight_c = table.present[c], table.weight[c]
    for k, i in enumerate(r):
        both = present_c & table.present[i]
        w_sum[k] = np.where(both, np.abs(weight_c - table.weight[i]), 0.0).sum(axis=1)
    n_r, n_c = table.n_genes[r][:, None], table.n_genes[c][None, :]
    # Genes of one genome beyond the other's last innovation, via running gene counts.
    excess = (n_r - table.genes_up_to[r[:, None], table.last[c][None, :]]) + (
        n_c - table.genes_up_to[c[None, :], table.last[r][:, None]]
    )
    disjoint = n_r + n_c - 2 * n_match - excess
    n = np.maximum(n_r, n_c)
    w = np.divide(w_sum, n_match, out=np.zeros_like(w_sum), where=n_match > 0)
    return (  # Eq. (1)
        config.excess_coefficient * excess / n
        + config.disjoint_coefficient * disjoint / n
        + config.weight_coefficient * w
    )


class _GeneTable:
    """Genomes as a dense table over the innovation numbers any of them holds."""

    def __init__(self, genomes: Sequence[Genome]) -> None:
        innovations = np.unique(np.concatenate([g.innovation for g in genomes]))
        self.present = np.zeros((len(genomes), innovations.shape[0]), dtype=bool)
        self.weight = np.zeros((len(genomes), innovations.shape[0]))
        self.last = np.empty(len(genomes), dtype=np.int64)  # column of the last innovation
        for k, g in enumerate(genomes):
            columns = np.searchsorted(innovations, g.innovation)
            self.present[k, columns] = True
            self.weight[k, columns] = g.weight
            self.last[k] = columns[-1]
        self.n_genes = self.present.sum(axis=1)
        self.genes_up_to = np.cumsum(self.present, axis=1)  # genes at columns <= c
