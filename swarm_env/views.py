"""Single-agent Gymnasium views of the swarm, registered with ``gymnasium.make``.

Gymnasium's registry holds single-agent :class:`gymnasium.Env` classes, so the multi-robot
:class:`~swarm_env.env.SwarmEnv` is offered there through two views (importing ``swarm_env``
registers them):

* ``gymnasium.make("swarm_env/SwarmCentral-v0", **env_kwargs)`` — :class:`SwarmCentral`: one
  agent commands every robot at once (a centralized controller).
* ``gymnasium.make("swarm_env/SwarmOneLearner-v0", teammates="adapted_rpso_dvc", learner=0,
  **env_kwargs)`` — :class:`SwarmOneLearner`: one learning robot among teammates run by a
  scripted case of :mod:`baselines.cases`.

Every other keyword goes to :class:`~swarm_env.env.SwarmEnv` unchanged (``n_robots``,
``dynamics``, ``max_steps``, ``scenario``, every course field, ``config=``, ``course=``,
``sensors=`` …), so a bad one raises the swarm env's own :class:`~swarm_env.config.ConfigError`
naming it. N is ``n_robots`` and D the per-robot observation size (``obs_dim``, 37 by default;
the layout is ``env.unwrapped.swarm.obs_layout``, see :mod:`swarm_env.env`).

**SwarmCentral-v0**

=================  ============================================================================
Action space       ``Box((N·2,), float32)``: robot i's commanded velocity u[k+1] (m/s, world
                   frame) in entries 2i, 2i + 1; each pair within ±``max_speed`` (3 m/s) and
                   saturated by magnitude by the env. The entries of a robot that has finished
                   (collided on an earlier step) are ignored, whatever they hold.
Observation space  ``Box(-inf, inf, (N·D,), float32)``: robot i's observation in entries
                   [i·D, (i + 1)·D). The slot of a robot that finished on an earlier step is all
                   zeros; a live robot never reads zero on every sector distance (an empty
                   sector reads the 3 m range), so a zero slot is recognisable. On the step a
                   robot collides its slot still holds that step's real observation.
Reward             the sum over robots of the swarm env's per-robot rewards this step:
                   ``progress_weight`` · (cost[k] − cost[k+1]), minus ``collision_penalty`` for
                   each robot that collides on this step (finished robots add 0)
Starting state     the swarm env's: robots at rest in the start square, ≥ 2 m apart
Episode end        terminated when every robot has collided; truncated when the swarm env's
                   time limit (``max_steps`` controller steps, 750) ends it with a robot live
Info               flat: the swarm metrics (``fitness`` (eq. 42), ``n_collided``,
                   ``n_operational``, ``collided_fraction``, ``layers_passed`` and the
                   scenario's extra fields), ``collided`` and ``live`` ((N,) bool arrays) and
                   ``cost`` ((N,) float, the distance of each robot to the source)
=================  ============================================================================

**SwarmOneLearner-v0**

=================  ============================================================================
Action space       ``Box(-max_speed, max_speed, (2,), float32)``: the learner's velocity
                   command (m/s), saturated by magnitude like every robot's
Observation space  ``Box(-inf, inf, (D,), float32)``: the learner's own observation
Learner            robot ``learner`` (default 0, i.e. ``robot_0``); every other robot is a
                   teammate run by the scripted case ``teammates`` (default
                   ``"adapted_rpso_dvc"``, any name of :data:`baselines.cases.ALL_CASES`, or a
                   :class:`~swarm_env.policy.Policy` instance) on its own observation
Reward             the learner's reward in the swarm env (progress minus the collision penalty)
Starting state     the swarm env's
Episode end        terminated when the learner collides; truncated when the swarm episode
                   ends with the learner live (its time limit). Teammates that collide leave
                   the swarm and the episode goes on.
Info               flat: the swarm metrics as above, the learner's ``collided`` and ``cost``,
                   and ``teammates_live`` (how many teammates are still operational)
=================  ============================================================================

Seeding (both views): ``reset(seed=s)`` seeds the swarm env's streams with s
(:mod:`swarm_env.streams`) and, in the one-learner view, resets the teammates' policy to its
own policy stream of s (the stream :func:`swarm_env.policy.rollout` gives a scripted case), so
the same seed and the same actions give the same episode, bit for bit. ``reset()`` without a
seed continues every stream; ``np_random`` is the swarm env's own start-sampling generator (the
views draw nothing themselves).

Rendering: ``render_mode="rgb_array"`` or ``"human"``, drawn by the swarm env.

Version history: v0 — the two views above (swarm env v0, the paper's course by default).
"""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium
import numpy as np
from gymnasium import spaces

