"""The swarm's shared PSO memory and its communication: personal bests and the global best
(eqs. 4–5), how stored costs age, and who hears whom.

Every controller step each operational robot measures the cost at its position; a strictly
lower cost replaces its personal best y (copied, so that y − x is exactly 0 for a robot at its
best and sgn(y − x) = 0, SPEC section 7). A disabled robot's contact point is never recorded.

==================  =========================================================================
option              behaviour (:class:`~swarm_env.config.MemoryConfig`)
==================  =========================================================================
``memory``          ``"static"`` (default, the paper's PSO): a stored cost never changes, so
                    in a changing cost field (a moving source) the bests go stale — costs are
                    measured only at a robot's own position (Problem 3). ``"decay"``: before
                    each step's measurements every stored personal-best cost is multiplied by
                    e^(λΔt) (λ = ``memory_decay``), so an old best loses to a fresh
                    measurement after a while; λ = 0 is the static memory exactly. An aged
                    cost stops at :data:`AGED_COST_CAP` (1e30), far above any reading and
                    finite in the float32 observation (a disabled robot's best ages forever)
``comm_range``      ``None`` (default, the paper): y_g is the best personal best of the whole
                    swarm, disabled robots included, the same for every robot; ties go to the
                    lowest robot index. r_c ≥ 0: robot i's y_g is the best personal best among
                    the robots whose true centres lie within r_c of its own (itself always
                    included; disabled robots still transmit)
``comm_delay``      k = 0 (default): what a robot receives is current. k > 0: the personal
                    bests it receives from the others are those of k steps ago (within range
                    at that time), their costs aged by e^(λkΔt) under ``"decay"`` so they
                    compare with its own current one; until the first messages arrive (k steps
                    after the reset) a robot knows only its own best
==================  =========================================================================

Observation fields: ``personal_best`` (2), ``personal_best_cost`` (1), ``global_best`` (2),
``global_best_cost`` (1) — the global best as each robot received it. The attributes
``global_best`` / ``global_best_cost`` / ``global_best_index`` are always the whole swarm's
best (what the renderer marks), whatever each robot received.

A scenario may pin y_g (``goal``: "move to a location by setting y_g as that location"): with
``pinned_global_best`` every robot receives that point at cost ``pinned_cost``; the personal
bests still follow eq. 4.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence

import numpy as np

from swarm_env import _jit
from swarm_env.config import MemoryConfig
from swarm_env.layout import Field

__all__ = ["SwarmMemory"]


class SwarmMemory:
    """Personal and global bests of N robots in d dimensions (see the module docstring).

    Args:
        n_robots: N.
        dims: d.
        config: the memory mode, decay λ, communication range and delay (default the paper's:
            static, unlimited, instantaneous).
        dt: the controller period Δt in s (the decay factor is e^(λΔt) per step).
        pinned_global_best: a point every robot receives as y_g (the ``goal`` scenario), or
            None.
        pinned_cost: the cost reported with the pinned y_g.
    """

    fields = (
        Field("personal_best", 2, "y: the robot's best position so far (eq. 4)"),
        Field("personal_best_cost", 1, "its cost"),
        Field("global_best", 2, "y_g: the swarm's best personal best (eq. 5)"),
        Field("global_best_cost", 1, "its cost"),
    )

    def __init__(self, n_robots: int, dims: int = 2, config: MemoryConfig | None = None,
                 dt: float = 1.0, pinned_global_best: Sequence[float] | None = None,
                 pinned_cost: float = 0.0) -> None:
        self.config = config = config or MemoryConfig()
        self.personal_best = np.zeros((n_robots, dims))
        self.personal_best_cost = np.full(n_robots, np.inf)
        self.global_best = np.zeros(dims)
        self.global_best_cost = np.inf
        self.global_best_index = 0
        # the global best as every robot received it: one row per robot (the observation)
        self._received = np.zeros((n_robots, dims))
        self._received_cost = np.full((n_robots, 1), np.inf)
        self._decay = config.mode == "decay"
        self._growth = math.exp(float(config.decay) * float(dt))  # e^(λΔt), 1.0 for λ = 0
        self._range = None if config.comm_range is None else float(config.comm_range)
        self._delay = int(config.comm_delay)
        self._local = self._range is not None or self._delay > 0
        self._delayed_growth = self._growth ** self._delay if self._decay else 1.0
        # (personal_best, personal_best_cost, locations) of the last k + 1 steps
        self._history: deque[tuple[np.ndarray, np.ndarray, np.ndarray]] = deque(
            maxlen=self._delay + 1)
        self._pinned = (None if pinned_global_best is None
                        else np.array(pinned_global_best, dtype=np.float64).reshape(dims))
        self._pinned_cost = float(pinned_cost)

    @property
    def needs_locations(self) -> bool:
        """Whether :meth:`update` needs the robots' true centres (limited communication)."""
        return self._local

    def reset(self, positions: np.ndarray, costs: np.ndarray,
              locations: np.ndarray | None = None) -> None:
        """Start from the robots' first measurements (``locations``: true centres, needed
        with a limited ``comm_range`` or a ``comm_delay``)."""
        self.personal_best[:] = positions
        self.personal_best_cost[:] = costs
        self._history.clear()
        self._update_global()
        self._share(locations)

    def update(self, positions: np.ndarray, costs: np.ndarray, operational: np.ndarray,
               locations: np.ndarray | None = None) -> None:
        """Age the stored costs (``"decay"``), record the new measurements of the operational
        robots (eq. 4), then each robot's y_g (eq. 5, within range and delay)."""
        if self._decay:
            self.personal_best_cost[:] = age_costs(self.personal_best_cost, self._growth)
        if _update_kernel is not None:  # the same updates, compiled
            i = _update_kernel(positions, costs, operational, self.personal_best,
                               self.personal_best_cost)
            self._set_global(i)
        else:
            self._update_numpy(positions, costs, operational)
        self._share(locations)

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
        if not self._local:  # unlimited, instantaneous: everyone receives the swarm's best
            self._received[:] = self.global_best
            self._received_cost[:] = self.global_best_cost

    def _share(self, locations: np.ndarray | None) -> None:
        """Each robot's received y_g: the pinned point, or the best personal best it heard."""
        if self._local:
            self._share_local(locations)
        if self._pinned is not None:
            self._received[:] = self._pinned
            self._received_cost[:] = self._pinned_cost

    def _share_local(self, locations: np.ndarray | None) -> None:
        if locations is None:
            raise ValueError("a limited comm_range or a comm_delay needs the robots' locations")
        self._history.append((self.personal_best.copy(), self.personal_best_cost.copy(),
                              np.array(locations, dtype=np.float64)))
        own = self.personal_best_cost
        if len(self._history) <= self._delay:  # nothing has arrived yet
            self._received[:] = self.personal_best
            self._received_cost[:, 0] = own
            return
        best, cost, where = self._history[0]  # sent k steps ago (k = 0: now)
        self._received[:], self._received_cost[:, 0] = heard_best(
            self.personal_best, own, best, cost, where, self._range, self._delayed_growth)

    def observe(self) -> tuple[np.ndarray, ...]:
        """The blocks of :attr:`fields`, (N, size) float64 each."""
        n = len(self.personal_best_cost)
        return (self.personal_best, self.personal_best_cost.reshape(n, 1), self._received,
                self._received_cost)


