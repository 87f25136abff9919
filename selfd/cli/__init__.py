"""The top floor: every command-line entry point, one module per command (docs/ARCHITECTURE.md,
Layers). Library packages never import this package; it imports them.

    selfd-sweep     selfd/cli/sweep.py     paper tables as sweeps, logged to MLflow
    selfd-train     selfd/cli/train.py     one planner through the sweep's stages and cache
    selfd-evaluate  selfd/cli/evaluate.py  one planner on one dataset
    selfd-report    selfd/cli/report.py    run exports + mlflow.db -> reports/
    selfd-export    selfd/cli/export.py    FINISHED runs -> reports/runs/<profile>/<table>/
    selfd-prepare   selfd/cli/prepare.py   a world preset or a real dataset -> a prepared store
    selfd-preview   selfd/cli/preview.py   a contact sheet of a world preset
    selfd-cache     selfd/cli/cache.py     see, prune and check the stage cache
    selfd-measure-vo selfd/cli/measure.py  the VO's error against the world's truth

The dialect they share is in selfd/cli/base.py. This package imports nothing at import time,
so Ctrl-C while Python starts a command is already one line.
"""