from swarm_env.env import SwarmEnv
from swarm_env.policy import Policy, act

__all__ = ["CENTRAL_ID", "DEFAULT_TEAMMATES", "ONE_LEARNER_ID", "SwarmCentral",
           "SwarmOneLearner", "register"]

CENTRAL_ID = "swarm_env/SwarmCentral-v0"
ONE_LEARNER_ID = "swarm_env/SwarmOneLearner-v0"
DEFAULT_TEAMMATES = "adapted_rpso_dvc"


def _metadata() -> dict[str, Any]:
    return {"render_modes": list(SwarmEnv.metadata["render_modes"]),
            "render_fps": SwarmEnv.metadata["render_fps"]}


class _SwarmView(gymnasium.Env):
    """What both views share: the wrapped swarm env, seeding, rendering, the flat metrics."""

    metadata = _metadata()

    def __init__(self, render_mode: str | None = None, **env_kwargs: Any) -> None:
        self.swarm = SwarmEnv(render_mode=render_mode, **env_kwargs)
        self.render_mode = render_mode
        self.n_robots = self.swarm.n_robots
        self.obs_dim = self.swarm.obs_dim

    def _reset_swarm(self, seed: int | None,
                     options: dict[str, Any] | None) -> tuple[dict[str, np.ndarray], dict]:
        super().reset(seed=seed)
        observations, infos = self.swarm.reset(seed=seed, options=options)
        # The view draws nothing itself: its generator is the swarm env's start stream (the
        # same construction as gymnasium's seeding.np_random, on SeedSequence(seed)).
        self._np_random = self.swarm._np_random
        return observations, infos

    def _metrics(self) -> dict[str, Any]:
        return self.swarm.swarm_metrics().to_dict()

    def render(self) -> np.ndarray | None:
        """Draw the swarm (see :meth:`swarm_env.env.SwarmEnv.render`)."""
        return self.swarm.render()

    def close(self) -> None:
        self.swarm.close()


