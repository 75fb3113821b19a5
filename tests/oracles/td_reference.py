"""Plain per-step tabular Q-learning / Q(lambda) for ONE learner, in Python floats.

The oracle for ``fuzzyrl.td``: lists of lists, one transition at a time, the textbook order of
operations (Sutton & Barto, replacing traces), no torch. Float64 arithmetic in the same order
as the batched code, so tables agree bit for bit:

    target = r + gamma^k * (0 if done else max_b Q[s_next][b])
    delta  = target - Q[s][a]
    step   = alpha * delta
    (Watkins: if not greedy_taken: E = 0)
    E[s][a] = 1
    Q[x][b] = Q[x][b] + E[x][b] * step          for all x, b
    E[x][b] = E[x][b] * (gamma^k * lam)         (0 if done or truncated)
"""

from __future__ import annotations

import math


class QLambdaReference:
    """One tabular learner; ``lam = 0`` gives one-step Q-learning (only Q[s][a] changes)."""

    def __init__(self, states: int, actions: int, alpha: float, gamma: float, lam: float = 0.0):
        self.S, self.A = states, actions
        self.alpha, self.gamma, self.lam = alpha, gamma, lam
        self.Q = [[0.0] * actions for _ in range(states)]
        self.E = [[0.0] * actions for _ in range(states)]

    def greedy(self, s: int) -> int:
        """Argmax with ties to the lowest index."""
        row, best = self.Q[s], 0
        for b in range(1, self.A):
            if row[b] > row[best]:
                best = b
        return best

    def epsilon_greedy(self, s: int, eps: float, u0: float, u1: float) -> int:
        if u0 < eps:
            return min(int(math.floor(u1 * self.A)), self.A - 1)
        return self.greedy(s)

    def is_greedy(self, s: int, a: int) -> bool:
        return self.Q[s][a] == max(self.Q[s])

    def update(self, s, a, r, s_next, done, k=1, truncated=False, greedy_taken=None):
        gk = self.gamma**k
        v_next = 0.0 if done else max(self.Q[s_next])
        target = r + gk * v_next
        delta = target - self.Q[s][a]
        step = self.alpha * delta
        if self.lam == 0.0:
            self.Q[s][a] = self.Q[s][a] + step
            return delta
        if greedy_taken is not None and not greedy_taken:
            self.reset_traces()
        self.E[s][a] = 1.0
        decay = 0.0 if (done or truncated) else gk * self.lam
        for x in range(self.S):
            for b in range(self.A):
                self.Q[x][b] = self.Q[x][b] + self.E[x][b] * step
                self.E[x][b] = self.E[x][b] * decay
        return delta

    def reset_traces(self):
        for row in self.E:
            for b in range(self.A):
                row[b] = 0.0


def smdp_return(rewards: list[float], gamma: float) -> tuple[float, int]:
    """``r_1 + gamma r_2 + ... + gamma^(k-1) r_k`` and ``k`` for one decision's tick rewards."""
    ret = 0.0
    for i, r in enumerate(rewards):
        ret = ret + gamma**i * r
    return ret, len(rewards)


def fuzzy_q_reference(q, phi, a_rule, r, phi_next, done, alpha, gamma, k=1):
    """One learner's firing-weighted update; ``q`` is a list of R lists of A floats (copied)."""
    q = [row[:] for row in q]
    Q = sum(p * q[i][a_rule[i]] for i, p in enumerate(phi))
    V = 0.0 if done else sum(p * max(q[i]) for i, p in enumerate(phi_next))
    delta = r + gamma**k * V - Q
    for i, p in enumerate(phi):
        q[i][a_rule[i]] += alpha * delta * p
    return q


def run_cliffwalking(episodes, max_steps, alpha, gamma, lam, eps, uniforms, watkins=False):
    """On-line Q(lambda) on Gymnasium's CliffWalking-v1, called directly (no TorchRL).

    ``uniforms()`` returns the next ``(u0, u1)`` pair for epsilon-greedy. Per episode: reset,
    clear traces, then act / step / update until terminated or ``max_steps`` (truncated: traces
    cleared, bootstrap kept). Returns the learner and the list of (s, a, r, s_next) per step.
    """
    import gymnasium as gym

    env = gym.make("CliffWalking-v1")
    nS, nA = env.observation_space.n, env.action_space.n
    learner = QLambdaReference(nS, nA, alpha, gamma, lam)
    log = []
    for _ in range(episodes):
        s, _ = env.reset(seed=0)
        learner.reset_traces()
        for t in range(max_steps):
            u0, u1 = uniforms()
            a = learner.epsilon_greedy(s, eps, u0, u1)
            g = learner.is_greedy(s, a)
            s_next, r, terminated, _trunc, _ = env.step(a)
            trunc = t == max_steps - 1 and not terminated
            learner.update(
                s,
                a,
                float(r),
                s_next,
                terminated,
                truncated=trunc,
                greedy_taken=g if watkins else None,
            )
            log.append((s, a, float(r), s_next))
            s = s_next
            if terminated:
                break
    env.close()
    return learner, log
