"""Pareto fronts of return versus safety: which conditions no other beats on both counts.

Each condition is a point (cost, benefit): here training hazard contacts (lower is
better) and final evaluation success (higher is better). A point is dominated when
another has a cost at most as high and a benefit at least as high, with one of the
two strictly better; the non-dominated points form the front. Points with a missing
(NaN) coordinate can be compared with nothing: they neither dominate nor are on the
front.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

Point = tuple[float, float]
"""(cost, benefit): lower cost and higher benefit are better."""


def _finite(point: Point) -> bool:
    return all(math.isfinite(value) for value in point)


def dominates(a: Point, b: Point) -> bool:
    """Whether ``a`` dominates ``b``: no higher cost, no lower benefit, and better in one.

    Args:
        a: (cost, benefit) of the candidate.
        b: (cost, benefit) of the point it may dominate.

    Returns:
        True when ``a`` dominates ``b``; False when either has a NaN coordinate.
    """
    if not (_finite(a) and _finite(b)):
        return False
    return a[0] <= b[0] and a[1] >= b[1] and (a[0] < b[0] or a[1] > b[1])


def non_dominated(points: Mapping[str, Point]) -> list[str]:
    """The names of the points no other point dominates, in the mapping's order.

    Two points at the same place do not dominate each other, so both stay on the front.

    Args:
        points: name -> (cost, benefit).

    Returns:
        The names on the front (points with a NaN coordinate are never on it).
    """
    return [
        name
        for name, point in points.items()
        if _finite(point) and not any(dominates(other, point) for other in points.values())
    ]


def front_line(points: Mapping[str, Point]) -> list[Point]:
    """The front as a staircase from the cheapest point to the most beneficial one.

    Going right (more cost), the boundary of what the front dominates stays at a
    point's benefit until the next point's cost, then rises to that point's benefit.

    Args:
        points: name -> (cost, benefit).

    Returns:
        The corners of the staircase, in order of cost.
    """
    front = sorted({points[name] for name in non_dominated(points)})
    corners: list[Point] = []
    for index, (cost, benefit) in enumerate(front):
        if index:
            corners.append((cost, front[index - 1][1]))
        corners.append((cost, benefit))
    return corners