class SwarmCentral(_SwarmView):
    """One agent commands every robot (``swarm_env/SwarmCentral-v0``; module docstring)."""

    def __init__(self, render_mode: str | None = None, **env_kwargs: Any) -> None:
        super().__init__(render_mode=render_mode, **env_kwargs)
        n, d = self.n_robots, self.obs_dim
        robot = self.swarm.action_space(self.swarm.possible_agents[0])
        self.action_space = spaces.Box(np.tile(robot.low, n), np.tile(robot.high, n),
                                       (n * robot.shape[0],), np.float32)
        self.observation_space = spaces.Box(-np.inf, np.inf, (n * d,), np.float32)
        self._finished = np.zeros(n, dtype=bool)

    def _flat(self, observations: dict[str, np.ndarray]) -> np.ndarray:
        obs = np.zeros((self.n_robots, self.obs_dim), dtype=np.float32)
        index = self.swarm.agent_name_mapping
        for agent, row in observations.items():
            obs[index[agent]] = row
        return obs.reshape(-1)

    def _info(self) -> dict[str, Any]:
        live = np.zeros(self.n_robots, dtype=bool)
        live[[self.swarm.agent_name_mapping[a] for a in self.swarm.agents]] = True
        return {**self._metrics(), "collided": self._finished.copy(), "live": live,
                "cost": self.swarm.cost.copy()}

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Start a swarm episode; ``options={"positions": (N, 2)}`` places the robots."""
        observations, _ = self._reset_swarm(seed, options)
        self._finished[:] = False
        return self._flat(observations), self._info()

    def step(self, action: Any) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        """Command every live robot; the commands of finished robots are dropped."""
        a = np.asarray(action)
        if a.shape != self.action_space.shape:
            raise ValueError(f"action must have shape {self.action_space.shape} "
                             f"(N = {self.n_robots} robots x 2), got {a.shape}")
        commands = a.reshape(self.n_robots, 2)
        index = self.swarm.agent_name_mapping
        actions = {agent: commands[index[agent]] for agent in self.swarm.agents}
        observations, rewards, terms, truncs, _ = self.swarm.step(actions)
        for agent, done in terms.items():
            if done:
                self._finished[index[agent]] = True
        truncated = any(truncs.values())
        terminated = not self.swarm.agents and not truncated
        reward = float(sum(rewards.values()))
        return self._flat(observations), reward, terminated, truncated, self._info()


class SwarmOneLearner(_SwarmView):
    """One learning robot among scripted teammates (``swarm_env/SwarmOneLearner-v0``).

    Args:
        teammates: the scripted case of every other robot (a name of
            :data:`baselines.cases.ALL_CASES`, built by :func:`baselines.cases.make_policy`
            with Table 1's parameters), or a :class:`~swarm_env.policy.Policy`.
        learner: the learning robot's index, 0 ≤ learner < N.
        render_mode, **env_kwargs: as :class:`~swarm_env.env.SwarmEnv`.
    """

    def __init__(self, teammates: str | Policy = DEFAULT_TEAMMATES, learner: int = 0,
                 render_mode: str | None = None, **env_kwargs: Any) -> None:
        super().__init__(render_mode=render_mode, **env_kwargs)
        if (isinstance(learner, bool) or not isinstance(learner, int | np.integer)
                or not 0 <= learner < self.n_robots):
            raise ValueError(f"learner must be a robot index in [0, {self.n_robots}), "
                             f"got {learner!r}")
        self.learner = int(learner)
        self.learner_agent = self.swarm.possible_agents[self.learner]
        if isinstance(teammates, str):
            # baselines builds on swarm_env: imported here, not at module level
            from baselines.cases import make_policy

            self.teammates: Policy = make_policy(teammates, self.swarm)
        elif isinstance(teammates, Policy):
            self.teammates = teammates
        else:
            raise ValueError(f"teammates must be a case name or a Policy, got {teammates!r}")
        self.action_space = self.swarm.action_space(self.learner_agent)
        self.observation_space = spaces.Box(-np.inf, np.inf, (self.obs_dim,), np.float32)
        self._observations: dict[str, np.ndarray] = {}
        self._seeded = False

    def _info(self, collided: bool) -> dict[str, Any]:
        live = sum(a != self.learner_agent for a in self.swarm.agents)
        return {**self._metrics(), "collided": collided,
                "cost": float(self.swarm.cost[self.learner]), "teammates_live": live}

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Start a swarm episode and reset the teammates' policy stream with the same seed."""
        observations, _ = self._reset_swarm(seed, options)
        if seed is not None or not self._seeded:
            self.teammates.reset(seed=seed)  # unseeded: continue the stream once seeded
            self._seeded = seed is not None
        self._observations = observations
        return observations[self.learner_agent], self._info(False)

    def step(self, action: Any) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        """The learner's command plus the teammates' scripted ones, one controller step."""
        if self.learner_agent not in self.swarm.agents:
            raise RuntimeError("step() called after the learner's episode ended; call reset()")
        mates = [a for a in self.swarm.agents if a != self.learner_agent]
        actions = act(self.teammates, self._observations, mates)
        actions[self.learner_agent] = action
        observations, rewards, terms, truncs, _ = self.swarm.step(actions)
        self._observations = observations
        me = self.learner_agent
        terminated, truncated = bool(terms[me]), bool(truncs[me])
        return (observations[me], float(rewards[me]), terminated, truncated,
                self._info(terminated))


def register() -> None:
    """Register both views with Gymnasium's registry (once; ``import swarm_env`` calls it)."""
    for env_id, entry in ((CENTRAL_ID, "SwarmCentral"), (ONE_LEARNER_ID, "SwarmOneLearner")):
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=f"swarm_env.views:{entry}")
