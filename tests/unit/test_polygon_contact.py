"""Issue 18: a polygon whose edges touch (not only cross) is refused, and so are coordinates a
polygon's arithmetic cannot hold; checked against an exact rational intersection test."""

from __future__ import annotations

import random
from fractions import Fraction

import pytest

from app.domain.errors import InvalidInput
from app.domain.navigation.obstacles import MAX_COORDINATE, validate_polygon

Pt = tuple[Fraction, Fraction]


def _cross(o: Pt, a: Pt, b: Pt) -> Fraction:
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


def _overlap(p1: Pt, p2: Pt, q1: Pt, q2: Pt) -> tuple[Fraction, Fraction] | None:
    """The parameter interval along p1p2 where the closed segments share points, exactly (None: disjoint)."""
    d = (p2[0] - p1[0], p2[1] - p1[1])
    e = (q2[0] - q1[0], q2[1] - q1[1])
    denom = d[0] * e[1] - d[1] * e[0]
    w = (q1[0] - p1[0], q1[1] - p1[1])
    if denom != 0:
        s = (w[0] * e[1] - w[1] * e[0]) / denom
        t = (w[0] * d[1] - w[1] * d[0]) / denom
        return (s, s) if 0 <= s <= 1 and 0 <= t <= 1 else None
    if _cross(p1, p2, q1) != 0:
        return None  # parallel, apart
    length = d[0] * d[0] + d[1] * d[1]
    s0, s1 = sorted(((q[0] - p1[0]) * d[0] + (q[1] - p1[1]) * d[1]) / length for q in (q1, q2))
    lo, hi = max(s0, Fraction(0)), min(s1, Fraction(1))
    return (lo, hi) if lo <= hi else None


def simple(ring: list[tuple[int, int]]) -> bool:
    """No two edges share a point, except neighbours at their common vertex (exact, O(k^2))."""
    pts = [(Fraction(x), Fraction(y)) for x, y in ring]
    k = len(pts)
    edges = [(pts[i], pts[(i + 1) % k]) for i in range(k)]
    for i in range(k):
        for j in range(i + 1, k):
            shared = _overlap(*edges[i], *edges[j])
            if shared is None:
                continue
            neighbours = j == i + 1 or (i == 0 and j == k - 1)
            if not neighbours or shared[0] != shared[1]:
                return False  # a contact away from the shared vertex, or a collinear overlap
    return True


def test_contacts_match_an_exact_intersection_test() -> None:
    rng = random.Random(18)
    refused = accepted = 0
    for _ in range(1200):
        k = rng.randrange(3, 8)
        ring = list(dict.fromkeys((rng.randrange(5), rng.randrange(5)) for _ in range(k)))
        if len(ring) < 3:
            continue
        try:
            validate_polygon("o", ring)
            ok = True
        except InvalidInput as exc:
            ok = False
            assert "self-intersecting" in exc.reason or "zero area" in exc.reason, exc.reason
        assert ok == simple(ring), (ring, ok)
        refused, accepted = refused + (not ok), accepted + ok
    assert refused > 100 and accepted > 100  # both kinds were tried


@pytest.mark.parametrize(
    "ring",
    [
        [[0, 0], [4, 0], [4, 4], [2, 0], [0, 4]],  # a vertex on another edge
        [[0, 0], [2, 2], [4, 0], [4, 4], [2, 2], [0, 4]],  # a vertex visited twice (a figure eight)
        [[0, 0], [4, 0], [2, 0], [2, 3]],  # an edge doubling back on the one before
    ],
)
def test_self_touching_polygons_are_refused(ring: list[list[float]]) -> None:
    with pytest.raises(InvalidInput, match="self-intersecting"):
        validate_polygon("obstacles[0]", ring)


def test_coordinates_past_the_bound_are_refused() -> None:
    box = [[-1e300, -1e300], [1e300, -1e300], [1e300, 1e300], [-1e300, 1e300]]
    with pytest.raises(InvalidInput, match="within 1e\\+09 m"):
        validate_polygon("obstacles[0]", box)
    edge = MAX_COORDINATE
    assert validate_polygon("o", [[-edge, -edge], [edge, -edge], [edge, edge]]).shape == (3, 2)
