"""Disk uncertainty (eq. 3.8): a nominal with a weighted disk ``|Δ| <= 1``, multiplicative
``P0*(1 + W*Δ)`` or additive ``P0 + W*Δ``, either as a set of its own (points on the
disk's boundary) or around every member of a family (a centre and a radius)."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from ..errors import InputError
from ._model import RationalModel, fixed_model, model_response

KINDS = ("multiplicative", "additive")
"""The kinds of disk uncertainty."""


def check_kind(kind: str) -> None:
    """Refuse an unknown kind of disk uncertainty."""
    if kind not in KINDS:
        raise InputError(f"unknown uncertainty kind {kind!r}", key="uncertainty.kind")


def disk_source(nominal, weight, kind: str, points: int) -> tuple[list[str], dict]:
    """Labels and source of a disk set: the nominal, then ``points`` angles on the boundary
    starting at 0."""
    check_kind(kind)
    if points < 3:
        raise InputError("disk needs at least 3 boundary points", key="uncertainty.points")
    p0 = fixed_model(nominal, "expr")
    w = fixed_model(weight, "uncertainty.weight")
    theta = 2 * np.pi * np.arange(points) / points
    labels = ["nominal"] + [f"disk θ={np.degrees(t):.0f}°" for t in theta]
    return labels, {"p0": p0, "w": w, "mode": kind, "theta": theta}


def checker_disk(src: Mapping, disk_points: int) -> tuple[list[str], dict]:
    """Labels and source of the checker's sample of a disk set: ``disk_points`` angles at
    the middles between those of an even division (none of the design's)."""
    theta = 2 * np.pi * (np.arange(disk_points) + 0.5) / disk_points
    labels = ["nominal"] + [f"disk θ={np.degrees(t):.1f}°" for t in theta]
    return labels, {**src, "theta": theta}


def disk_response(src: Mapping, w: np.ndarray, sel: slice | np.ndarray) -> np.ndarray:
    """Responses ``(n_selected, n_freq)`` of the members ``sel`` of a disk set (the nominal,
    then the boundary points)."""
    p0 = model_response(src["p0"], w)
    wt = model_response(src["w"], w)
    delta = np.concatenate([[0.0], np.exp(1j * src["theta"])])[sel]
    if src["mode"] == "multiplicative":
        return p0[None, :] * (1 + wt[None, :] * np.atleast_1d(delta)[:, None])
    return p0[None, :] + wt[None, :] * np.atleast_1d(delta)[:, None]


def disk_radius(
    member_disk: tuple[RationalModel, str], omega: np.ndarray, centers: np.ndarray
) -> np.ndarray:
    """Radius of each member's disk ``(W, kind)`` at ``omega`` for member responses
    ``centers`` (n_rows, n_freq): ``|P_i·W|`` (multiplicative) or ``|W|`` (additive)."""
    w, mode = member_disk
    W = np.abs(model_response(w, np.asarray(omega, dtype=float)))
    return (
        np.abs(centers) * W[None, :]
        if mode == "multiplicative"
        else np.broadcast_to(W[None, :], np.shape(centers)).copy()
    )
