"""agents.planning: experimenters that simulate the observer's hypotheses to choose an action:
the greedy expected-information-gain planner and proposal + search.
It imports physim and the shared modules of ``agents`` (evaluation, sharding), never
``agents.dqn``, ``agents.mouse`` or ``experiments``.
"""
