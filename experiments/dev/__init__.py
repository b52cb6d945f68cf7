"""experiments.dev: development probes, each a ``python -m experiments.dev.NAME`` command.

- ``compile_cost``: compile time, HLO size and run time of the environment's step program.
- ``prune_benchmark``: the observer's pruning against the full computation, paired A/B.
- ``first_action``: how a trained value agent ranks the first action against the planner.
- ``gpu_check.sh``: a short check of physim on an NVIDIA GPU (devices, speed, a short training).
"""
