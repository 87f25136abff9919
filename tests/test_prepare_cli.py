"""`python -m selfd.data.prepare` on tiny datasets in the published on-disk formats (fixtures_real):
real data is read by its adapter (never replaced by the world preset of the same name), the
manifest says where it came from, and every fault is one `error:` line with exit status 2."""
from __future__ import annotations

import json
import shutil
import sys

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from fixtures_real import (LEFT_TURN, NuScene, write_argoverse1, write_argoverse2, write_nuscenes,
                           write_video, write_waymo)
from selfd.cli import base as cli
from selfd.cli import prepare
from selfd.data.adapters import argoverse, nuscenes, video, waymo
from selfd.data.adapters.common import listing
from selfd.data.store import Store

SIZE = (80, 45)


def nuscenes_data(root):
    write_nuscenes(root, [NuScene("scene-0001"), NuScene("scene-0002", drive=LEFT_TURN),
                          NuScene("scene-0003", location="singapore-onenorth")])
    return ["split=nuscenes_boston"], lambda: nuscenes.iter_samples(root, split="nuscenes_boston", image_size=SIZE)


def argoverse1_data(root):
    write_argoverse1(root / "train1", "log-straight")
    write_argoverse1(root / "train1", "log-left", drive=LEFT_TURN)
    return [], lambda: argoverse.iter_samples(root, image_size=SIZE)


def argoverse2_data(root):
    write_argoverse2(root / "sensor" / "train", "log-av2")
    return [], lambda: argoverse.iter_samples(root, image_size=SIZE)


def waymo_data(root):
    write_waymo(root, "seg-straight")
    write_waymo(root, "seg-left", drive=LEFT_TURN, time_of_day="Night", weather="rain")
    return [], lambda: waymo.iter_samples(root, image_size=SIZE)


def video_data(root):
    write_video(root / "a.mp4", seconds=2.0)
    write_video(root / "sub" / "b.mp4", seconds=1.0)
    return [], lambda: video.iter_samples(root, image_size=SIZE)


DATASETS = {"nuscenes": ("nuscenes", nuscenes_data), "argoverse1": ("argoverse", argoverse1_data),
            "argoverse2": ("argoverse", argoverse2_data), "waymo": ("waymo", waymo_data),
            "video": ("video", video_data)}


def assert_same_samples(store: Store, expected: list) -> None:
    assert len(store) == len(expected) > 0
    for i, want in enumerate(expected):
        got = store[i]
        np.testing.assert_array_equal(got.image, want.image)
        assert got.meta == want.meta and got.command == want.command
        assert got.speed == np.float32(want.speed)
        for a, b in ((got.waypoints, want.waypoints), (got.agents, want.agents)):
            assert (a is None) == (b is None)
            if a is not None:
                np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("name", DATASETS)
def test_real_data_through_the_cli_is_the_adapters(name, tmp_path, run_cli):
    source, make = DATASETS[name]
    root = tmp_path / name
    extra, adapter_samples = make(root)
    out = tmp_path / "out"
    status, stdout, err = run_cli(prepare.main, f"source={source}", f"root={root}", f"out={out}",
                                  "image_size=[80,45]", *extra)
    assert status == 0 and not err.strip().startswith("error")
    store = Store(out)
    assert stdout.startswith(f"wrote {out}: {len(store)} samples from {source} data at {root}")
    assert_same_samples(store, list(adapter_samples()))
    files = sum(p.is_file() for p in root.rglob("*"))
    assert store.origin == {"kind": "adapter", "name": source, "root": str(root), "files": files,
                            "listing_digest": listing(root)[1]}
    assert json.loads((out / "manifest.json").read_text())["origin"] == store.origin


