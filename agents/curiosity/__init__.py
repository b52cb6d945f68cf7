"""agents.curiosity: the agents that learn from their own predictor instead of the observer:
its config, the windows it predicts, the predictor, its intrinsic rewards, the training loop,
games with its state and the preplay search. It imports physim, the shared modules of
``agents`` and the Q-learning machinery of ``agents.dqn``, never ``experiments``.
"""
