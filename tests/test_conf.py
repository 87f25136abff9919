"""conf/: every table composes at every profile and data family; profiles hold the settings
they promise; rows become the right stage configs; overrides merge as documented."""
from __future__ import annotations

import os
import re

import pytest

from selfd.sweep.build import prepare_node
from selfd.sweep.cells import expand
from selfd.sweep.config import CONF_DIR, ConfigError, compose_config, group_options, merge_overrides, table_names

REAL_ROOTS = ["data=real", "data.roots.nuscenes=/data/ns", "data.roots.argoverse=/data/av",
              "data.roots.waymo=/data/wo", "data.roots.web=/data/web"]


@pytest.mark.parametrize("profile", ["smoke", "laptop", "paper"])
def test_every_table_composes(profile):
    assert {"architecture", "harsh_statistics"} <= set(table_names())
    cells = expand(["+table=all", f"profile={profile}"])
    assert {c.table for c in cells} == set(table_names())
    for cell in cells:
        assert cell.plan.nodes and cell.plan.metrics
        assert all(n.key for n in cell.plan.nodes.values())
        assert cell.config["profile"]["name"] == profile


def test_tables_compose_on_real_data_without_touching_it():
    cells = expand(["+table=all", "profile=smoke", *REAL_ROOTS])
    train = cells[0].plan.nodes["prepare.nuscenes_boston.train"]
    assert train.config["source"] == "nuscenes" and train.config["root"] == "/data/ns"
    assert train.config["split"] == "nuscenes_boston"
    assert {c.config["data"]["family"] for c in cells} == {"real"}


def test_real_data_without_a_root_is_one_clear_error():
    with pytest.raises(ConfigError, match="has no root: set it with data.roots"):
        expand(["+table=architecture", "data=real"])


def test_profiles():
    paper = compose_config(["profile=paper"])
    assert paper["model"]["image_size"] == [400, 225] and paper["model"]["backbone"] == "resnet34"
    assert (paper["train"]["batch_size"], paper["train"]["epochs"], paper["train"]["lr"]) == (96, 128, 1e-3)
    assert paper["profile"]["scale"] == 1.0
    laptop = compose_config([])
    assert laptop["profile"]["name"] == "laptop"  # the default
    assert laptop["data"]["family"] == "synthetic" and laptop["executor"]["name"] == "local"
    assert laptop["seeds"] == 1
    smoke = compose_config(["profile=smoke"])
    assert smoke["train"]["epochs"] == 1 and max(smoke["profile"]["samples"].values()) <= 32
    assert smoke["model"]["image_size"] == smoke["profile"]["image_size"]
    assert set(group_options("profile")) == {"smoke", "laptop", "paper"}


def test_paths_are_absolute_from_the_working_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    cfg = compose_config(["profile=smoke"])
    assert cfg["cache_dir"] == str(tmp_path / "cache")
    assert cfg["tracking_uri"] == f"sqlite:///{tmp_path / 'mlflow.db'}"
    text = (CONF_DIR / "config.yaml").read_text()
    assert re.search(r"chdir: false", text) and "${selfd_uid:}" in text  # unique run dirs


def test_architecture_rows_become_the_table_1_variants():
    cells = {c.row: c for c in expand(["+table=architecture", "profile=smoke"])}
    for control in ("blind", "blind_linear"):  # the controls (tests/test_blind.py)
        assert "train" not in cells.pop(control).plan.nodes
    assert list(cells) == ["cil_baseline", "bev_none", "bev_command", "bev_speed", "bev_command_speed",
                           "bev_single_branch"]
    planner = {row: c.plan.nodes["train"].config["planner"] for row, c in cells.items()}
    assert planner["cil_baseline"]["kind"] == "cil" and planner["cil_baseline"]["camera"] == "nuscenes_boston"
    assert planner["bev_single_branch"]["kind"] == "bev_single" and planner["bev_none"]["camera"] is None
    flags = {row: (p["use_command"], p["use_speed"]) for row, p in planner.items()}
    assert flags["bev_none"] == (False, False) and flags["bev_command"] == (True, False)
    assert flags["bev_speed"] == (False, True) and flags["bev_command_speed"] == (True, True)
    # one prepared store per split for the whole table, one model per row
    assert len({c.plan.nodes["prepare.nuscenes_boston.train"].key for c in cells.values()}) == 1
    assert len({c.plan.nodes["train"].key for c in cells.values()}) == 6
    assert set(cells["bev_none"].plan.metrics) == {"nuscenes_singapore", "nuscenes_boston"}


def test_seeds_multiply_cells_of_seeded_tables_only():
    cells = expand(["+table=all", "profile=smoke", "seeds=2", "seed=5"])
    arch = [c for c in cells if c.table == "architecture" and not c.row.startswith("blind")]  # no training
    assert sorted({c.seed for c in arch}) == [5, 6] and len(arch) == 12
    assert len({c.plan.nodes["train"].key for c in arch}) == 12
    assert {c.seed for c in cells if c.table == "harsh_statistics"} == {5}
    assert len({c.key for c in cells}) == len(cells)


def test_an_override_that_changes_a_cell_marks_it_a_variant():
    plain = expand(["+table=architecture", "profile=smoke", "rows=[bev_none]", "runtime.threads=1", "seeds=2"])
    assert [c.reference for c in plain] == [True, True]
    changed = expand(["+table=architecture", "profile=smoke", "rows=[bev_none]", "train.lr=3e-4"])
    assert [c.reference for c in changed] == [False] and changed[0].key != plain[0].key


def test_command_line_overrides_reach_every_row_and_win():
    cells = expand(["+table=architecture", "profile=smoke", "train.epochs=3", "rows=[bev_none]"])
    assert [c.row for c in cells] == ["bev_none"]
    assert cells[0].plan.nodes["train"].config["train"]["epochs"] == 3
    assert merge_overrides(["model=cil", "a=1"], ["model=bev_multi"], ["+a=2"]) == ["model=bev_multi", "+a=2"]


def test_prepare_node_follows_the_profile_and_split():
    cfg = compose_config(["profile=smoke"])
    node = prepare_node(cfg, "nuscenes_singapore", "val")
    assert node.config["size"] == [48, 32] and node.config["samples"] == 8 and node.config["split"] == "val"
    assert os.path.basename(CONF_DIR) == "conf"


def test_shared_compositions_equal_hydra_compositions():
    from hydra import compose
    from omegaconf import OmegaConf

    from selfd.sweep.config import Composer, hydra_session
    overrides = ["+table=architecture", "model=cil", "model.use_speed=false", "targets=[waymo]", "profile=smoke",
                 "train.augment={enabled: false}", "seed=3"]
    composer = Composer()
    composer(["+table=architecture", "profile=smoke", "model=cil"])  # the base the next call shares
    with hydra_session():
        direct = OmegaConf.to_container(compose("config", overrides=overrides), resolve=True)
    assert composer(overrides) == direct
    assert direct["train"]["augment"]["brightness"] == 0.3  # a dict override merges, as in Hydra
    with pytest.raises(ConfigError, match="unknown option 'model.use_sped'; known keys under 'model'"):
        composer(["+table=architecture", "profile=smoke", "model=cil", "model.use_sped=false"])
