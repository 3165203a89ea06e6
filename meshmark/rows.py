"""Row-wise arithmetic on ``(n, 3)`` point arrays, taken column by column.

Broadcasting a 3-vector over the rows of an ``(n, 3)`` array, or ``np.einsum("ij,ij->i")``,
runs numpy's inner loop three elements at a time; the column-wise forms below give the same
bits faster, and SPOA's embedding takes several of them per round.
"""

from __future__ import annotations

import numpy as np


def offsets(points: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """``points − origin`` for ``(n, 3)`` points and a 3-vector, as a new float64 array.

    Examples
    --------
    >>> import numpy as np
    >>> offsets(np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]), np.array([1.0, 1.0, 1.0]))
    array([[0., 1., 2.],
           [3., 4., 5.]])
    """
    out = np.empty(points.shape)
    for k in range(points.shape[1]):
        np.subtract(points[:, k], origin[k], out=out[:, k])
    return out


def norms(vectors: np.ndarray) -> np.ndarray:
    """Euclidean length of each row of an ``(n, 3)`` array.

    Summed as ``np.einsum("ij,ij->i", v, v)`` sums three columns, ``(x² + z²) + y²``, so
    that the lengths are the same bits as the einsum form used before (and by the compiled
    kernels).

    Examples
    --------
    >>> import numpy as np
    >>> norms(np.array([[3.0, 0.0, 4.0], [0.0, 2.0, 0.0]]))
    array([5., 2.])
    """
    squares = vectors * vectors
    total = squares[:, 0] + squares[:, 2]
    total += squares[:, 1]
    return np.sqrt(total, out=total)
