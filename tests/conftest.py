"""Shared fixtures."""
from __future__ import annotations

import os
import sys
from contextlib import contextmanager

import pytest
import torch


@contextmanager
def torch_threads(n: int):
    """Torch on n threads inside the block (a module fixture's computation, say), as before after it."""
    threads = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


@pytest.fixture
def one_thread():
    """Torch on one thread for the test: deterministic and fair on a shared CPU."""
    with torch_threads(1):
        yield


@pytest.fixture
def run_cli(monkeypatch, capsys):
    """run_cli(main, *argv) -> (exit status, stdout, stderr): a command's console-script main
    (selfd.cli.<command>.main) on argv, in this process: the same path as the installed command,
    without a new interpreter importing torch (seconds per call)."""
    def run(main, *argv: str) -> tuple[int, str, str]:
        monkeypatch.setattr(sys, "argv", ["selfd", *argv])
        try:
            main()
            code = 0
        except SystemExit as e:
            code = e.code or 0
        out = capsys.readouterr()
        return code, out.out, out.err
    return run


@pytest.fixture(scope="module")
def module_sweeps(tmp_path_factory):
    """sweep_in(name, [overrides, ...]) -> ([SweepResult, ...], root): the sweeps run one after
    another in a fresh working directory (its cache and mlflow.db), shared by a module's tests."""
    roots = []

    def sweep_in(name: str, runs: list[list[str]]):
        from test_sweep import sweep
        root = tmp_path_factory.mktemp(name)
        roots.append(root)
        cwd = os.getcwd()
        os.chdir(root)
        try:
            return [sweep(overrides) for overrides in runs], root
        finally:
            os.chdir(cwd)
    return sweep_in


def tables_root(tmp_path_factory, name: str, architecture_yaml: str) -> tuple:
    """(root, uri): a fresh folder whose tables/architecture.yaml is given, and an MLflow URI in it."""
    root = tmp_path_factory.mktemp(name)
    (root / "tables").mkdir()
    (root / "tables" / "architecture.yaml").write_text(architecture_yaml)
    return root, f"sqlite:///{root}/mlflow.db"
