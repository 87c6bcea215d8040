"""RL comparators: stable-baselines3 trained with one policy shared by every robot.

* :mod:`agents.train` — ``python -m agents.train --algo ppo|sac|td3 ...`` and :func:`train`.
* :mod:`agents.envs` — the SuperSuit chain (black death, one SB3 slot per robot), with fixes.
* :mod:`agents.policy` — :class:`ModelPolicy` and :func:`load_model_case`, which
  ``baselines.evaluate --model`` uses to evaluate a model on the baselines' metrics and seeds
  (an RLlib run through :func:`load_rllib_case`).
* :mod:`agents.rllib` — ``agents.train --backend rllib``: RLlib PPO, one shared policy, on
  :mod:`agents.rllib_env`, the episode-end adapter (an RLlib ``MultiAgentEnv``).
* :mod:`agents.compare` — ``python -m agents.compare``: N seeds per algorithm beside the
  scripted cases, IQM and bootstrap intervals from :mod:`agents.stats`.

Nothing heavy is imported here: SB3 and torch load only when a submodule needs them.
"""
