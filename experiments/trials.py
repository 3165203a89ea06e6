"""The work of one task: embeddings, attacks and detections, returned as trial rows.

This module runs inside worker processes, so it holds only plain functions of plain
(picklable) task dictionaries, and a per-process cache of loaded meshes.

Protocol (Sec. 4 of the paper; README "Protocol"):

* **correct** (H1): correct key ``i`` is embedded once per mesh and scheme setting; the
  watermarked mesh is attacked at every level (seed from config seed, key id, attack,
  level) and the key is detected in the attacked mesh.
* **wrong-marked** (H0, kind a): wrong key ``j`` is tried on the attacked mesh of
  correct key ``j mod n_correct`` — the same mesh the correct key was tried on, so no
  extra embedding or attack is needed.
* **wrong-original** (H0, kind b): wrong key ``j`` is tried on the attacked *original*
  mesh.  For a deterministic attack the original is attacked once per level and all
  wrong keys are scored in one vectorised call; for a randomised attack every wrong key
  gets its own attacked original (its own seed).

Z-scores: all keys tried on one attacked mesh and ``n_reference`` reference keys are
scored in one call of :meth:`Scheme.detect_many`, which returns for every key exactly
what :meth:`Scheme.detect` would (the reference keys never coincide with the
harness's keys).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from meshmark.errors import MeshmarkError
from meshmark.keys import derive_seed, key_fingerprint
from meshmark.mesh import Mesh
from meshmark.schemes.base import DEFAULT_P_FA

from .plugins import import_plugins
from .serialise import jsonable

#: kinds of trials, in the order rows are sorted
KINDS = ("correct", "wrong-marked", "wrong-original")
#: columns holding wall-clock times (excluded when comparing runs)
TIME_COLUMNS = ("t_embed", "t_attack", "t_detect", "attack_seconds")

_MESH_CACHE: dict[str, Mesh] = {}
_SCHEME_CACHE: dict[tuple[int, str], Any] = {}


# ---- keys and seeds --------------------------------------------------------------------------
def correct_key(seed: int, index: int) -> str:
    """The ``index``-th correct key of a config seeded with ``seed``."""
    return f"correct-{seed}-{index}"


def wrong_key(seed: int, index: int) -> str:
    """The ``index``-th wrong (never embedded) key; disjoint from the correct keys."""
    return f"wrong-{seed}-{index}"


# ---- meshes and attacks ----------------------------------------------------------------------
def task_mesh(task: dict) -> Mesh:
    """The original mesh of a task: a shipped mesh by name, else the task's file."""
    if task.get("mesh_shipped"):
        from meshmark import data

        return load_mesh(str(data.path(task["mesh_label"])))
    return load_mesh(task["mesh_path"])


def load_mesh(path: str) -> Mesh:
    """Load a mesh file once per process (module-level cache keyed by path)."""
    mesh = _MESH_CACHE.get(path)
    if mesh is None:
        from meshmark.io import load

        mesh = load(path, keep_source=False)  # the schemes read positions and triangles only
        _MESH_CACHE[path] = mesh
    return mesh


def apply_attack(mesh: Mesh, name: str, level: Any, seed: int, params: dict) -> tuple[Mesh, dict]:
    """Run a registered attack (``none`` is the identity)."""
    import attacks

    return attacks.apply_attack(mesh, name, level, seed=seed, **params)


def apply_attack_levels(mesh: Mesh, name: str, levels: Sequence[Any], seeds: Sequence[int],
                        params: dict) -> list[tuple[Mesh, dict]]:
    """Run a registered attack at each level with its seed (:func:`attacks.apply_attack_levels`)."""
    import attacks

    return attacks.apply_attack_levels(mesh, name, list(levels), list(seeds), **params)


_FACT_COLUMNS = {
    "n_vertices": "n_vertices",
    "n_faces": "n_faces",
    "reached": "reached",
    "reached_unit": "reached_unit",
    "snr_db": "attack_snr_db",
    "centred_snr_db": "attack_centred_snr_db",
    "axis_drift_deg": "axis_drift_deg",
    "seconds": "attack_seconds",
}
_FACTS_NOT_KEPT = {"attack", "level", "seed", "params", "n_vertices_in", "n_faces_in"}