def test_a_world_preset_records_preset_and_seed(tmp_path, run_cli):
    out = tmp_path / "w"
    status, stdout, _ = run_cli(prepare.main, "source=waymo", "samples=2", "image_size=[48,32]", "workers=1",
                                "seed=3", f"out={out}")
    assert status == 0 and "from world preset waymo (seed 3)" in stdout
    assert Store(out).origin == {"kind": "world", "name": "waymo", "root": None, "files": None,
                                 "listing_digest": None, "seed": 3}


def test_listing_digest_names_paths_and_sizes_not_the_root(tmp_path):
    write_waymo(tmp_path / "a", "seg")
    shutil.copytree(tmp_path / "a", tmp_path / "b")
    assert listing(tmp_path / "a") == listing(tmp_path / "b")
    with open(tmp_path / "b" / "stats" / "seg.parquet", "ab") as f:
        f.write(b"x")
    assert listing(tmp_path / "a")[1] != listing(tmp_path / "b")[1]
    (tmp_path / "b" / "stats" / "seg.parquet").rename(tmp_path / "b" / "stats" / "seh.parquet")
    assert listing(tmp_path / "a")[0] == listing(tmp_path / "b")[0] == 4


def _rewrite(path, edit):
    rows = pq.read_table(path).to_pylist()
    edit(rows)
    pq.write_table(pa.Table.from_pylist(rows), path)


def _nan_pose(rows):
    rows[4]["[VehiclePoseComponent].world_from_vehicle.transform"] = [float("nan")] * 16


def _argoverse_without_poses(root):
    write_argoverse1(root, "log-1")
    shutil.rmtree(write_argoverse1(root, "log-2") / "poses")


def _nuscenes_corrupt_jpeg(root):
    write_nuscenes(root, [NuScene("scene-0001")])
    sorted((root / "samples" / "CAM_FRONT").glob("*.jpg"))[1].write_bytes(b"\xff\xd8garbage\xff\xd9")


FAULTS = {  # name: (source, extra options, make the faulty dataset at root, the error line holds)
    "waymo_without_stats": ("waymo", [], lambda r: (write_waymo(r, "seg"), (r / "stats" / "seg.parquet").unlink()),
                            "stats/seg.parquet: missing Waymo stats component for segment seg"),
    "waymo_nan_pose": ("waymo", [], lambda r: _rewrite(write_waymo(r, "seg") / "vehicle_pose" / "seg.parquet",
                                                      _nan_pose), "vehicle_pose/seg.parquet: NaN or missing ego pose"),
    "waymo_corrupt_parquet": ("waymo", [], lambda r: (write_waymo(r, "seg") / "camera_image" / "seg.parquet")
                              .write_bytes(b"PAR1 nonsense"), "camera_image/seg.parquet: not a readable parquet"),
    "argoverse_log_without_poses": ("argoverse", [], _argoverse_without_poses, "log-2: Argoverse log without poses"),
    "nuscenes_corrupt_jpeg": ("nuscenes", ["split=nuscenes_boston"], _nuscenes_corrupt_jpeg, ".jpg: corrupt JPEG"),
    "nuscenes_unknown_split": ("nuscenes", ["split=train"], lambda r: write_nuscenes(r, [NuScene("scene-0001")]),
                               "unknown nuScenes split 'train'"),
    "root_not_a_folder": ("waymo", [], lambda r: None, "data: not a directory"),
}


@pytest.mark.parametrize("name", FAULTS)
def test_a_faulty_dataset_is_one_error_line(name, tmp_path, run_cli):
    source, extra, make, message = FAULTS[name]
    root, out = tmp_path / "data", tmp_path / "out"
    make(root)
    status, stdout, err = run_cli(prepare.main, f"source={source}", f"root={root}", f"out={out}",
                                  "image_size=[80,45]", *extra)
    assert status == 2 and "wrote" not in stdout
    assert err.startswith("error: ") and err.count("\n") == 1 and message in err, err
    assert not out.exists() and not list(tmp_path.glob("out.tmp-*"))


