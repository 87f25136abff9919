"""Tables -> cells -> a stage graph -> an executor -> MLflow (DESIGN.md section 9).

The only package that knows Hydra (selfd.sweep.config). `python -m selfd.sweep +table=<name>`.
"""
