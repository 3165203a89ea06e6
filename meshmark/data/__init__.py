"""Meshes shipped with meshmark, loadable by name.

>>> from meshmark import data
>>> sorted(data.names())[:3]
['bunny', 'bunny-small', 'dino']
>>> mesh = data.load("bunny-small")
>>> mesh.n_vertices
3485

Sources and licences are in ``ATTRIBUTION.md`` beside this file (and returned by
:func:`attribution`).  The Stanford scans are for research use: credit the Stanford
Computer Graphics Laboratory; no commercial use without permission.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from ..errors import ConfigError

#: shipped name -> (file, one-line attribution)
SHIPPED: dict[str, tuple[str, str]] = {
    "bunny": (
        "vhacd_bunny.off",
        "Stanford Bunny (bun_zipper, 34,834 v / 69,451 f, the paper's Fig. 3); "
        "Stanford 3D Scanning Repository, research use, credit Stanford Computer Graphics Lab",
    ),
    "bunny-small": (
        "igl_bunny.off",
        "Stanford Bunny decimated to 3,485 v (libigl tutorial data); Stanford 3D Scanning "
        "Repository, research use, credit Stanford Computer Graphics Lab",
    ),
    "foot": (
        "vhacd_foot.off",
        "Foot, 10,010 v (v-hacd test data; origin not stated; not the paper's 25,845-v Foot)",
    ),
    "dino": (
        "vhacd_dino.off",
        "Dino, 23,980 v (v-hacd test data; origin not stated; not the paper's 5,497-v Dino)",
    ),
    "dino-5497": (
        "vhacd_dino-5497.off",
        "Dino decimated to the paper's 5,497 v (10,994 f) by meshmark's own decimator "
        "(experiments.paper.build_paper_dino); source as 'dino'",
    ),
    "horse": (
        "vhacd_horse.off",
        "Horse, 19,851 v closed (v-hacd test data; origin not stated)",
    ),
    "spot": ("ajc_spot.obj", "Spot, 2,930 v closed; public domain, Keenan Crane"),
    "sphere": ("oded_sphere.obj", "Icosphere, 642 v; CC BY 4.0, Oded Stein"),
}


def names() -> list[str]:
    """Names of the shipped meshes."""
    return list(SHIPPED)


def path(name: str) -> Path:
    """Filesystem path of a shipped mesh.

    Raises
    ------
    ConfigError
        If ``name`` is not a shipped mesh.
    """
    if name not in SHIPPED:
        raise ConfigError(
            f"unknown shipped mesh {name!r}; choose one of {', '.join(SHIPPED)} (meshmark.load reads a file)"
        )
    return Path(str(resources.files(__package__) / "meshes" / SHIPPED[name][0]))


def attribution(name: str) -> str:
    """One-line source and licence of a shipped mesh."""
    path(name)
    return SHIPPED[name][1]


def load(name: str, **kwargs):
    """Load a shipped mesh by name (keyword arguments go to :func:`meshmark.io.load`)."""
    from ..io import load as load_file

    mesh = load_file(path(name), **kwargs)
    return mesh
