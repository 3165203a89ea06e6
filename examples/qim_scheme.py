"""A worked plugin: a watermarking scheme of your own, registered by name and benchmarked beside
meshmark's (``meshmark run examples/compare-plugin.yaml``).

``qim`` is quantisation index modulation of the vertex norms: in the paper's canonical frame
each ``r`` is moved to the nearest point of a grid of step ``Δ = step · mean(r)``, shifted by a
dither that the key draws for each band of θ (1° wide).  Detection scores the mean of
``cos(2π (r − dither)/Δ)``: near 1 on a mesh marked with the key, near 0 otherwise (another
key's dithers differ band by band).  Blind, and immune to the host's own shape (the grid
removes it), it survives similarity transforms and reordering, and noise well below ``Δ``;
decimation and smoothing remove it.

A scheme subclasses :class:`meshmark.Scheme` and implements ``embed``, ``prepare`` (the per-mesh
work, once) and ``ratios_by_orientation`` (a score per key and axis sign, vectorised over keys);
the calibrated detection, the sweeps, the tables and the figures then come with it.
"""

from __future__ import annotations

import math

import numpy as np

from meshmark import Mesh, Scheme
from meshmark.frame import canonical_frame
from meshmark.keys import key_streams
from meshmark.params import Param
from meshmark.schemes import register_scheme
from meshmark.schemes.common import make_report


@register_scheme("qim")
class QimScheme(Scheme):
    """Quantisation index modulation of the vertex norms (an example plugin).

    Parameters
    ----------
    step : float
        Grid step relative to the mean vertex norm.

    Examples
    --------
    >>> from meshmark import data
    >>> scheme = QimScheme()
    >>> marked, report = scheme.embed(data.load("bunny-small"), "qim-example-key-1")
    >>> scores = scheme.ratios(scheme.prepare(marked), ["qim-example-key-1", "another-key-2"])
    >>> bool(scores[0] > 0.9 > 0.2 > abs(scores[1]))
    True
    """

    higher_is_marked = True

    #: the parameters, checked by ``check_params`` and listed by ``meshmark schemes qim``
    PARAMETERS = (
        Param("step", "float", 1e-4, "grid step relative to the mean vertex norm", low=0, high=0.1,
              open_low=True, open_high=True),
    )
    SURVIVES = "similarity transforms, reordering, noise well below the grid step"
    COSTS = "a displacement of about a quarter of the grid step per vertex"

    def __init__(self, **params) -> None:
        self._params = self.check_params(params)

    #: bands of θ, each with its own dither
    BANDS = 180

    def dithers(self, key) -> np.ndarray:
        """The key's grid offset of each band, a share of the step in [0, 1)."""
        return key_streams(self.name, key)[0].uniform(self.BANDS)

    def _norms(self, mesh: Mesh):
        frame = canonical_frame(mesh.vertices, mesh.faces, name=mesh.name)
        r, theta = frame.polar(mesh.vertices)
        band = np.minimum((theta / math.pi * self.BANDS).astype(int), self.BANDS - 1)
        return frame, r, band, self._params["step"] * float(np.mean(r))

    def embed(self, mesh: Mesh, key):
        frame, r, band, delta = self._norms(mesh)
        offset = self.dithers(key)[band] * delta
        target = delta * np.round((r - offset) / delta) + offset  # the nearest grid point
        marked = mesh.with_vertices(frame.centre + (mesh.vertices - frame.centre) * (target / r)[:, None])
        score = float(self.ratios(self.prepare(marked), [key])[0])
        report = make_report(self, mesh, marked, iterations=1, ratio=score, converged=True,
                             centre=frame.centre, details={})
        return marked, report

    def prepare(self, mesh: Mesh) -> tuple[np.ndarray, np.ndarray, float]:
        _, r, band, delta = self._norms(mesh)
        return r, band, delta

    def ratios_by_orientation(self, prepared, keys) -> np.ndarray:
        r, band, delta = prepared
        offsets = np.array([self.dithers(key) for key in keys]) * delta  # (keys, bands)
        out = np.empty((len(keys), 2))
        for o, bands in enumerate((band, self.BANDS - 1 - band)):  # the axis read as −z: θ → π − θ
            phase = 2.0 * math.pi * (r[None, :] - offsets[:, bands]) / delta
            out[:, o] = np.cos(phase).mean(axis=1)
        return out
