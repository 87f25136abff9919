"""Tables -> cells -> a stage graph -> an executor -> MLflow (docs/ARCHITECTURE.md, From a table to a report).

The only package that knows Hydra (selfd.sweep.config). `python -m selfd.sweep +table=<name>`.
"""
