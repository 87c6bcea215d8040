"""The swarm's shared PSO memory: personal bests and the global best (eqs. 4–5).

Every controller step each operational robot measures the cost at its position; a strictly
lower cost replaces its personal best y (copied, so that y − x is exactly 0 for a robot at its
best and sgn(y − x) = 0, SPEC section 7). The global best y_g is the best personal best of the
whole swarm, disabled robots included, so the memory never worsens; ties go to the lowest
robot index. A disabled robot's contact point is never recorded.
"""

from __future__ import annotations

import numpy as np

from swarm_env import _kernels


class SwarmMemory:
    """Personal and global bests of N robots in d dimensions."""

    def __init__(self, n_robots: int, dims: int = 2) -> None:
        self.personal_best = np.zeros((n_robots, dims))
        self.personal_best_cost = np.full(n_robots, np.inf)
        self.global_best = np.zeros(dims)
        self.global_best_cost = np.inf
        self.global_best_index = 0

    def reset(self, positions: np.ndarray, costs: np.ndarray) -> None:
        """Start from the robots' first measurements."""
        self.personal_best[:] = positions
        self.personal_best_cost[:] = costs
        self._update_global()

    def update(self, positions: np.ndarray, costs: np.ndarray, operational: np.ndarray) -> None:
        """Record the new measurements of the operational robots (eq. 4), then eq. 5."""
        if _kernels.memory_kernel is not None:  # the same updates, compiled
            i = _kernels.memory_kernel(positions, costs, operational, self.personal_best,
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
