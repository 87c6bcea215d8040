"""Benchmarks of swarm_env's step rate (not part of the env's API).

``python -m benchmarks.step_rate [--out DIR] [--quick] [--repeats R] [--profile]`` times the
default env in both dynamics modes (random actions, a small fixed command, the DVC policy)
interleaved with its floor — the same pymunk world stepped without the env, with and without a
minimal NumPy sensing pass (:mod:`benchmarks.floor`) — and PettingZoo peers (mpe2
``simple_spread_v3``, ``pistonball_v6``) when the ``bench`` extra is installed; then scaling to
300 robots and the memory of 10,000 resets. It writes ``DIR/step_rate.json`` and
``DIR/step_rate.md`` (default ``results/bench``).
"""