@pytest.mark.parametrize("argv, message", [
    (["source=nuscenes_boston", "root=ROOT"], "source=nuscenes_boston is a world preset and reads no root="),
    (["source=web", "root=ROOT"], "source=web is a world preset and reads no root="),
    (["source=nuscenes"], "source=nuscenes needs root=<path to the dataset>"),
    (["source=video"], "source=video needs root=<path to the dataset>"),
    (["source=waymo", "kind=adapter"], "source=waymo needs root=<path to the dataset> (kind=adapter: real data only)"),
    (["source=waymo", "root=ROOT", "kind=world"], "kind=world but source=waymo root="),
    (["source=waymo", "kind=real"], "kind=real: expected world or adapter"),
    (["source=kitti"], "unknown source 'kitti'"),
])
def test_an_ambiguous_or_contradictory_source_is_one_error_line(argv, message, tmp_path, run_cli):
    argv = [a.replace("ROOT", str(tmp_path)) for a in argv]
    status, stdout, err = run_cli(prepare.main, *argv, f"out={tmp_path / 'out'}")
    assert status == 2 and err.startswith("error: ") and err.count("\n") == 1 and message in err, err
    assert not (tmp_path / "out").exists()


def test_unreadable_videos_are_a_counted_skip(tmp_path, run_cli):
    write_video(tmp_path / "v" / "a.mp4", seconds=1.0)
    (tmp_path / "v" / "b.mp4").write_bytes(b"\x00" * 1000)
    status, stdout, _ = run_cli(prepare.main, "source=video", f"root={tmp_path / 'v'}",
                                f"out={tmp_path / 'out'}", "image_size=[80,45]")
    assert status == 0 and "skipped 1 unreadable video file(s), e.g. " in stdout
    assert len(Store(tmp_path / "out")) == 2


# --- data=real sweeps at the smoke profile (tests/test_sweep.py's helpers) -------------------

@pytest.fixture(scope="module")
def real_roots(tmp_path_factory) -> list[str]:
    """data=real overrides pointing at a tiny copy of every dataset."""
    root = tmp_path_factory.mktemp("real")
    write_nuscenes(root / "nuscenes", [NuScene("scene-0001"), NuScene("scene-0002", drive=LEFT_TURN),
                                       NuScene("scene-0003", location="singapore-onenorth")])
    write_argoverse1(root / "argoverse" / "train1", "log-av1")
    write_argoverse2(root / "argoverse" / "sensor" / "train", "log-av2")
    write_waymo(root / "waymo", "seg-straight")
    write_waymo(root / "waymo", "seg-left", drive=LEFT_TURN, time_of_day="Night", weather="rain")
    write_video(root / "web" / "a.mp4", seconds=2.0)
    return ["data=real", *(f"data.roots.{n}={root / n}" for n in ("nuscenes", "argoverse", "waymo", "web"))]


def stores(cache_dir) -> list[Store]:
    return [Store(p / "store") for p in sorted((cache_dir / "prepare").iterdir()) if p.is_dir()]


