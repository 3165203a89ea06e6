"""``spoa-robust``: SPOA whose statistics belong to the surface, not to its sampling (beyond the
paper).

The paper's ``spoa`` is left exactly as Sec. 3 describes it.  This scheme changes the steps that
measurements under quadric decimation showed to matter (``docs/robust.md`` has the record):

* the frame: area-weighted surface moments (``frame="area"``) instead of the vertex mean and
  covariance, so that decimation, which changes the vertex density but hardly the surface,
  leaves the axis in place (Sec. 5 suggests a frame of the solid);
* the embedding: the whole labelled side of each interval's ``d_r`` is shrunk in one sparse
  linear solve (``embedding="scale"``) instead of cutting its tail, at the paper-faithful
  ``spoa``'s SNR;
* shorter intervals and a lower detection threshold, and detection statistics that read every
  threshold (``statistic``);
* a resolution-independent operator (``operator="cotan"``, :mod:`meshmark.operators.cotan`, by
  default), with corrections against the marked mesh's own reading (``refresh``).

Every :class:`~meshmark.schemes.spoa.SPOA` parameter is accepted.
"""

from __future__ import annotations

import math
import weakref
from dataclasses import replace
from typing import Any

import numpy as np

from ..errors import ConfigError, InsufficientVerticesError
from ..keys import KeyLike
from ..mesh import Mesh
from ..operators import build_operator
from ..params import DEPENDS, Param, show
from .base import EmbedReport, register_scheme
from .common import FRAME, MIN_EIGENGAP, make_report, radial_move
from .spoa import SPOA
from .spoa_tails import SpoaPrepared

#: ``scale``: shrink the whole labelled side; ``cut``: the paper's G1/G2 (move the tail into (0, bσ))
EMBEDDINGS = ("scale", "cut")

#: what detection scores: ``tail``, the paper's ``D_w`` (eq 26–27); ``tail-mean``, the mean of
#: ``D_w`` over several thresholds ``b``; ``tail-contrast``, the same less the opposite tails'
#: shares (both beyond the paper)
STATISTICS = ("tail", "tail-mean", "tail-contrast")

#: the statistics that average over ``thresholds``
MULTI_THRESHOLD = ("tail-mean", "tail-contrast")

#: ``statistic="tail-mean"`` or ``"tail-contrast"``: the thresholds ``b`` averaged, by default
DEFAULT_THRESHOLDS = (0.2, 0.3, 0.4, 0.5)


#: ``snr_db`` values that match the paper's ``spoa``: per key, or once per mesh
SNR_MATCHES = ("spoa", "spoa-mesh")

#: ``snr_db="spoa-mesh"``: reference keys whose mean faithful SNR sets one amount of marking per mesh
MESH_SNR_KEYS = 32

#: ``snr_margin_db="auto"``: the margin in standard errors of the reference keys' mean SNR difference
AUTO_MARGIN_ERRORS = 2.0

#: mesh -> {scheme parameters: (amount, target)}: a sweep makes a scheme per task but loads each
#: mesh once per process, so the calibration is kept with the mesh
_MESH_AMOUNTS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()

#: parameters that only detection reads when the embedding is ``scale``: the calibration's cache
#: key leaves them out, so that settings which differ only in them share one calibration
_DETECTION_ONLY = ("b", "statistic", "thresholds", "whiten")

#: defaults per embedding: ``scale`` at its measured best, ``cut`` at the paper's values
DEFAULTS = {
    "scale": {"t_deg": 0.5, "eps_deg": 0.5, "b": 0.3, "operator": "cotan", "snr_db": "spoa",
              "statistic": "tail-contrast", "refresh": 10},
    "cut": {"t_deg": 1.4, "eps_deg": 0.7, "b": 0.6, "operator": "mean", "snr_db": None, "statistic": "tail",
            "refresh": 0},
}

#: ``thresholds`` by default, per statistic (one threshold reads ``tail-contrast`` as well as four)
STATISTIC_THRESHOLDS = {"tail-mean": DEFAULT_THRESHOLDS, "tail-contrast": (0.4,)}


