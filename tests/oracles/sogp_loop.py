"""Reference sparse online GP: one model, one point at a time, the P3 equations written out.

No batching, no fused updates. Insert grows ``C^-1`` to ``(n + 1) x (n + 1)`` with the
partitioned-inverse equations (P3 eq 7-10); past capacity it scores all ``S + 1`` points by eq 11
(``eps_p = 1 / [C^-1]_pp``), drops the lowest (first on ties, the new point last) by the reverse
equations, and (the slot convention of ``fuzzyrl.gp``) puts the new point in the dropped point's
slot. ``alpha = C^-1 Y`` is recomputed from scratch each time rather than updated.
"""

from __future__ import annotations

import math

import torch

__all__ = ["SOGPLoop", "loop_kernel"]


def loop_kernel(a: torch.Tensor, b: torch.Tensor, lengthscale: torch.Tensor) -> float:
    """k(a, b) = exp(-sum_d ((a_d - b_d) / l_d)^2 / 2) for two single points ``[D]``."""
    s = 0.0
    for d in range(a.shape[0]):
        ld = float(lengthscale[d] if lengthscale.numel() > 1 else lengthscale.reshape(-1)[0])
        s += ((float(a[d]) - float(b[d])) / ld) ** 2
    return math.exp(-0.5 * s)


class SOGPLoop:
    """One SOGP. ``capacity`` S, ``lengthscale [1 or D]``, ``noise`` s2 (float)."""

    def __init__(self, capacity: int, lengthscale: torch.Tensor, noise: float,
                 dtype=torch.float64) -> None:
        self.capacity = capacity
        self.lengthscale = lengthscale.reshape(-1)
        self.noise = float(noise)
        self.dtype = dtype
        self.X: list[torch.Tensor] = []
        self.Y: list[torch.Tensor] = []
        self.Q = torch.zeros(0, 0, dtype=dtype)

    def _kvec(self, x: torch.Tensor) -> torch.Tensor:
        return torch.tensor([loop_kernel(xi, x, self.lengthscale) for xi in self.X],
                            dtype=self.dtype)

    @staticmethod
    def _grow(q: torch.Tensor, k: torch.Tensor, kss: float) -> torch.Tensor:
        """eq 7-10: [[M, m], [m^T, gamma]] from C_n^-1 = q and the new column k."""
        qk = q @ k
        gamma = 1.0 / (kss - k @ qk)  # eq 8
        m = -gamma * qk  # eq 9
        big = q + torch.outer(m, m) / gamma  # eq 10
        n = q.shape[0]
        out = torch.zeros(n + 1, n + 1, dtype=q.dtype)
        out[:n, :n] = big
        out[:n, n] = m
        out[n, :n] = m
        out[n, n] = gamma
        return out

    @staticmethod
    def _shrink(q: torch.Tensor, j: int) -> torch.Tensor:
        """eq 7-10 in reverse: drop point j. Move j last, then C^-1 = M - m m^T / gamma."""
        n = q.shape[0]
        order = [i for i in range(n) if i != j] + [j]
        qp = q[order][:, order]
        big, m, gamma = qp[:-1, :-1], qp[:-1, -1], qp[-1, -1]
        return big - torch.outer(m, m) / gamma

    def insert(self, x: torch.Tensor, y: torch.Tensor) -> int:
        """Offer ``(x [D], y [O])``. Returns the dropped index (-1: none; S: the new point)."""
        x, y = x.to(self.dtype), y.to(self.dtype)
        k = self._kvec(x)
        q = self._grow(self.Q, k, self.noise + 1.0)
        if len(self.X) < self.capacity:
            self.Q = q
            self.X.append(x)
            self.Y.append(y)
            return -1
        scores = [1.0 / float(q[i, i]) for i in range(q.shape[0])]  # eq 11
        j = min(range(len(scores)), key=lambda i: scores[i])  # first minimum
        if j == self.capacity:  # the new point itself: the model is unchanged
            return j
        rest = self._shrink(q, j)  # order: old points without j, then the new point
        n = self.capacity
        back = list(range(j)) + [n - 1] + list(range(j, n - 1))  # new point into slot j
        self.Q = rest[back][:, back]
        self.X[j] = x
        self.Y[j] = y
        return j

    @property
    def alpha(self) -> torch.Tensor:
        """``C^-1 Y``, ``[n, O]``."""
        return self.Q @ torch.stack(self.Y)

    def predict(self, xs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``xs [N, D]`` -> (mean [N, O], var [N]) with the noise (P3 eq 5-6)."""
        means, vars_ = [], []
        alpha = self.alpha
        for x in xs.to(self.dtype):
            k = self._kvec(x)
            means.append(k @ alpha)
            vars_.append(self.noise + 1.0 - k @ self.Q @ k)
        return torch.stack(means), torch.stack(vars_)
