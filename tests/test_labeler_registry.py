"""Labelers are registered classes (selfd/labelers/registry.py): the recipe gives each label node
the inputs its labeler declares, a labeler registered here is found by name and shapes the node
and the labelling, and a planner's input size has one check with one error wherever frames meet
a planner (selfd/core/input_size.py)."""
from __future__ import annotations

import copy
import importlib
import json
import re
from pathlib import Path

import numpy as np
import pytest
import torch
from test_sweep import SMOKE

from selfd.core.input_size import check_input_size
from selfd.data.pseudo import label_table
from selfd.data.schema import K, Sample
from selfd.data.store import Store, StoreWriter
from selfd.errors import SelfdError
from selfd.labelers.config import LabelerConfig
from selfd.labelers.label import label
from selfd.labelers import registry
from selfd.labelers.registry import BUILT_IN, LABELERS, Declared, Labeler, get_labeler, labeler
from selfd.models import PlannerConfig, build_planner
from selfd.stages import Node
from selfd.stages.files import FIGURE
from selfd.sweep import cell_log, recipes
from selfd.sweep.cells import expand

W, H = 64, 36
# the inputs the recipe gives each labeler's node (vo: the odometry node shared by no_whatif and vo)
INPUTS = {"whatif_uniform": {"frames", "teacher"}, "whatif_prior": {"frames", "teacher", "prior"},
          "no_whatif": {"frames", "teacher", "vo"}, "vo": {"frames", "vo"}, "truth": {"frames"}}
TINY = "test_prior_only"

pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def selfd_cells() -> dict:
    """Table 2's SelfD cells at the smoke profile, by row."""
    return {c.row: c for c in expand(["+table=pseudo_labeling", *SMOKE]) if "label.1" in c.plan.nodes}


def declared(name: str) -> set[str]:
    kind = get_labeler(name)
    return ({"frames"} | ({"teacher"} if kind.needs_teacher else set()) | ({"prior"} if kind.needs_prior else set())
            | ({"vo"} if kind.needs_vo else set()))


def test_every_builtin_labeler_is_registered_and_has_its_conf():
    conf = {p.stem for p in (Path(__file__).parents[1] / "conf" / "labeler").glob("*.yaml")}
    assert set(INPUTS) == set(BUILT_IN) and conf == set(INPUTS)
    from selfd.sweep.schema import LABELER_NAMES  # what labeler.name may be, read without torch
    assert LABELER_NAMES == tuple(sorted(conf))
    for name in INPUTS:  # each module imported on first use; its class declares what BUILT_IN says
        kind = get_labeler(name)
        assert kind.name == name and issubclass(kind, Labeler) and LABELERS[name] is kind
        assert Declared.of(kind) == BUILT_IN[name] == registry.declared(name)


def test_a_labeler_that_declares_other_needs_than_built_in_lists_is_refused(monkeypatch):
    class Changed(Labeler):
        needs_vo = True
    monkeypatch.delitem(LABELERS, "truth", raising=False)  # as if its module were being imported
    with pytest.raises(SelfdError, match="'truth'.*make them agree"):
        labeler("truth")(Changed)
    assert "truth" not in LABELERS


def test_the_recipe_builds_each_label_node_from_the_registry(selfd_cells):
    seen = set()
    for row, cell in selfd_cells.items():
        nodes, name = cell.plan.nodes, cell.config["labeler"]["name"]
        node = nodes["label.1"]
        assert set(node.inputs) == declared(name) == INPUTS[name], row
        assert node.inputs["frames"] == nodes["prepare.web.train"].ref
        if "teacher" in node.inputs:
            assert node.inputs["teacher"] == nodes["teacher"].ref
        if "prior" in node.inputs:
            assert node.inputs["prior"] == nodes["prepare.nuscenes_boston.train"].ref
        if "vo" in node.inputs:  # one odometry node of the web frames, whatever the labeler and seed
            assert node.inputs["vo"] == nodes["odometry"].ref == selfd_cells["pretrained_vo"].plan.nodes["odometry"].ref
            assert nodes["odometry"].inputs == {"frames": nodes["prepare.web.train"].ref}
        assert ((node, FIGURE) in cell.plan.artifacts) == get_labeler(name).whatifs, row
        seen.add(name)
    assert seen == set(INPUTS)


@pytest.fixture
def tiny():
    """A labeler registered only for the test: no teacher, the source's (speed, command)s as a
    prior, one label per frame (a straight line at the drawn speed)."""
    @labeler(TINY)
    class PriorOnly(Labeler):
        needs_prior = True
        whatifs = True
        given = None

        def label(self, frames, given, counts):
            type(self).given = given
            n = len(frames)
            speeds, commands = given.prior[0][:n], given.prior[1][:n]
            waypoints = np.zeros((n, frames.horizon, 2), np.float32)
            waypoints[..., 0] = speeds[:, None] * 0.5 * np.arange(1, frames.horizon + 1)
            return label_table(np.arange(n), np.zeros(n), speeds, commands, waypoints, np.full(n, np.nan))
    yield PriorOnly
    LABELERS.pop(TINY)


def write_store(path: Path, n: int, labelled: bool, size=(W, H)) -> Store:
    rng = np.random.default_rng(n)
    with StoreWriter(path, source="test", config={}, image_size=size) as w:
        for i in range(n):
            meta = dict(dataset="web", split="train", scene=f"s{i // 4}", frame=i, timestamp=0.5 * i, city="c",
                        time_of_day="day", weather="clear", labelled=labelled)
            wp = rng.normal(size=(K, 2)).astype(np.float32) if labelled else None
            w.add(Sample(rng.integers(0, 256, (size[1], size[0], 3), dtype=np.uint8), float(i), i % 3, wp, meta))
    return Store(path)