def _energy_along(before: np.ndarray, step: np.ndarray) -> tuple[float, float, float]:
    """``(a, b, c)`` with ``|before + x·step|² = a x² + b x + c``: the displacement energy (eq 30's
    denominator) a share ``x`` of a correction ``step`` reaches from the displacement ``before``."""
    return float(np.sum(step * step)), 2.0 * float(np.sum(before * step)), float(np.sum(before * before))


def _share_within(before: np.ndarray, step: np.ndarray, budget: float) -> tuple[bool, float]:
    """Whether all of ``step`` fits the displacement budget (``|before + step|² ≤ budget``), and
    else the largest share ``x`` in [0, 1] with ``|before + x·step|² = budget``."""
    a, b, c = _energy_along(before, step)
    if c + b + a <= budget:
        return True, 1.0
    share = 0.0
    if c < budget:
        share = (-b + math.sqrt(max(b * b - 4.0 * a * (c - budget), 0.0))) / (2.0 * a)
    return False, min(max(share, 0.0), 1.0)


def _solve_side(op, side: np.ndarray, change: np.ndarray, name: str) -> np.ndarray:
    """``Δr`` on ``side`` that changes the side's ``d_r`` by ``change``, neighbours' moves
    included: ``(I − W)_SS Δr = change`` (a sparse solve; by GMRES with ``op.apply_linear``
    for an operator without a sparse ``W``, such as ``heat``)."""
    import scipy.sparse as sp
    from scipy.sparse.linalg import LinearOperator, gmres, spsolve

    if hasattr(op, "solve_side"):  # the operator knows its own system (cotan: symmetric)
        return op.solve_side(side, change)
    if op.radial_weights_t is not None:
        W = op.radial_weights_t.T.tocsr()
        return spsolve((sp.identity(side.size, format="csr") - W[side][:, side]).tocsc(), change)
    n = op.valid.size

    def matvec(x: np.ndarray) -> np.ndarray:
        full = np.zeros(n)
        full[side] = x
        return x - op.apply_linear(full)[side]

    system = LinearOperator((side.size, side.size), matvec=matvec, dtype=np.float64)
    solution, info = gmres(system, change, rtol=1e-10, atol=0.0, restart=60, maxiter=50)
    if info != 0:
        raise InsufficientVerticesError(
            f"{name}: the scale embedding's solve did not converge with operator {op.name!r} "
            f"(GMRES info {info}); use a larger operator scale or the mean operator"
        )
    return solution


