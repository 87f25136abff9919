"""One command-line dialect (selfd/cli/): --help everywhere, typed `key=value` options in Hydra's
grammar, one name for one thing, the sweep's views of its cells, tab completion through the
console script, Ctrl-C as one line, and the sweep bar that names what runs."""
from __future__ import annotations

import importlib
import os
import shutil
import signal
import subprocess
import sys

import pytest

from selfd.cli import base
from selfd.cli import sweep as sweep_cli
from selfd.cli.preview import PreviewArgs
from selfd.data.prepare import PrepareArgs
from selfd.errors import SelfdError

SCRIPTS = {"sweep": "selfd-sweep", "train": "selfd-train", "evaluate": "selfd-evaluate", "report": "selfd-report",
           "export": "selfd-export", "prepare": "selfd-prepare", "preview": "selfd-preview", "cache": "selfd-cache",
           "measure": "selfd-measure-vo"}


def main_of(name: str):
    return importlib.import_module(f"selfd.cli.{name}").main


@pytest.mark.parametrize("name", sorted(SCRIPTS))
def test_every_command_honours_help(name, run_cli):
    code, out, err = run_cli(main_of(name), "--help")
    assert (code, err) == (0, "")
    assert f"    {SCRIPTS[name]} " in out  # an example
    assert any(part in out for part in ("options (key=default)", "config groups", "Configuration groups",
                                        "positional arguments"))


def prepare_args(argv: list[str]) -> PrepareArgs:
    return base.parse(PrepareArgs, argv, keys={"image_size": "size"}, old={"size": "image_size"})


def test_options_are_typed_in_hydras_grammar():
    args = prepare_args(["source=waymo", "image_size=[48,32]", "samples=5", "root=null", "scale=1", "out=123",
                         "overwrite=true"])
    assert args.size == (48, 32) and args.samples == 5 and args.root is None and args.overwrite is True
    assert isinstance(args.scale, float) and args.out == "123"  # a string option keeps the text


@pytest.mark.parametrize("argv, message", [
    (["samples=abc"], "samples=abc: expected an integer or null"),
    (["image_size=48x32"], "image_size=48x32: expected a list of integers"),
    (["size=48x32"], "size=48x32: this option is now image_size="),  # the old spelling names the new one
    (["colour=red"], "unknown option 'colour'; known: "),
    (["split=train,val"], "split=train,val: one value per option"),
    (["source"], "argument 'source': expected key=value"),
    (["--verbose"], "unknown flag '--verbose'; flags: --help, --cfg job"),
])
def test_bad_options_are_one_line(argv, message):
    with pytest.raises(SelfdError) as e:
        prepare_args(argv)
    assert str(e.value).startswith(message) and "\n" not in str(e.value)


def test_help_and_cfg_job_of_a_dataclass_command(capsys):
    with pytest.raises(SystemExit) as e:
        base.parse(PreviewArgs, ["--help"], "selfd-preview: a contact sheet.")
    out = capsys.readouterr().out
    assert e.value.code == 0 and out.startswith("selfd-preview: a contact sheet.")
    assert "  scenes=12" in out and "# one frame from each of this many scenes" in out
    with pytest.raises(SystemExit):
        base.parse(PreviewArgs, ["image_size=[48,32]", "--cfg", "job"])
    assert "image_size: [48,32]\n" in capsys.readouterr().out


@pytest.mark.parametrize("name, argv, new", [("preview", ["preset=web"], "source="),
                                              ("report", ["tables=conf/table"], "table_dir="),
                                              ("train", ["data=nuscenes_boston"], "source=nuscenes_boston")])
def test_old_spellings_name_the_new_key(name, argv, new, run_cli):
    code, _, err = run_cli(main_of(name), *argv)
    assert code == 2 and err.count("\n") == 1 and new in err


@pytest.mark.parametrize("name, argv", [("sweep", ["table=pseudo_labeling"]), ("cache", ["gc", "table=pseudo_labeling"])])
def test_table_without_plus_says_what_to_type(name, argv, run_cli):
    code, _, err = run_cli(main_of(name), *argv)
    assert code == 2 and err.endswith("type +table=pseudo_labeling\n") and err.count("\n") == 1


def test_sweep_shows_each_cell_and_runs_nothing(tmp_path, capsys):
    where = [f"cache_dir={tmp_path}/cache", f"tracking_uri=sqlite:///{tmp_path}/mlflow.db"]
    sweep_cli.command(["+table=architecture", "profile=smoke", "rows=[blind,bev_none]", *where, "--show-rows"])
    rows = capsys.readouterr().out
    assert rows.count("# architecture ") == 2 and "# architecture bev_none/seed0 (cell " in rows
    assert "\n  blind: blind/" in rows and "\n  train: train/" in rows
    sweep_cli.command(["+table=architecture", "profile=smoke", "rows=[bev_none]", *where, "--cfg", "job"])
    configs = capsys.readouterr().out
    assert configs.startswith("# architecture bev_none/seed0") and "\nsource: nuscenes_boston\n" in configs
    assert "profile: {name: smoke" in configs or "  name: smoke" in configs
    assert not (tmp_path / "mlflow.db").exists() and not (tmp_path / "cache").exists()


def test_train_cfg_job_and_a_bad_value(tmp_path, capsys):
    from selfd.cli import train
    assert train.command(["--cfg", "job", "source=argoverse", "profile=smoke", f"cache_dir={tmp_path}"]) is None
    assert "\nsource: argoverse\n" in capsys.readouterr().out and not any(tmp_path.iterdir())
    with pytest.raises(SelfdError, match=r"^train.lr='abc': expected a number"):
        train.command(["train.lr=abc", "profile=smoke", f"cache_dir={tmp_path}"])