def test_a_registered_labeler_is_found_by_name_and_shapes_the_recipe(tiny, selfd_cells, tmp_path):
    assert get_labeler(TINY) is tiny and TINY in LABELERS
    cell = selfd_cells["finetuned_whatif_uniform"]
    cfg = copy.deepcopy(cell.config)
    cfg["labeler"]["name"] = TINY
    plan = recipes.selfd(cfg, cell.row)
    nodes = plan.nodes
    node = nodes["label.1"]
    assert node.inputs == {"frames": nodes["prepare.web.train"].ref, "prior": nodes["prepare.nuscenes_boston.train"].ref}
    assert node.config["labeler"]["name"] == TINY and (node, FIGURE) in plan.artifacts
    assert cell_log._belongs(node, FIGURE)  # the registry's whatifs, not a "whatif_" name, logs the figure
    # label() hands it what it declared, and only that
    frames, source = write_store(tmp_path / "web", 6, False), write_store(tmp_path / "src", 8, True)
    labels = label("not a teacher", frames, LabelerConfig(name=TINY), tmp_path / "pl", prior=source)
    given = tiny.given
    assert given.teacher is None and given.vo is None and len(given.prior) == 2
    assert len(labels) == len(frames) and labels.manifest["labeler"]["name"] == TINY
    with pytest.raises(SelfdError, match=f"labeler {TINY} needs prior="):
        label(None, frames, LabelerConfig(name=TINY), tmp_path / "x")
    with pytest.raises(SelfdError, match="needs a teacher's sigma"):  # from its declared needs, not its name
        label(None, frames, LabelerConfig(name=TINY, quality_threshold=0.5), tmp_path / "x", prior=source)


def test_unknown_and_clashing_labelers_are_one_clear_error(tiny, selfd_cells):
    message = re.escape(f"unknown labeler 'dvo'; expected one of {', '.join(LABELERS)}")
    with pytest.raises(SelfdError, match=message):
        get_labeler("dvo")
    cfg = copy.deepcopy(selfd_cells["finetuned_whatif_uniform"].config)
    cfg["labeler"]["name"] = "dvo"
    with pytest.raises(SelfdError, match="unknown labeler 'dvo'; expected one of whatif_uniform, "):
        recipes.selfd(cfg, "x")  # when the plan is built, before any stage runs
    with pytest.raises(SelfdError, match="already registered"):
        @labeler(TINY)
        class Other(Labeler):
            pass
    with pytest.raises(SelfdError, match="not a Labeler subclass"):
        labeler("test_not_a_class")(object)


SIZE_ERROR = r"frames are 64x36 but the planner takes 64x32; use the profile the planner was trained at"


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """A planner taking 64x32 and a prepare entry holding a 64x36 labelled store."""
    torch.manual_seed(0)
    entry = tmp_path_factory.mktemp("entry")
    return build_planner(PlannerConfig(backbone="resnet18", image_size=(W, 32), hidden=8)), entry, \
        write_store(entry / "store", 4, True)


def _train(model, entry, store):
    from selfd.stages.train import training_data
    from selfd.train.loop import TrainConfig
    training_data({"loss": {}}, {"data": entry}, TrainConfig(), model.cfg)


def _label(model, entry, store):
    label(model, store, LabelerConfig(queries=1), entry.parent / "labels")


def _evaluate(model, entry, store):
    from selfd.stages.evaluate import score_planner
    score_planner(model, store, {})


def _closed_loop(model, entry, store):
    from selfd.evaluate.closed_loop import planner_policy
    planner_policy(model, "cpu")(np.zeros((H, W, 3), np.uint8), 3.0, 1)


def _cli(model, entry, store):
    from selfd.cli.evaluate import check_size
    (entry.parent / "planner.json").write_text(json.dumps({"image_size": list(model.cfg.image_size)}))
    check_size(entry.parent, {"profile": {"name": "smoke", "image_size": [W, H]}})


@pytest.mark.parametrize("where", [_train, _label, _evaluate, _closed_loop, _cli])
def test_one_input_size_check_and_error_wherever_frames_meet_a_planner(small, where, monkeypatch):
    calls = []
    import selfd.core.input_size as module
    original = module.check_input_size

    def counted(*args, **kw):
        calls.append(args)
        return original(*args, **kw)
    for mod in ("selfd.stages.train", "selfd.labelers.label", "selfd.stages.evaluate", "selfd.evaluate.closed_loop",
                "selfd.cli.evaluate"):
        monkeypatch.setattr(importlib.import_module(mod), "check_input_size", counted)
    with pytest.raises(SelfdError, match=SIZE_ERROR):
        where(*small)
    assert calls, "the place did not check through selfd.core.input_size.check_input_size"


def test_the_size_check_reads_stores_cameras_configs_and_pairs(small):
    model, _, store = small
    check_input_size(store, (W, H))
    check_input_size((W, 32), model)
    check_input_size((W, 32), model.cfg)
    with pytest.raises(SelfdError, match=f"^{re.escape(str(store.path))}: {SIZE_ERROR}"):
        check_input_size(store, model)
    with pytest.raises(SelfdError, match=f"^camera: {SIZE_ERROR}"):
        check_input_size(type("Camera", (), {"width": W, "height": H})(), [W, 32], "camera")