def fact_columns(facts: dict, mesh: Mesh) -> dict[str, Any]:
    """The attack facts as row columns; anything else goes to a JSON ``attack_facts`` column."""
    row: dict[str, Any] = {column: None for column in _FACT_COLUMNS.values()}
    for key, column in _FACT_COLUMNS.items():
        if key in facts:
            row[column] = facts[key]
    row["n_vertices"] = mesh.n_vertices
    row["n_faces"] = mesh.n_faces
    for column in ("reached", "attack_snr_db", "attack_centred_snr_db", "axis_drift_deg"):
        value = row[column]
        row[column] = float(value) if isinstance(value, (int, float, np.number)) else math.nan
    row["attack_seconds"] = float(row["attack_seconds"] or 0.0)
    row["reached_unit"] = str(row["reached_unit"] or "")
    extra = {k: jsonable(v) for k, v in facts.items() if k not in _FACT_COLUMNS and k not in _FACTS_NOT_KEPT}
    row["attack_facts"] = json.dumps(extra, sort_keys=True, default=str)
    return row


# ---- scoring ---------------------------------------------------------------------------------
def score_keys(
    scheme, mesh: Mesh, keys: Sequence[str], n_reference: int, prepared: Any = None,
    p_fa: float = DEFAULT_P_FA,
) -> tuple[list[dict], dict]:
    """Ratio, oriented raw score, z-score, p-value and decision of every key on one suspect mesh.

    All keys and the ``n_reference`` reference keys are scored in one call of
    :meth:`Scheme.detect_many`: each key's result is what :meth:`Scheme.detect` gives it.
    ``prepared``: the mesh as ``scheme.prepare`` makes it, if already made.

    Returns
    -------
    (list of dict, dict)
        One dict per key (``ratio``, ``raw_score``, ``zscore``, ``p_value``, ``detected``: the
        decision of :meth:`Scheme.detect` at ``p_fa``, False without a z-score,
        ``orientation``, ``detect_error``, ``bit_error_rate``: NaN for a zero-bit scheme) and
        facts about the null (``null_mean``, ``null_std``, ``n_reference``).
    """
    if prepared is None:
        prepared = scheme.prepare(mesh)
    rates = scheme.bit_error_rates(prepared, list(keys))  # None: a zero-bit scheme
    bit_errors = [math.nan] * len(keys) if rates is None else [float(x) for x in rates]
    null = {"null_mean": math.nan, "null_std": math.nan, "n_reference": 0}
    error = ""
    if n_reference > 0:
        try:
            results = scheme.detect_many(mesh, list(keys), n_reference=n_reference, prepared=prepared,
                                         p_fa=p_fa)
        except MeshmarkError as exc:
            error = str(exc)
        else:
            null = {
                "null_mean": results[0].null_mean,
                "null_std": results[0].null_std,
                "n_reference": results[0].n_reference,
            }
            return [
                {
                    "ratio": r.ratio,
                    "raw_score": r.raw_score,
                    "zscore": r.score,
                    "p_value": r.p_value,
                    "detected": r.detected,
                    "p_fa": float(p_fa),
                    "orientation": r.orientation,
                    "detect_error": "",
                    "bit_error_rate": ber,
                }
                for r, ber in zip(results, bit_errors, strict=True)
            ], null
    sign = 1.0 if scheme.higher_is_marked else -1.0
    ratios, orientation = scheme.best_orientation(prepared, list(keys))
    out = [
        {
            "ratio": float(ratio),
            "raw_score": float(sign * ratio),
            "zscore": math.nan,
            "p_value": math.nan,
            "detected": False,  # no z-score, no decision: a correct key counts as missed
            "p_fa": float(p_fa),
            "orientation": "+z" if orient == 0 else "-z",
            "detect_error": error,
            "bit_error_rate": ber,
        }
        for ratio, orient, ber in zip(ratios, orientation, bit_errors, strict=True)
    ]
    return out, null


# ---- tasks -----------------------------------------------------------------------------------
def _base_row(task: dict) -> dict[str, Any]:
    return {
        "mesh": task["mesh_label"],
        "mesh_index": task["mesh_index"],
        "scheme": task["scheme"]["name"],
        "setting": task["setting"],
        "setting_index": task["setting_index"],
    }


def _scheme(task: dict):
    """The task's scheme object, one per setting and process: its caches (the operator and
    embedding weights of the original mesh, the keys' intervals) serve every task of the
    setting that this worker runs."""
    from meshmark.schemes.base import _SCHEMES, get_scheme

    spec = dict(task["scheme"])
    name = spec.pop("name")
    # the registered class is part of the entry: a plugin registered again is a new scheme
    entry = (id(_SCHEMES.get(name)), json.dumps(task["scheme"], sort_keys=True, default=str))
    scheme = _SCHEME_CACHE.get(entry)
    if scheme is None:
        scheme = _SCHEME_CACHE[entry] = get_scheme(name, **spec)
    return scheme


