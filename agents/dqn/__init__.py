"""agents.dqn: the Q-learning agents: presets, networks, the belief heads' action features, the
TD learner, replay, exploration and the one compiled training loop.
It imports physim and the shared modules of ``agents`` (evaluation, sharding), never
``agents.mouse``, ``agents.planning`` or ``experiments``.
"""
