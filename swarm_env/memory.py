"""The swarm's shared PSO memory and its communication: personal bests and the global best
(eqs. 4–5).

Every controller step each operational robot measures the cost at its position; a strictly
lower cost replaces its personal best y (copied, so that y − x is exactly 0 for a robot at its
best and sgn(y − x) = 0, SPEC section 7). The global best y_g is the best personal best of the
whole swarm, disabled robots included, so the memory never worsens; ties go to the lowest
robot index. A disabled robot's contact point is never recorded. Communication is unlimited
(the paper's assumption): every robot receives the same y_g.

Observation fields: ``personal_best`` (2), ``personal_best_cost`` (1), ``global_best`` (2),
``global_best_cost`` (1) — the global best as each robot received it.
"""

from __future__ import annotations

import numpy as np

from swarm_env import _jit
from swarm_env.layout import Field

__all__ = ["SwarmMemory"]


class SwarmMemory:
    """Personal and global bests of N robots in d dimensions."""

    fields = (
        Field("personal_best", 2, "y: the robot's best position so far (eq. 4)"),
        Field("personal_best_cost", 1, "its cost"),
        Field("global_best", 2, "y_g: the swarm's best personal best (eq. 5)"),
        Field("global_best_cost", 1, "its cost"),
    )

    def __init__(self, n_robots: int, dims: int = 2) -> None:
        self.personal_best = np.zeros((n_robots, dims))
        self.personal_best_cost = np.full(n_robots, np.inf)
        self.global_best = np.zeros(dims)
        self.global_best_cost = np.inf
        self.global_best_index = 0
        # the global best as every robot received it: one row per robot (the observation)
        self._received = np.zeros((n_robots, dims))
        self._received_cost = np.full((n_robots, 1), np.inf)

    def reset(self, positions: np.ndarray, costs: np.ndarray) -> None:
        """Start from the robots' first measurements."""
        self.personal_best[:] = positions
        self.personal_best_cost[:] = costs
        self._update_global()

    def update(self, positions: np.ndarray, costs: np.ndarray, operational: np.ndarray) -> None:
        """Record the new measurements of the operational robots (eq. 4), then eq. 5."""
        if _update_kernel is not None:  # the same updates, compiled
            i = _update_kernel(positions, costs, operational, self.personal_best,
                               self.personal_best_cost)
            self._set_global(i)
            return
        self._update_numpy(positions, costs, operational)

    def _update_numpy(self, positions: np.ndarray, costs: np.ndarray,
                      operational: np.ndarray) -> None:
        better = operational & (costs < self.personal_best_cost)
        self.personal_best[better] = positions[better]
        self.personal_best_cost[better] = costs[better]
        self._update_global()

    def _update_global(self) -> None:
        self._set_global(int(np.argmin(self.personal_best_cost)))

    def _set_global(self, i: int) -> None:
        self.global_best_index = i
        self.global_best = self.personal_best[i].copy()
        self.global_best_cost = float(self.personal_best_cost[i])
        self._received[:] = self.global_best
        self._received_cost[:] = self.global_best_cost

    def observe(self) -> tuple[np.ndarray, ...]:
        """The blocks of :attr:`fields`, (N, size) float64 each."""
        n = len(self.personal_best_cost)
        return (self.personal_best, self.personal_best_cost.reshape(n, 1), self._received,
                self._received_cost)


def _update(positions, costs, operational, best, best_cost):  # noqa: ANN001, ANN202
    """:meth:`swarm_env.memory.SwarmMemory.update`: a strictly lower cost of an operational
    robot replaces its personal best (eq. 4); returns the index of the lowest personal best,
    the first on ties (eq. 5, NumPy's argmin)."""
    n = positions.shape[0]
    for i in range(n):
        if operational[i] and costs[i] < best_cost[i]:
            best[i, 0] = positions[i, 0]
            best[i, 1] = positions[i, 1]
            best_cost[i] = costs[i]
    g = 0
    for i in range(1, n):
        if best_cost[i] < best_cost[g]:
            g = i
    return g


_update_kernel = _jit.jit(_update)