def _readers(task: dict, scheme) -> list[tuple[dict, Any]]:
    """(row base, scheme) of every setting that scores this task's attacked meshes: the task's
    own setting, then its readings."""
    readers = [({**_base_row(task), "scheme_params": _scheme_params_json(scheme)}, scheme)]
    for reading in task.get("readings", []):
        read = _scheme(reading)
        readers.append(({**_base_row({**task, **reading}), "scheme_params": _scheme_params_json(read)}, read))
    return readers


def _score_readers(
    readers: list[tuple[dict, Any]], mesh: Mesh, keys: Sequence[str], n_reference: int, p_fa: float
) -> list[tuple[dict, list, float]]:
    """Every reader's scores of ``keys`` on ``mesh``, prepared once per kind of preparation
    (readings differ only in what detection reads); with each reader's detection time, its
    preparation included."""
    prepared: dict[tuple, tuple[Any, float]] = {}
    out = []
    for base, scheme in readers:
        if scheme.preparation not in prepared:
            start = time.perf_counter()
            prepared[scheme.preparation] = scheme.prepare(mesh), time.perf_counter() - start
        read, t_prepare = prepared[scheme.preparation]
        start = time.perf_counter()
        scores, _ = score_keys(scheme, mesh, keys, n_reference, prepared=read, p_fa=p_fa)
        out.append((base, scores, t_prepare + time.perf_counter() - start))
    return out


def _p_fa(task: dict) -> float:
    return float(task.get("p_fa", DEFAULT_P_FA))


def _scheme_params_json(scheme) -> str:
    return json.dumps(scheme.params, sort_keys=True, default=str)


def _trial_rows(
    base: dict,
    attack: dict,
    level_index: int,
    level: Any,
    level_label: str,
    seed: int,
    facts_row: dict,
    entries: list[tuple[str, int, str, dict]],
    scores: list[dict],
    shares: dict[str, float],
    embed: dict | None,
) -> list[dict]:
    """Rows of the keys scored on one attacked mesh (``entries``: kind, index, key, extra)."""
    rows = []
    for (kind, index, key, extra), score in zip(entries, scores, strict=True):
        row = dict(base)
        row.update(
            key_kind=kind,
            key_index=index,
            key_id=key_fingerprint(key),  # results carry a fingerprint, never the key
            attack=attack["name"],
            attack_index=attack["index"],
            attack_params=json.dumps(attack["params"], sort_keys=True, default=str),
            level=level_label,
            level_value=float(level) if isinstance(level, (int, float)) else math.nan,
            level_index=level_index,
            seed=seed,
        )
        row.update(facts_row)
        row.update(score)
        if embed is None:
            row.update(snr_db=math.nan, centred_snr_db=math.nan, embed_rms=math.nan, embed_ratio=math.nan,
                       embed_converged=False, embed_iterations=0, embedded_key="")
        else:
            row.update(embed)
        row.update(extra)
        row["t_embed"] = shares["embed"]
        row["t_attack"] = shares["attack"]
        row["t_detect"] = shares["detect"]
        rows.append(row)
    return rows