@register_scheme("spoa-robust")
class SpoaRobust(SPOA):
    """SPOA with an area-weighted frame and a smooth embedding (beyond the paper, docs/robust.md).

    :meth:`verify` (every ``meshmark.embed`` and ``meshmark embed``) refuses a mark that it finds
    below z = :attr:`WEAK_SCORE` against its reference keys, unless ``allow_weak``.

    Parameters
    ----------
    frame : {"area", "vertex", "volume"}
        Default ``"area"``.
    embedding : {"scale", "cut"}
        ``"scale"`` (default, beyond the paper) shrinks the whole labelled side of each
        interval's ``d_r`` distribution (``d_r > 0`` for ``w = +1``, ``d_r < 0`` for
        ``w = −1``) by the factor ``1 − strength`` instead of cutting its tail: the change is
        spread over every vertex of that side, in one linear solve of
        ``(I − W)_SS Δr_S = −strength · d_r,S`` (so that the new ``d_r`` of every vertex of
        the side is exactly ``(1 − strength)·d_r``, neighbours' moves included).  Needs a
        linear operator (``cotan``, ``mean``, ``knn``, ``heat``).  ``"cut"`` is the paper's
        rule (G1/G2).
    t_deg, eps_deg, b : float
        As in :class:`~meshmark.schemes.spoa.SPOA`.  Defaults: ``t_deg = 0.5``,
        ``eps_deg = 0.5``, ``b = 0.3`` with ``"scale"`` (measured best, ``docs/robust.md``;
        with scaling ``b`` is only the threshold of ``statistic="tail"``), the paper's 1.4,
        0.7 and 0.6 with ``"cut"``.
    operator : str
        As in :class:`~meshmark.schemes.spoa.SPOA`.  Default ``"cotan"`` with ``"scale"``
        (:mod:`meshmark.operators.cotan`: ``d_r`` as the surface Laplacian of ``r``, which a
        decimated mesh measures alike), the paper's ring-1 ``"mean"`` with ``"cut"``.
    strength : float in (0, 1]
        ``"scale"`` only: the share of each ``d_r`` removed (1 flattens the side); used when
        ``snr_db`` is None, and then the default for ``snr_db`` (if ``strength`` is given).
        A side is at most flattened: a mesh whose flattening costs less than the ``snr_db``
        target keeps the rest of its budget.
    snr_db : float, "spoa", "spoa-mesh" or None
        ``"scale"`` only: choose ``strength`` so that the watermark's SNR (eq 30) is this
        (displacement is linear in ``strength``, so this is exact; strength is capped at 1).
        ``"spoa"`` (the default unless ``strength`` is given): the SNR that the paper's
        ``spoa`` with its defaults (t = 1.4°, b = 0.6, ring-1 mean, vertex frame, tail cut)
        reaches on this mesh with this key, so that the distortion is matched by
        construction (one extra embedding).  ``"spoa-mesh"`` (beyond the paper): match the
        faithful scheme's SNR on average over keys instead of key by key.  One amount of
        marking is chosen per mesh: the strength up to 1, then corrections (``refresh``), the
        last in part.  It is the amount whose mean SNR (in dB) over :data:`MESH_SNR_KEYS`
        reference keys equals the faithful scheme's mean SNR over the same keys, computed once
        per mesh and embedding setting (settings that differ only in what detection reads,
        ``b``, ``statistic`` and ``thresholds``, share it).  Every key is then marked by the
        same amount, at its own cost in SNR.  With ``"spoa"`` the share of the corrections that
        a key's budget allows differs from key to key, and so does its detection ratio.
        None: use ``strength``.
    snr_margin_db : float or "auto"
        ``snr_db="spoa-mesh"`` only (beyond the paper): aim the reference keys' mean SNR this
        many dB above the faithful scheme's (0, the default: equal).  Matched on 32 keys, the
        mean of other keys lands within the estimate's error of the faithful mean, on either
        side.  ``"auto"``: :data:`AUTO_MARGIN_ERRORS` standard errors of the reference keys'
        mean SNR difference to the faithful scheme (at the amount without margin), so that
        the mean of other keys is no lower with about 98 % confidence.
    statistic : {"tail", "tail-mean", "tail-contrast"}
        What detection scores; ``"tail-contrast"`` with ``"scale"``, ``"tail"`` with ``"cut"``
        by default.  ``"tail"``: the paper's ``D_w``, the mean tail
        share beyond ``b·σ`` (eq 26–27; lower = more marked).  ``"tail-mean"`` (beyond the
        paper): the mean of ``D_w`` over the thresholds ``b`` in ``thresholds`` (lower = more
        marked).  The scale embedding shrinks the whole labelled side, so the shares beyond
        every threshold fall; their mean weighs each vertex by how far past ``σ`` it lies
        instead of one cut at ``b``.  ``b`` itself takes no part in detection then.
        ``"tail-contrast"`` (beyond the paper): as ``"tail-mean"``, less the same mean of the
        opposite tails' shares: the members of the unlabelled side beyond ``b`` times the
        labelled side's deviation (``d_r < −bσ_r`` where eq 26 counts ``d_r > bσ_l``, and the
        reverse), over the intervals whose sides both have a deviation (lower = more marked).
        The scale embedding shrinks the labelled side's deviation, so the opposite tail grows
        as the labelled one shrinks: one change read twice, while much of the roughness that
        moves both tails of an interval alike cancels.
    thresholds : sequence of float
        ``statistic="tail-mean"`` or ``"tail-contrast"`` only: the values of ``b`` averaged,
        each in (0, 10]; default :data:`DEFAULT_THRESHOLDS` with ``"tail-mean"``, 0.4 alone
        with ``"tail-contrast"``.
    refresh : int, 0..10
        ``"scale"`` only (beyond the paper): after shrinking the labelled sides against the
        original's operator, correct them up to this many times against the operator and
        frame of the mesh so marked, towards the same goal (``(1 − strength)·d_r`` of the
        original), stopping where the ``snr_db`` target is spent (the last correction in
        part; the report counts the corrections made).  For operators whose weights move
        with the vertices (``cotan`` and ``heat``: cotangent weights and areas), which a marked
        mesh otherwise reads with other weights than the embedding used.  Default 10 with
        ``"scale"``, 0 with ``"cut"``; 0 suits the ring-1 mean, whose weights are counts.
    **params
        Every other :class:`~meshmark.schemes.spoa.SPOA` parameter.

    Examples
    --------
    >>> from meshmark import data
    >>> scheme = SpoaRobust()
    >>> scheme.params["embedding"], scheme.params["t_deg"], scheme.params["snr_db"]
    ('scale', 0.5, 'spoa')
    >>> marked, report = SpoaRobust(snr_db=50.0).embed(data.load("bunny-small"), "k-0123456789")
    >>> round(report.snr_db, 6)
    50.0
    >>> SpoaRobust(embedding="cut").params["t_deg"]
    1.4
    """

    PARAMETERS = (
        replace(SPOA.PARAMETERS[0], default=DEPENDS, default_text="0.5 with embedding=scale, 1.4 with cut"),
        replace(SPOA.PARAMETERS[1], default=DEPENDS, default_text="0.3 with embedding=scale, 0.6 with cut",
                meaning="tail threshold b·σ: what statistic=tail counts (eq 26), and with embedding=cut what "
                "is moved (eq 17-20)"),
        replace(SPOA.PARAMETERS[2], default=DEPENDS, default_text="0.5 with embedding=scale, 0.7 with cut"),
        replace(SPOA.PARAMETERS[3], default=DEPENDS,
                default_text="cotan with embedding=scale, mean with cut"),
        *SPOA.PARAMETERS[4:8],
        replace(FRAME, default="area"),
        MIN_EIGENGAP,
        Param("embedding", "str", "scale", "scale: shrink the whole labelled side of each interval's d_r in "
              "one linear solve; cut: the paper's G1/G2", choices=EMBEDDINGS),
        Param("strength", "float", 0.75, "scale only: the share of each d_r removed (1 flattens the side); "
              "used when snr_db is none", low=0, high=1, open_low=True),
        Param("snr_db", "float", DEPENDS, "scale only: the SNR (eq 30) the strength is chosen for; spoa: "
              "the paper's spoa's SNR on this mesh with this key; spoa-mesh: its mean over keys; none: use "
              "strength",
              unit="dB", low=0, high=400, open_low=True, also=(None, *SNR_MATCHES),
              default_text="'spoa' (none when strength is given)"),
        Param("statistic", "str", DEPENDS, "what detection scores: tail (the paper's D_w, eq 26-27), "
              "tail-mean (its mean over thresholds), tail-contrast (less the opposite tails)",
              choices=STATISTICS, default_text="tail-contrast with embedding=scale, tail with cut"),
        Param("thresholds", "floats", DEPENDS, "statistic tail-mean or tail-contrast only: the values of b "
              "averaged", low=0, high=10, open_low=True,
              default_text=",".join(f"{b:g}" for b in DEFAULT_THRESHOLDS)
              + " with tail-mean, 0.4 with tail-contrast"),
        Param("refresh", "int", DEPENDS, "scale only: corrections against the marked mesh's own operator and "
              "frame (for cotan and heat, whose weights move with the vertices)", low=0, high=10,
              default_text="10 with embedding=scale, 0 with cut"),
        Param("whiten", "float", 0.0, "detection only (embedding=scale, operator=cotan): divide each "
              "vertex's d_r by this power of its noise gain, the spread that noise in r gives it, before "
              "counting: 0 reads d_r as it is, 1 in units of that spread; the same marks either way",
              low=0, high=1),
        Param("snr_margin_db", "float", 0.0, "snr_db=spoa-mesh only: aim the reference keys' mean SNR this "
              "many dB above the paper's spoa; auto: two standard errors", unit="dB", low=0, high=10,
              also=("auto",)),
    )
    SURVIVES = ("similarity, reordering, lossless and float32 files, decimation to 70 % (quadric edge "
                "collapse) on the four shipped meshes, light noise and quantisation less well than spoa; "
                "not cropping")
    COSTS = ("the paper's spoa's SNR on the same mesh and key; an embedding about 8x spoa's time "
             "(0.15-0.2 s on the Bunny)")
    STRONGER = ("a lower snr_db or a strength nearer 1 makes it stronger; on a mesh of a few thousand "
                "vertices spoa gives the stronger mark")
    #: a mark found below this z-score (against the reference keys) is refused as weak: on the
    #: held-out meshes of docs/robust.md the marks that reach it stay below the paper's 1e-9
    WEAK_SCORE = 15.0
    WEAK_REASON = "weaker marks tell keys apart less surely than the paper's 1e-9 without attack"
    #: below this many vertices the default separates keys less well than ``spoa`` without attack
    #: (docs/robust.md, held-out meshes): the embedding's report says so
    SMALL_MESH_VERTICES = 20_000

    def __init__(self, **params: Any) -> None:
        p = self.check_params(params)
        embedding = p["embedding"]
        defaults = DEFAULTS[embedding]
        for name in ("t_deg", "eps_deg", "b", "operator", "statistic", "refresh"):
            p.setdefault(name, defaults[name])
        statistic = p["statistic"]
        self._init_spoa(p)
        if "snr_db" in params:
            snr_db = p["snr_db"]
        else:
            snr_db = None if "strength" in params else defaults["snr_db"]
        for option, given in {"refresh": bool(p["refresh"]), "snr_db": snr_db is not None}.items():
            if embedding == "cut" and given:
                value = snr_db if option == "snr_db" else p[option]
                raise self.param_error(f"{option} applies only to embedding='scale', got {option} = "
                                       f"{show(value)} with embedding='cut'")
        self._params.update(
            embedding=embedding,
            strength=p["strength"],
            snr_db=snr_db,
            statistic=statistic,
            refresh=p["refresh"],
        )
        if statistic in MULTI_THRESHOLD:
            self._params["thresholds"] = p.get("thresholds", STATISTIC_THRESHOLDS[statistic])
        elif "thresholds" in params:
            raise self.param_error(f"thresholds applies only to statistic='tail-mean' or 'tail-contrast', "
                                   f"got thresholds = {show(p['thresholds'])} with statistic={statistic!r}")
        if "snr_margin_db" in params:
            self._set_margin(p["snr_margin_db"])
        if p["whiten"]:
            if embedding != "scale" or p["operator"] != "cotan":
                raise self.param_error(f"whiten applies only to embedding='scale' with operator='cotan', got "
                                       f"whiten = {show(p['whiten'])} with embedding={embedding!r}, "
                                       f"operator={p['operator']!r}")
            self._params["whiten"] = float(p["whiten"])  # only when set: other settings keep their parameters

    def _set_margin(self, margin) -> None:
        """Keep a checked ``snr_margin_db`` (only when not 0: settings without a margin keep their
        parameters, so stored results stay valid)."""
        if self._params["snr_db"] != "spoa-mesh":
            raise self.param_error(f"snr_margin_db applies only to snr_db='spoa-mesh', got snr_margin_db = "
                                   f"{show(margin)} with snr_db = {show(self._params['snr_db'])}")
        if margin != 0:
            self._params["snr_margin_db"] = margin

    DETECTION_FOLLOWS = {"thresholds": "statistic"}

    @property
    def unread_params(self) -> dict[str, str]:
        """``b`` where the embedding is ``scale`` and the statistic reads ``thresholds``."""
        statistic = self._params["statistic"]
        if self._params["embedding"] == "scale" and statistic in MULTI_THRESHOLD:
            return {"b": f"statistic {statistic!r} reads thresholds, not b"}
        return {}

    @property
    def detection_only_params(self) -> frozenset[str]:
        """With ``embedding="scale"``, ``b``, ``statistic`` and ``thresholds`` (the shrink does not
        read ``b``; the cut does)."""
        return frozenset(_DETECTION_ONLY) if self._params["embedding"] == "scale" else frozenset()

    @property
    def preparation(self) -> tuple:
        """``("whiten", power)`` when ``whiten`` is set: such a setting prepares a suspect mesh apart."""
        return ("whiten", self._params["whiten"]) if self._params.get("whiten") else ()

    def prepare(self, mesh: Mesh) -> SpoaPrepared:
        if not self._params.get("whiten"):
            return super().prepare(mesh)
        op = self._operator(mesh)
        # beyond the paper: each d_r over a power of the spread noise in r gives it, so that the
        # vertices whose weights amplify noise most do not set every interval's σ (docs/robust.md)
        return self._prepare_with(mesh, op, divisor=op.noise_gain ** self._params["whiten"])

    def ratios_by_orientation(self, prepared, keys) -> np.ndarray:
        if self._params["statistic"] == "tail":
            return super().ratios_by_orientation(prepared, keys)
        contrast = self._params["statistic"] == "tail-contrast"
        return self._tail_ratios(prepared, keys, self._params["thresholds"], contrast).mean(axis=0)

    def embed(self, mesh: Mesh, key: KeyLike) -> tuple[Mesh, EmbedReport]:
        if self._params["embedding"] == "cut":
            return super().embed(mesh, key)
        return self._embed_scaled(mesh, key)

    def _faithful_snr(self, mesh: Mesh, key: KeyLike) -> float:
        """SNR (eq 30) of the paper's ``spoa`` (its defaults) on this mesh with this key."""
        return float(SPOA().embed(mesh, key)[1].snr_db)

    def _flattening(self, V: np.ndarray, F: np.ndarray, op, starts: np.ndarray, w: np.ndarray, name: str,
                    solve: bool = True):
        """``Δr`` that makes ``d_r`` 0 on every labelled side (eq 16, neighbours' moves included;
        None unless ``solve``) and the vertices it moves; the side vertices, ``r``, the sides'
        ``d_r`` and the frame of the mesh ``(V, F)`` read with ``op``."""
        frame = self._frame(V, F, name)
        r, _, H, _, member = self._members(V, frame, op, starts, w)
        d = r - H  # eq 16
        inside = member >= 0
        labelled = w[np.where(inside, member, 0)] * d > 0
        side = np.flatnonzero(inside & labelled)  # the labelled side
        if side.size == 0:
            raise InsufficientVerticesError(f"{name}: no vertex lies in a labelled SPOA interval")
        moved, change = side, -d[side]
        full = _solve_side(op, moved, change, name) if solve else None
        return full, moved, side, r, d[side], frame

    def _stages(self, mesh: Mesh, op, starts: np.ndarray, w: np.ndarray, strength_for):
        """The marking in stages.  First the labelled sides shrunk by ``strength_for(full)``
        (``full``: the ``Δr`` that flattens them, the shrink at strength 1), then each of the
        ``refresh`` corrections: every labelled side of the marked mesh's own reading (its own
        operator and frame: heat's weights move with the vertices) moved towards the goal
        ``(1 − strength)·d_r`` of the original (for a vertex not on the side then, of its ``d_r``
        now).  Yields the vertices after each stage, with the strength, the vertices that the
        shrink moved and the original's frame."""
        p = self._params
        full, moved, side, r, d_side, frame = self._flattening(mesh.vertices, mesh.faces, op, starts, w,
                                                               mesh.name)
        strength = strength_for(full)
        V = mesh.vertices.copy()
        radial_move(V, moved, r[moved] + strength * full, frame.centre, frame)
        yield V, strength, moved, frame
        goal = np.full(V.shape[0], np.nan)
        goal[side] = (1.0 - strength) * d_side
        for _ in range(p["refresh"]):
            own = build_operator(p["operator"], V, mesh.faces, **p["operator_params"])
            _, _, now, r_now, d_now, frame_now = self._flattening(V, mesh.faces, own, starts, w, mesh.name,
                                                                  solve=False)
            wanted = np.where(np.isnan(goal[now]), (1.0 - strength) * d_now, goal[now])
            V = V.copy()
            radial_move(V, now, r_now[now] + _solve_side(own, now, wanted - d_now, mesh.name),
                        frame_now.centre, frame_now)
            yield V, strength, moved, frame

    def _marked_by_amount(self, mesh: Mesh, op, starts: np.ndarray, w: np.ndarray, amount: float):
        """``snr_db="spoa-mesh"``: the vertices marked by ``amount`` (the strength up to 1, the
        rest in corrections, the last in part); with the strength, the corrections made, the
        vertices the shrink moved and the original's frame."""
        stages = self._stages(mesh, op, starts, w, lambda full: min(amount, 1.0))
        V, strength, moved, frame = next(stages)
        extra, done = amount - strength, 0
        while done < extra:
            new = next(stages)[0]
            share = min(extra - done, 1.0)
            done += 1
            V = new if share == 1.0 else V + share * (new - V)
        return V, strength, done, moved, frame

    def _marked_by_budget(self, mesh: Mesh, op, key: KeyLike, starts: np.ndarray, w: np.ndarray):
        """The vertices marked at this key's own SNR target (``snr_db`` a number or ``"spoa"``) or
        at ``strength`` (``snr_db=None``): a correction that would overspend the target is applied
        only in part, and is the last.  With the strength, the corrections made, the vertices the
        shrink moved, the original's frame and the target."""
        p = self._params
        target = self._faithful_snr(mesh, key) if p["snr_db"] == "spoa" else p["snr_db"]
        signal = float(np.sum(mesh.vertices * mesh.vertices))

        def strength_for(full: np.ndarray) -> float:
            if target is None:
                return p["strength"]
            # eq 30: SNR = 10 log10(Σ|v|² / Σ Δr²), Δr linear in strength
            needed = math.sqrt(signal / (float(np.sum(full * full)) * 10 ** (target / 10)))
            return min(1.0, needed)

        stages = self._stages(mesh, op, starts, w, strength_for)
        V, strength, moved, frame = next(stages)
        corrections = 0
        for new, *_ in stages:
            corrections += 1
            if target is not None:
                # eq 30: the largest share of this correction whose total displacement meets the target
                fits, share = _share_within(V - mesh.vertices, new - V, signal / 10 ** (target / 10))
                if not fits:
                    V = V + share * (new - V)
                    break
            V = new
        return V, strength, corrections, moved, frame, target

    def _mesh_amount(self, mesh: Mesh, op) -> tuple[float, float, float]:
        """``snr_db="spoa-mesh"``: one amount of marking for every key on ``mesh``, chosen so that
        the mean SNR (eq 30, in dB) of :data:`MESH_SNR_KEYS` reference keys marked by it equals
        the mean SNR of the paper's ``spoa`` with the same keys, plus ``snr_margin_db``; returns
        the amount, that target and the margin.  Cached per mesh and parameters."""
        cache = _MESH_AMOUNTS.setdefault(mesh, {})
        embedding = {k: v for k, v in self._params.items() if k not in self.detection_only_params}
        settings = (MESH_SNR_KEYS, repr(sorted(embedding.items())))
        if settings in cache:
            return cache[settings]
        top_strength, refresh = 1.0, self._params["refresh"]
        signal = float(np.sum(mesh.vertices * mesh.vertices))
        keys = [f"spoa-mesh-reference-{i}" for i in range(MESH_SNR_KEYS)]
        faithful = np.array([self._faithful_snr(mesh, key) for key in keys])
        target = float(np.mean(faithful))
        stages = [self._stages(mesh, op, *self.intervals(key), lambda full: top_strength) for key in keys]
        marked = [next(stage)[0] for stage in stages]
        # the shrink is linear in strength: its displacement energy per unit strength²
        units = [float(np.sum((V - mesh.vertices) ** 2)) / top_strength**2 for V in marked]
        segments: list[list[tuple[float, float, float]]] = [[] for _ in keys]

        def key_snrs(amount: float) -> np.ndarray:
            energies = []
            for unit, steps in zip(units, segments, strict=True):
                if amount <= top_strength:
                    energies.append(amount * amount * unit)
                    continue
                k = math.ceil(amount - top_strength)
                a, b, c = steps[k - 1]
                x = amount - top_strength - (k - 1)
                energies.append(a * x * x + b * x + c)
            return 10.0 * np.log10(signal / np.asarray(energies))  # eq 30

        def mean_snr(amount: float) -> float:
            return float(np.mean(key_snrs(amount)))

        done = 0

        def solve(goal: float) -> float:
            nonlocal done
            # corrections only as far as the budget reaches (each costs a solve per reference key)
            while done < refresh and mean_snr(top_strength + done) >= goal:
                for i, stage in enumerate(stages):
                    new = next(stage)[0]
                    segments[i].append(_energy_along(marked[i] - mesh.vertices, new - marked[i]))
                    marked[i] = new
                done += 1
            amount = top_strength + done
            if mean_snr(amount) < goal:  # else the budget is not spent, as with snr_db="spoa"
                low, high = 0.0, amount
                for _ in range(60):
                    middle = 0.5 * (low + high)
                    low, high = (middle, high) if mean_snr(middle) >= goal else (low, middle)
                amount = low
            return amount

        amount = solve(target)
        margin = self._params.get("snr_margin_db", 0.0)
        if margin == "auto":  # the standard error of the reference keys' mean SNR difference
            difference = key_snrs(amount) - faithful
            margin = AUTO_MARGIN_ERRORS * float(np.std(difference, ddof=1)) / math.sqrt(len(keys))
        if margin:
            target += margin
            amount = solve(target)  # less marking: the stages made so far suffice
        cache[settings] = amount, target, float(margin)
        return amount, target, float(margin)

    def _embed_scaled(self, mesh: Mesh, key: KeyLike) -> tuple[Mesh, EmbedReport]:
        p = self._params
        op = self._operator(mesh)
        if op.radial_weights_t is None and not hasattr(op, "apply_linear"):
            raise ConfigError(
                f"spoa-robust: embedding='scale' needs an operator linear in r (mean, knn, ball-mean, heat), "
                f"not {p['operator']!r}"
            )
        starts, w = self.intervals(key)
        amount, margin = None, None
        if p["snr_db"] == "spoa-mesh":
            amount, target, margin = self._mesh_amount(mesh, op)
            V, strength, corrections, moved, frame = self._marked_by_amount(mesh, op, starts, w, amount)
        else:
            V, strength, corrections, moved, frame, target = self._marked_by_budget(mesh, op, key, starts, w)
        marked = mesh.with_vertices(V, note=f"spoa-robust scaled watermark (strength {strength:.4g})")
        if p["refresh"]:  # read as detection will: with the marked mesh's own operator
            op = build_operator(p["operator"], V, mesh.faces, **p["operator_params"])
        per_interval = self.interval_ratios(self._prepare_with(marked, op), key, 0)
        details = {
            **self._interval_details(mesh, per_interval),
            "strength": strength,
            "snr_target_db": None if target is None else float(target),
            "moved_vertices_planned": int(moved.size),
            "refresh_corrections": corrections,
            "amount": amount,
        }
        if margin is not None:
            details["snr_margin_db"] = margin
        if mesh.n_vertices < self.SMALL_MESH_VERTICES:
            details["note"] = (f"{mesh.n_vertices} vertices: below {self.SMALL_MESH_VERTICES} spoa-robust "
                               "tells keys apart less surely than spoa; unless the mesh may be decimated, "
                               "spoa gives the stronger mark")
        report = make_report(
            self, mesh, marked, iterations=1 + corrections, ratio=float(np.nanmean(per_interval)),
            converged=True, centre=frame.centre, details=details,
        )
        return marked, report
