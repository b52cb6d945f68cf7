"""experiments: the command-line scripts (train, evaluate, reproduce, render, benchmark, ...).

They write run folders, reports, figures and measurement logs. experiments is the top layer:
it may import agents, physim and physim.physics; no package of the project imports it.
"""
