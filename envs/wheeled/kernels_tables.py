"""Tables the wheeled step kernel reads, built once in Python: ray clusters and normal noise.

* The ray table (one row per ray, see :class:`~fuzzyrl.envs.wheeled.model.Model`) is split into
  up to four clusters of similar direction (:func:`ray_clusters`), each padded to a multiple of
  4 rays (:func:`padded_rays`), so the sensing loop can skip a whole cluster whose reach box
  misses a wall, and the compiler can vectorise the rays of a cluster.
* Gaussian noise is drawn by inverting a piecewise-linear normal CDF (:func:`normal_table`,
  read in kernels by :func:`table_normal`): one uniform and two table reads per sample.
"""

from __future__ import annotations

import math

import warp as wp

__all__ = [
    "MAX_CLUSTERS",
    "ray_clusters",
    "padded_rays",
    "NORMAL_BINS",
    "normal_table",
    "table_normal",
]

MAX_CLUSTERS = 4
CLUSTER_PAD = 4
CLUSTER_GAP = math.radians(15.0)


def ray_clusters(angles: list[float]) -> list[list[int]]:
    """Split rays (body-frame ``angles``, rad) into at most 4 groups of similar direction.

    The cuts go into the largest angular gaps wider than 15 degrees (P1's sonars give front,
    left and right); without such gaps (a dense scan) the rays are cut into 4 equal arcs; while
    there are fewer than 4 groups, the largest one (if at least 16 rays) is halved by angle.
    Returns the ray indices of each group, in the original order within a group.
    """
    n = len(angles)
    if n == 0:
        return [[]]
    wrapped = [math.atan2(math.sin(a), math.cos(a)) for a in angles]
    order = sorted(range(n), key=lambda i: wrapped[i])
    if n < 2 * CLUSTER_PAD:
        return [sorted(order)]
    gaps = []  # gap after sorted position k (circular)
    for k in range(n):
        a = wrapped[order[k]]
        b = wrapped[order[(k + 1) % n]] + (2 * math.pi if k == n - 1 else 0.0)
        gaps.append((b - a, k))
    big = sorted((g for g in gaps if g[0] > CLUSTER_GAP), reverse=True)[:MAX_CLUSTERS]
    if big:
        cuts = sorted(k for _, k in big)
    else:
        cuts = [(n * q) // MAX_CLUSTERS - 1 for q in range(1, MAX_CLUSTERS + 1)]
    groups = []
    for q in range(len(cuts)):
        start = cuts[q - 1] + 1 if q > 0 else cuts[-1] + 1
        stop = cuts[q]
        idx = []
        k = start
        while True:
            idx.append(order[k % n])
            if k % n == stop:
                break
            k += 1
        groups.append(idx)
    groups = [g for g in groups if g]
    # fewer than 4 groups (a dense scan): halve the largest group by angle while it is big
    while len(groups) < MAX_CLUSTERS:
        big = max(range(len(groups)), key=lambda q: len(groups[q]))
        g = groups[big]
        if len(g) < 4 * CLUSTER_PAD:
            break
        groups[big : big + 1] = [g[: len(g) // 2], g[len(g) // 2 :]]
    return [sorted(g) for g in groups]


def padded_rays(n: int) -> int:
    """A cluster's ray count rounded up to a multiple of 4 (the loop's vector width)."""
    return max(CLUSTER_PAD, (n + CLUSTER_PAD - 1) // CLUSTER_PAD * CLUSTER_PAD)


NORMAL_BINS = 4096
_NB = wp.constant(NORMAL_BINS)


def normal_table() -> list[float]:
    """Knots of a piecewise-linear inverse normal CDF with ``NORMAL_BINS`` equal-mass bins.

    Sampling ``table[k] + f (table[k+1] - table[k])`` at ``u * NORMAL_BINS = k + f`` for a uniform
    ``u`` gives a distribution that matches the normal CDF at every knot ``k / NORMAL_BINS`` and is
    uniform inside each bin; the end bins are placed to keep their conditional means, and the
    whole table is scaled to unit variance. It is truncated at about +-3.6 sigma. One uniform and
    two table reads per sample, instead of Box-Muller's log, sqrt and sin/cos.
    """
    from statistics import NormalDist

    nd = NormalDist()
    B = NORMAL_BINS
    q = [0.0] * (B + 1)
    for k in range(1, B):
        q[k] = nd.inv_cdf(k / B)
    # end bins: uniform on [q0, q1], with the mean of the normal tail below q1, -B pdf(q1)
    q[0] = -2.0 * B * nd.pdf(q[1]) - q[1]
    q[B] = -q[0]
    var = sum((q[k] ** 2 + q[k] * q[k + 1] + q[k + 1] ** 2) / 3.0 for k in range(B)) / B
    scale = 1.0 / math.sqrt(var)
    return [v * scale for v in q]


@wp.func
def table_normal(u: float, table: wp.array(dtype=wp.float32)) -> float:
    """A standard normal sample from a uniform ``u`` in [0, 1) (see :func:`normal_table`)."""
    pos = u * float(_NB)
    k = wp.min(int(pos), _NB - 1)
    f = pos - float(k)
    a = table[k]
    return a + f * (table[k + 1] - a)