# An aged cost stops growing here: far above any cost a reading gives, it has lost to every
# fresh one long before, and it stays finite in the float32 observation (e^(λΔt) per step would
# reach inf there after ~88/(λΔt) steps, in float64 after ~709/(λΔt)).
AGED_COST_CAP = 1e30


def age(cost, growth):  # noqa: ANN001, ANN201
    """A stored cost aged by ``growth`` (e^(λΔt) a step, e^(λkΔt) for a best sent k steps
    ago), at most :data:`AGED_COST_CAP` (the same numbers below it)."""
    return min(cost * growth, AGED_COST_CAP)


def age_costs(costs: np.ndarray, growth: float) -> np.ndarray:
    """:func:`age` of every cost (the NumPy paths'). A capped cost times the growth may be inf
    before the cap takes it back: no overflow is reported."""
    with np.errstate(over="ignore"):
        return np.minimum(costs * growth, AGED_COST_CAP)


def heard_best(own_best: np.ndarray, own_cost: np.ndarray, best: np.ndarray,
               cost: np.ndarray, where: np.ndarray, comm_range: float | None,
               delayed_growth: float) -> tuple[np.ndarray, np.ndarray]:
    """``(y_g (N, 2), its cost (N,))`` each robot receives under limited or delayed
    communication: the best of its own current best (``own_best``, ``own_cost``) and the bests
    ``best``/``cost`` the robots sent from ``where`` (comm_delay steps ago), those within
    ``comm_range`` of it there (None: all), their costs times ``delayed_growth``; the first on
    ties (the lowest index, as eq. 5's argmin). :meth:`SwarmMemory._share_local`'s table, and
    the batched env's NumPy path's per env."""
    n = len(own_cost)
    heard = np.ones((n, n), dtype=bool)
    if comm_range is not None:
        d = where[:, None, :] - where[None, :, :]
        heard = np.hypot(d[..., 0], d[..., 1]) <= comm_range
    table = np.where(heard, age_costs(cost, delayed_growth)[None, :], np.inf)
    index = np.arange(n)
    table[index, index] = own_cost  # a robot knows its own best now
    g = np.argmin(table, axis=1)
    mine = g == index
    return np.where(mine[:, None], own_best, best[g]), table[index, g]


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
age_kernel = _jit.jit(age, inline=True)