def test_a_data_real_sweep_reads_every_adapter(real_roots, tmp_path, monkeypatch):
    """Table 7 (prepare and count, no training) on nuScenes, Argoverse 1+2 and Waymo, and the
    web frames (video) of the SelfD rows."""
    from test_sweep import SMOKE, no_half_entries, sweep
    from selfd.stages import Cache
    from selfd.sweep.cells import expand
    from selfd.sweep.config import Composer
    from selfd.sweep.run import Settings, run_nodes
    monkeypatch.chdir(tmp_path)
    counts = sweep(["+table=harsh_statistics", *SMOKE, *real_roots])
    assert not counts.failed and len(counts.logged) == 5
    got = {cell.row: metrics for cell, metrics in counts.logged}
    assert {k: got["waymo"][f"waymo/all/{k}"] for k in ("total_scenes", "night_scenes", "rainy_scenes")} == {
        "total_scenes": 2, "night_scenes": 1, "rainy_scenes": 1}
    # a folder of real video records no conditions: its clips are counted, its night scenes are not
    assert got["web"]["web/all/total_scenes"] == 1 and "web/all/night_scenes" not in got["web"]
    assert got["argoverse"]["argoverse/all/total_scenes"] == 2  # one Argoverse 1 and one Argoverse 2 log
    assert got["nuscenes_singapore"]["nuscenes_singapore/all/total_scenes"] == 1
    overrides = ["+table=pseudo_labeling", "rows=[pretrained_vo]", *SMOKE, *real_roots]
    compose = Composer()
    web = expand(overrides, compose)[0].plan.nodes["prepare.web.train"]
    assert not run_nodes([web], Settings.from_config(compose(overrides))).failures
    names = {(s.origin["kind"], s.origin["name"]) for s in stores(tmp_path / "cache")}
    assert names == {("adapter", "nuscenes"), ("adapter", "argoverse"), ("adapter", "waymo"), ("adapter", "video")}
    no_half_entries(Cache(tmp_path / "cache"))


@pytest.mark.slow  # a ResNet trained and evaluated on four targets: 30 s to 2 min on a busy 2-core machine
def test_a_data_real_sweep_trains_on_waymo_and_evaluates_everywhere(real_roots, tmp_path, monkeypatch):
    from test_sweep import SMOKE, sweep
    monkeypatch.chdir(tmp_path)
    trained = sweep(["+table=initial_dataset", "rows=[waymo/bev_planner]", *SMOKE, *real_roots])
    assert not trained.failed and len(trained.logged) == 1
    assert {f"{t}/all/ade" for t in ("waymo", "argoverse", "nuscenes_boston", "nuscenes_singapore")} <= set(
        trained.logged[0][1])
    assert all(s.origin["kind"] == "adapter" for s in stores(tmp_path / "cache"))


def test_data_real_refuses_a_world_preset_and_an_unset_root(real_roots, tmp_path, monkeypatch):
    from test_sweep import SMOKE
    from selfd.sweep.cells import expand
    from selfd.sweep.config import Composer, ConfigError
    from selfd.sweep.run import Settings, ordered_nodes, run_nodes
    monkeypatch.chdir(tmp_path)
    overrides = ["+table=harsh_statistics", "rows=[waymo]", *SMOKE, *real_roots,
                 "data.datasets.waymo.source=nuscenes_boston"]  # a world preset in a real-data table
    compose = Composer()
    counts = run_nodes(ordered_nodes(expand(overrides, compose)), Settings.from_config(compose(overrides)))
    assert len(counts.failures) == 3 and counts.computed == 0  # both prepares, so the statistics too
    assert "source=nuscenes_boston is a world preset and reads no root=" in str(counts.failures[0][1])
    assert not stores(tmp_path / "cache")
    with pytest.raises(ConfigError, match=r"has no root: set it with data\.roots\.waymo=<path>"):
        expand(["+table=harsh_statistics", *SMOKE, *real_roots, "data.roots.waymo=null"], compose)
    with pytest.raises(ConfigError, match=r"set it with data\.val_roots\.argoverse=<path>"):
        expand(["+table=harsh_statistics", *SMOKE, *real_roots, "data.val_roots.argoverse=null"], compose)


def test_the_reports_data_note_names_the_real_roots():
    import pandas as pd
    from selfd.report.render import setting_notes
    runs = pd.DataFrame({"params.data.roots.nuscenes": ["/d/ns"] * 2, "params.data.roots.waymo": ["None"] * 2,
                         "params.data.val_roots.nuscenes": ["/d/ns"] * 2,
                         "params.data.val_roots.argoverse": ["/v/av", "/v/av2"]})
    assert setting_notes("paper", "real", runs) == [
        "Data: real datasets read from nuscenes=/d/ns, val_roots.argoverse=/v/av|/v/av2."]
