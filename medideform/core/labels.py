"""Labels of the control points: ``H1``..``H8`` for the hull's corners, ``P1``, ``P2``... for the
free points (the labels saved in session and markups files and shown in the window).

Hull and free points are numbered separately, each from 1, in their order among the controls.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

#: Prefix of the hull's corner points (the bounding box the deformation needs).
HULL_PREFIX = "H"
#: Prefix of the free control points.
FREE_PREFIX = "P"


def hull_label(k: int) -> str:
    """Label of the hull point with 0-based index ``k`` among the hull points (``H1``...)."""
    return f"{HULL_PREFIX}{k + 1}"


def free_label(k: int) -> str:
    """Label of the free point with 0-based index ``k`` among the free points (``P1``...)."""
    return f"{FREE_PREFIX}{k + 1}"


def hull_labels(n: int = 8) -> list[str]:
    """``H1``..``Hn``."""
    return [hull_label(k) for k in range(n)]


def free_labels(n: int) -> list[str]:
    """``P1``..``Pn``."""
    return [free_label(k) for k in range(n)]


def control_labels(is_hull: Sequence[bool] | Iterable[bool]) -> list[str]:
    """Labels of controls in the order given: hull and free points numbered separately.

    Parameters
    ----------
    is_hull : sequence of bool
        True for a hull point, per control.

    Examples
    --------
    >>> control_labels([True, True, False, True, False])
    ['H1', 'H2', 'P1', 'H3', 'P2']
    """
    labels, hulls, frees = [], 0, 0
    for h in is_hull:
        if h:
            labels.append(hull_label(hulls))
            hulls += 1
        else:
            labels.append(free_label(frees))
            frees += 1
    return labels


def next_free_label(used: Iterable[str]) -> str:
    """The first ``Pk`` (k = 1, 2...) not in ``used``: the label of a newly added point."""
    taken = set(used)
    k = 1
    while f"{FREE_PREFIX}{k}" in taken:
        k += 1
    return f"{FREE_PREFIX}{k}"