def run_correct_task(task: dict) -> list[dict]:
    """Correct keys ``task['keys']`` of one mesh and scheme setting, over every attack level.

    Also scores the wrong-marked keys paired with these correct keys.
    """
    import_plugins(task.get("plugins", []))
    scheme = _scheme(task)
    readers = _readers(task, scheme)
    original = task_mesh(task)
    seed, n_correct, n_wrong = task["seed"], task["n_correct"], task["n_wrong"]
    rows: list[dict] = []
    n_levels = sum(len(a["levels"]) for a in task["attacks"])
    for i in task["keys"]:
        key = correct_key(seed, i)
        paired = [j for j in range(i, n_wrong, n_correct)]  # wrong keys j with j mod n_c = i
        start = time.perf_counter()
        marked, report = scheme.embed(original, key)
        t_embed = time.perf_counter() - start
        embed = {
            "snr_db": float(report.snr_db),
            "centred_snr_db": float(report.centred_snr_db),
            "embed_rms": float(report.rms_displacement),
            "embed_ratio": float(report.ratio),
            "embed_converged": bool(report.converged),
            "embed_iterations": int(report.iterations),
            "embedded_key": key_fingerprint(key),
        }
        rows_per_mesh = 1 + len(paired)
        for attack in task["attacks"]:
            name, labels = attack["name"], attack["level_labels"]
            seeds = [derive_seed(seed, "marked", key, name, label) for label in labels]
            start = time.perf_counter()
            # every level of the marked mesh at once: a decimation is run once for all its levels
            attacked_levels = apply_attack_levels(marked, name, attack["levels"], seeds, attack["params"])
            t_attack = (time.perf_counter() - start) / max(1, len(seeds))
            for level_index, (level, label, attack_seed, (attacked, facts)) in enumerate(
                zip(attack["levels"], labels, seeds, attacked_levels, strict=True)
            ):
                entries = [("correct", i, key, {})]
                entries += [("wrong-marked", j, wrong_key(seed, j), {}) for j in paired]
                facts_row = fact_columns(facts, attacked)
                for base, scores, t_detect in _score_readers(readers, attacked, [e[2] for e in entries],
                                                             task["n_reference"], _p_fa(task)):
                    shares = {
                        "embed": t_embed / (n_levels * rows_per_mesh),
                        "attack": t_attack / rows_per_mesh,
                        "detect": t_detect / rows_per_mesh,
                    }
                    rows += _trial_rows(
                        base, attack, level_index, level, label, attack_seed,
                        facts_row, entries, scores, shares, embed,
                    )
    return rows


def run_original_task(task: dict) -> list[dict]:
    """Wrong keys ``task['keys']`` on the attacked original mesh at one attack level."""
    import_plugins(task.get("plugins", []))
    scheme = _scheme(task)
    readers = _readers(task, scheme)
    original = task_mesh(task)
    seed = task["seed"]
    attack = task["attack"]
    level, label, level_index = task["level"], task["level_label"], task["level_index"]
    keys = [(j, wrong_key(seed, j)) for j in task["keys"]]
    if attack["deterministic"]:
        groups = [(derive_seed(seed, "original", attack["name"], label), keys)]
    else:
        groups = [(derive_seed(seed, "original", key, attack["name"], label), [(j, key)]) for j, key in keys]
    rows: list[dict] = []
    for attack_seed, group in groups:
        start = time.perf_counter()
        attacked, facts = apply_attack(original, attack["name"], level, attack_seed, attack["params"])
        t_attack = time.perf_counter() - start
        entries = [("wrong-original", j, key, {}) for j, key in group]
        facts_row = fact_columns(facts, attacked)
        for base, scores, t_detect in _score_readers(readers, attacked, [key for _, key in group],
                                                     task["n_reference"], _p_fa(task)):
            shares = {"embed": 0.0, "attack": t_attack / len(group), "detect": t_detect / len(group)}
            rows += _trial_rows(
                base, attack, level_index, level, label, attack_seed,
                facts_row, entries, scores, shares, None,
            )
    return rows


def warm_up(compiled: bool = False) -> None:
    """Import what every task needs (the schemes, the attacks and their libraries, sparse matrices,
    the mesh reader) and, if ``compiled``, numba (:func:`meshmark.compiled.preload`): a local
    worker calls this as it starts, while the run that started it is still checking its config,
    so that its first task starts warm."""
    import fast_simplification  # noqa: F401
    import scipy.sparse  # noqa: F401

    import attacks  # noqa: F401
    import meshmark.io  # noqa: F401
    import meshmark.schemes  # noqa: F401

    if compiled:
        from meshmark import compiled as kernels

        kernels.preload()


def run_task(task: dict) -> dict:
    """Entry point of a worker: run one task and return its rows as a column dict.

    Returns
    -------
    dict with ``id`` (the task id), ``columns`` (column name -> list) and ``n_rows``.
    Rows are returned, not written, so that a remote worker needs no shared disk.
    """
    if task["kind"] == "correct":
        rows = run_correct_task(task)
    elif task["kind"] == "original":
        rows = run_original_task(task)
    else:  # pragma: no cover - the planner makes only these two kinds
        raise ValueError(f"unknown task kind {task['kind']!r}")
    columns: dict[str, list] = {name: [] for name in (rows[0] if rows else {})}
    for row in rows:
        for name in columns:
            columns[name].append(row[name])
    return {"id": task["id"], "columns": columns, "n_rows": len(rows)}