@pytest.mark.skipif(shutil.which("selfd-sweep") is None, reason="console scripts not installed (pip install -e .)")
def test_tab_completion_through_the_console_script():
    install = subprocess.run(["selfd-sweep", "-sc", "install=bash"], capture_output=True, text=True, timeout=300)
    assert install.returncode == 0 and install.stdout.rstrip().endswith("-F hydra_bash_completion selfd-sweep")
    env = dict(os.environ, COMP_LINE="selfd-sweep +table=arch", COMP_POINT="24")
    query = subprocess.run(["selfd-sweep", "-sc", "query=bash"], capture_output=True, text=True, env=env, timeout=300)
    assert query.returncode == 0 and query.stdout.split() == ["+table=architecture"]


# The child is selfd-sweep's main, saying "ready" as its command starts, so the signal lands in the
# command's own start (loading Hydra, torch, composing the cells) and not in Python's start-up.
CHILD = ("import signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "  # xdist workers ignore SIGINT
         "from selfd.cli import base, sweep; "
         "base.run(lambda argv: [print('ready', file=sys.stderr, flush=True), sweep.command(argv)])")


@pytest.mark.parametrize("delay", [0.0, 1.5])
def test_ctrl_c_early_is_one_line(delay, tmp_path):
    import time
    argv = ["+table=architecture", "profile=smoke", f"cache_dir={tmp_path}/cache",
            f"tracking_uri=sqlite:///{tmp_path}/mlflow.db", f"hydra.run.dir={tmp_path}/out"]
    child = subprocess.Popen([sys.executable, "-c", CHILD, *argv], stderr=subprocess.PIPE, stdout=subprocess.PIPE,
                             text=True)
    assert child.stderr.readline() == "ready\n"
    time.sleep(delay)
    child.send_signal(signal.SIGINT)
    out, err = child.communicate(timeout=300)
    lines = [ln for ln in err.replace("\r", "\n").splitlines() if ln.strip()]
    assert child.returncode == 130 and lines[-1] == "interrupted", (out, err)
    assert "Traceback" not in err and lines.count("interrupted") == 1


def test_ctrl_c_mid_stage_with_worker_processes_is_one_line(tmp_path):
    """A terminal's Ctrl-C reaches the whole process group while two spawned workers train: the
    parent ends them and says `interrupted`; no worker's traceback, no "leaked semaphore" warning."""
    from test_sweep import _wait_for, count

    from selfd.stages import Cache
    argv = ["+table=architecture", "profile=smoke", "runtime.threads=1", "rows=[bev_none,bev_speed]",
            "targets=[nuscenes_singapore]", "train.epochs=50", "executor=processes", "executor.workers=2",
            f"cache_dir={tmp_path}/cache", f"tracking_uri=sqlite:///{tmp_path}/mlflow.db", f"hydra.run.dir={tmp_path}/out"]
    child = subprocess.Popen([sys.executable, "-c", CHILD, *argv], stderr=subprocess.PIPE, stdout=subprocess.PIPE,
                             text=True, start_new_session=True)
    cache = Cache(tmp_path / "cache")
    _wait_for(lambda: count(cache, "started", "train") == 2, child, timeout=240)
    os.killpg(child.pid, signal.SIGINT)
    out, err = child.communicate(timeout=120)
    lines = [ln for ln in err.replace("\r", "\n").splitlines() if ln.strip()]
    assert child.returncode == 130 and lines[-1] == "interrupted", (out, err)
    assert "Traceback" not in err and "leaked" not in err and "Warning" not in err, err[-2000:]
    assert count(cache, "computed", "train") == 0  # they were stopped mid-way, not left to finish


def test_the_sweep_bar_names_what_runs_and_weighs_its_eta():
    from selfd.stages import Node
    from selfd.sweep.build import CellPlan
    from selfd.sweep.cells import Cell
    from selfd.sweep.run import STAGE_COST, Progress, StageCounts, stage_names
    prepare, train, evaluate = (Node(s, {"n": i}, label=f"{s} x") for i, s in enumerate(["prepare", "train", "evaluate"]))
    cells = [Cell("architecture", row, 0, {}, CellPlan({"prepare": prepare, role: node}))
             for row, role, node in [("bev_none", "train", train), ("blind", "evaluate", evaluate)]]
    names = stage_names(cells)
    assert names == {prepare.ref: "bev_none · prepare", train.ref: "bev_none · train", evaluate.ref: "blind · evaluate"}
    assert stage_names(cells[:1] + [Cell("harsh", "blind", 0, {}, cells[1].plan)])[evaluate.ref] == "harsh · blind · evaluate"
    progress, counts = Progress([prepare, train, evaluate], names, "sweep architecture"), StageCounts()
    assert progress.bar.total == STAGE_COST["prepare"] + STAGE_COST["train"] + STAGE_COST["evaluate"]
    progress.finished(prepare, True, counts)  # a cache hit takes no time: its cost leaves the bar
    assert (progress.bar.n, progress.bar.total) == (0, STAGE_COST["train"] + STAGE_COST["evaluate"])
    progress.started(train)
    assert progress.bar.desc == "sweep architecture: bev_none · train (2/3)"
    progress.finished(train, False, counts)
    assert progress.bar.n == STAGE_COST["train"] > 10 * STAGE_COST["evaluate"]
    progress.close()
