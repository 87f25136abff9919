"""The stage cache: content keys, compute once, completion marker, locks, resume, and the
statistics stage. Toy stages keep these fast; the real ones run in tests/test_sweep.py."""
from __future__ import annotations

import json
import multiprocessing
import os
import random
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch

from selfd.errors import SelfdError
from selfd.stages import MANIFEST, METRICS, Cache, Node, StageContext, stage
from selfd.process import locked
from selfd.stages.cache import OWNER
from selfd.stages.statistics import clip_truth, rig_spread, scene_counts, with_clip_truth

CTX = StageContext()
CALLS: list[str] = []


@stage("toy", version="1")
def toy_stage(config, inputs, out, ctx):
    CALLS.append(config["name"])
    text = config["name"] + "".join((p / "value.txt").read_text() for p in inputs.values())
    (out / "value.txt").write_text(text)
    if config.get("fail"):
        raise SelfdError("toy: asked to fail")
    if config.get("interrupt"):
        raise KeyboardInterrupt


@stage("toy_random", version="1", seed="run.seed")
def toy_random(config, inputs, out, ctx):
    """Records a draw of every global generator."""
    (out / "value.txt").write_text(f"{torch.rand(1).item()} {np.random.rand()} {random.random()}")


@stage("toy_resumable", version="1", resumable=True)
def toy_resumable(config, inputs, out, ctx):
    """Dies after writing a partial file the first time; the second attempt sees it."""
    if config.get("fail"):
        raise SelfdError("toy_resumable: failed before writing anything")
    partial = out / "partial.txt"
    if not partial.exists():
        partial.write_text("half")
        raise KeyboardInterrupt  # like a kill: nothing after this runs
    (out / "value.txt").write_text("resumed from " + partial.read_text())


@stage("toy_memory", version="1")
def toy_memory(config, inputs, out, ctx):
    """Holds config["mb"] MiB for a moment."""
    held = np.ones(config["mb"] << 20, np.uint8)
    (out / "value.txt").write_text(str(int(held[-1])))


def events(cache: Cache, event: str) -> list[dict]:
    return [e for e in cache.events() if e["event"] == event]


def test_key_depends_on_config_inputs_and_version(monkeypatch):
    a, b = Node("toy", {"name": "a"}), Node("toy", {"name": "a"}, label="other label")
    assert a.key == b.key and a == b and len({a, b}) == 1
    assert Node("toy", {"name": "b"}).key != a.key
    assert Node("toy", {"name": "a"}, {"x": "toy/123"}).key != a.key
    assert Node("toy", {"name": "a", "n": [1, 2]}).key == Node("toy", {"n": [1, 2], "name": "a"}).key
    from selfd.stages import registry
    monkeypatch.setitem(registry.STAGES, "toy", registry.Stage("toy", "2", toy_stage))
    assert Node("toy", {"name": "a"}).key != a.key  # a new code version never reads old results
    with pytest.raises(SelfdError, match="not plain JSON"):
        _ = Node("toy", {"name": object()}).key


def test_every_listed_stage_registers_with_its_listed_module_and_version(monkeypatch):
    from selfd.stages import registry
    from selfd.stages.versions import STAGE_VERSIONS
    for name, (module, version) in STAGE_VERSIONS.items():
        found = registry.get_stage(name)  # imports the module on first use
        assert (found.fn.__module__, found.version) == (module, version) and found.name == name
    key = Node("train", {}).key  # the key reads the listed version, not the module's
    monkeypatch.setitem(registry.STAGE_VERSIONS, "train", (STAGE_VERSIONS["train"][0], "listed-elsewhere"))
    assert Node("train", {}).key != key
    monkeypatch.setitem(registry.STAGE_VERSIONS, "toy", ("tests.test_stages", "1"))
    with pytest.raises(SelfdError, match="'toy'.*version 2.*version 1: make them agree"):
        stage("toy", version="2")(toy_stage)  # a bump beside the code but not in versions.py
    assert registry.get_stage("toy").version == "1"


@pytest.mark.skipif(not Path("/proc/self/clear_refs").exists(), reason="peak memory is read from Linux /proc")
def test_each_stage_records_its_own_peak_memory(tmp_path):
    cache = Cache(tmp_path)
    big, small = Node("toy_memory", {"mb": 300}), Node("toy_memory", {"mb": 1})
    for node in (big, small):  # one process, the big stage first: the small one's peak is its own
        cache.ensure(node, CTX)
    peak = {n: cache.manifest(n.ref)["peak_rss_mb"] for n in (big, small)}
    assert peak[big] > peak[small] + 250
    assert [e["peak_rss_mb"] for e in events(cache, "computed")] == [peak[big], peak[small]]


@stage("toy_digest", version="1", digest_version="2")
def toy_digest(config, inputs, out, ctx):
    (out / "value.txt").write_text(config["name"])


def test_verify_compares_a_recorded_digest_only_when_the_same_digest_function_made_it(tmp_path):
    from selfd.cache import verify
    cache, node = Cache(tmp_path), Node("toy_digest", {"name": "a"})
    cache.ensure(node, CTX)
    path = cache.path(node.ref) / MANIFEST
    record = json.loads(path.read_text())
    assert record["digest_version"] == "2" and verify(cache, node.ref).match
    path.write_text(json.dumps(record | {"digest": "0" * 64}))  # the entry changed since it was made
    assert not verify(cache, node.ref).match
    older = {k: v for k, v in record.items() if k != "digest_version"} | {"digest": "0" * 64}
    path.write_text(json.dumps(older))  # made by digest function 1: its digest means nothing now
    found = verify(cache, node.ref)
    assert found.match and found.recorded is None


def test_a_closed_loop_result_s_digest_leaves_out_the_episodes_wall_times(tmp_path):
    from selfd.stages.closed_loop import EPISODES, results_digest
    (tmp_path / METRICS).write_text(json.dumps({"all": {"sr": 50.0}}))
    digests = []
    for seconds, outcome in ((1.5, "success"), (9.0, "success"), (1.5, "collision")):
        (tmp_path / EPISODES).write_text(json.dumps([{"outcome": outcome, "policy_seconds": seconds,
                                                      "sim_seconds": 2 * seconds}]))
        digests.append(results_digest(tmp_path))
    assert digests[0] == digests[1] != digests[2]


def test_compute_once_then_hit_and_inputs_are_read(tmp_path):
    cache, CALLS[:] = Cache(tmp_path), []
    up = Node("toy", {"name": "up"})
    down = Node("toy", {"name": "down"}, {"up": up.ref})
    with pytest.raises(SelfdError, match="is not computed"):
        cache.ensure(down, CTX)
    assert cache.ensure(up, CTX) is False and cache.ensure(down, CTX) is False
    assert cache.ensure(down, CTX) is True
    assert (cache.path(down.ref) / "value.txt").read_text() == "downup"
    assert CALLS == ["up", "down"]
    assert [e["key"] for e in events(cache, "computed")] == [up.key, down.key]
    manifest = cache.manifest(down.ref)
    assert manifest["inputs"] == {"up": up.ref} and manifest["config"] == {"name": "down"}
    assert cache.find("toy", down.key[:6]) == cache.path(down.ref)


def test_entry_without_manifest_is_recomputed_and_failures_leave_nothing_complete(tmp_path):
    cache, CALLS[:] = Cache(tmp_path), []
    node = Node("toy", {"name": "x"})
    half = cache.path(node.ref)
    half.mkdir(parents=True)
    (half / "value.txt").write_text("half-written")  # what an in-place writer leaves on a kill
    assert not cache.complete(node.ref)
    cache.ensure(node, CTX)
    assert (half / "value.txt").read_text() == "x" and CALLS == ["x"]

    bad = Node("toy", {"name": "y", "fail": True})
    with pytest.raises(SelfdError, match="asked to fail"):
        cache.ensure(bad, CTX)
    assert not cache.complete(bad.ref) and not cache.path(bad.ref).exists()
    assert events(cache, "failed")[0]["key"] == bad.key
    with pytest.raises(KeyboardInterrupt):
        cache.ensure(Node("toy", {"name": "z", "interrupt": True}), CTX)
    with pytest.raises(SelfdError, match="before writing anything"):  # resumable, but nothing to resume
        cache.ensure(Node("toy_resumable", {"name": "e", "fail": True}), CTX)
    assert not list(tmp_path.glob("*/.tmp-*"))  # failures leave no temp dir behind


def test_resumable_stage_continues_its_temp_dir_others_start_clean(tmp_path):
    cache = Cache(tmp_path)
    node = Node("toy_resumable", {"name": "r"})
    with pytest.raises(KeyboardInterrupt):
        cache.ensure(node, CTX)
    assert not cache.complete(node.ref)
    owner = json.loads((cache.path(node.ref).with_name(f".tmp-{node.key}") / OWNER).read_text())
    assert owner["pid"] == os.getpid()  # the kept temp dir says who made it
    cache.ensure(node, CTX)
    assert (cache.path(node.ref) / "value.txt").read_text() == "resumed from half"
    assert [e["resumed"] for e in events(cache, "started")] == [False, True]
    assert not list(cache.path(node.ref).parent.glob(".tmp-*"))

    plain = Node("toy", {"name": "p"})
    stale = cache.path(plain.ref).with_name(f".tmp-{plain.key}")
    stale.mkdir(parents=True)
    (stale / "junk").write_text("from a died attempt")
    cache.ensure(plain, CTX)
    assert not (cache.path(plain.ref) / "junk").exists()
    assert not (cache.path(node.ref) / OWNER).exists() and not (cache.path(plain.ref) / OWNER).exists()


def _died_attempt(cache: Cache, stage: str, key: str, *files: str) -> Path:
    """The temp dir a SIGKILLed worker leaves: its owner record (a pid now gone) and its files."""
    tmp = cache.root / stage / f".tmp-{key * 20}"
    tmp.mkdir(parents=True)
    (tmp / OWNER).write_text(json.dumps({"pid": 2**22 + 1, "host": "gone"}))
    for name in files:
        (tmp / name).write_text("half")
    return tmp


def test_temp_dirs_of_dead_owners_are_swept_resume_state_and_live_ones_kept(tmp_path):
    cache = Cache(tmp_path)
    empty, partial, live = (_died_attempt(cache, "toy", k, *f) for k, f in [("1", ()), ("2", ("v",)), ("3", ())])
    resume = _died_attempt(cache, "toy_resumable", "4", "partial.txt")
    bare = _died_attempt(cache, "toy_resumable", "5")
    with locked(tmp_path / "toy" / f"{'3' * 20}.lock"):  # a live worker computes that key
        cache.ensure(Node("toy", {"name": "sweeps every stage's folder"}), CTX)
    assert not empty.exists() and not partial.exists() and not bare.exists()
    assert live.is_dir() and (resume / "partial.txt").is_file()


def test_stages_run_seeded_from_their_config_and_leave_the_callers_generators(tmp_path):
    cache, before = Cache(tmp_path), torch.get_rng_state()
    draws = {}
    for name, seed in [("a", 1), ("b", 1), ("c", 2)]:
        node = Node("toy_random", {"name": name, "run": {"seed": seed}})
        cache.ensure(node, CTX)
        draws[name] = (cache.path(node.ref) / "value.txt").read_text()
    assert draws["a"] == draws["b"] != draws["c"]
    assert torch.equal(torch.get_rng_state(), before)
    with pytest.raises(SelfdError, match="run.seed='x' is not an integer seed"):
        cache.ensure(Node("toy_random", {"name": "d", "run": {"seed": "x"}}), CTX)


def _ensure_in_child(root: str, barrier) -> None:
    barrier.wait()
    Cache(root).ensure(Node("toy_slow", {"name": "shared"}), CTX)


@stage("toy_slow", version="1")
def toy_slow(config, inputs, out, ctx):
    import time
    time.sleep(0.5)  # long enough that both workers ask for the key while it is computed
    (out / "pid").write_text(str(os.getpid()))


def test_two_processes_compute_a_shared_key_once(tmp_path):
    mp = multiprocessing.get_context("fork")  # the children see this module's toy stages
    barrier = mp.Barrier(2)
    workers = [mp.Process(target=_ensure_in_child, args=(str(tmp_path), barrier)) for _ in range(2)]
    for w in workers:
        w.start()
    for w in workers:
        w.join(30)
    assert [w.exitcode for w in workers] == [0, 0]
    cache = Cache(tmp_path)
    assert len(events(cache, "started")) == 1 and len(events(cache, "computed")) == 1
    assert len(events(cache, "hit")) == 1
    assert {e["pid"] for e in cache.events()} == {w.pid for w in workers}


def test_scene_counts_count_scenes_not_frames():
    index = pd.DataFrame({
        "dataset": ["a"] * 6, "split": ["train", "train", "train", "val", "val", "val"],
        "scene": [0, 0, 1, 0, 0, 1],
        "time_of_day": ["night", "night", "day", "day", "day", "night"],
        "weather": ["rain", "rain", "clear", "clear", "clear", "clear"]})
    counts = scene_counts(index, {"night": "time_of_day==night", "rainy": "weather==rain"})
    assert counts == {"total_scenes": 4, "night_scenes": 2, "rainy_scenes": 1}
    with pytest.raises(SelfdError, match="column==value"):
        scene_counts(index, {"bad": "no_such_column==1"})
    # handedness is recorded for web clips only: a store without it leaves the count out
    assert "left_scenes" not in scene_counts(index, {"left": "handedness==left"})
    unknown = index.assign(time_of_day="unknown")  # real video: not recorded, so not "no night scene"
    assert "night_scenes" not in scene_counts(unknown, {"night": "time_of_day==night"})


def write_truth(folder, name: str, time_of_day: str, weather: str, handedness: str, fov: float) -> None:
    np.savez(folder / f"{name}.truth.npz", t=np.zeros(2), ego=np.zeros((2, 4)), command=np.zeros(2, np.int8),
             fov_deg=fov, mount_height=1.5, pitch_deg=0.0, time_of_day=time_of_day, weather=weather,
             handedness=handedness)


def test_web_clips_take_their_conditions_and_rig_from_the_truth_files(tmp_path):
    """Web video's index says "unknown"; the world's truth files beside the videos say what a clip is."""
    videos = tmp_path / "store.videos"
    videos.mkdir()
    write_truth(videos, "web_00000", "night", "rain", "left", 50.0)
    write_truth(videos, "web_00001", "day", "clear", "right", 90.0)
    index = pd.DataFrame({"dataset": "web", "split": "web", "scene": ["web_00000.mp4"] * 3 + ["web_00001.mp4"] * 2,
                          "time_of_day": "unknown", "weather": "unknown"})
    clips = with_clip_truth(index, clip_truth(tmp_path / "store"))
    conditions = {"night": "time_of_day==night", "rainy": "weather==rain", "left": "handedness==left"}
    assert scene_counts(clips, conditions) == {"total_scenes": 2, "night_scenes": 1, "rainy_scenes": 1,
                                               "left_scenes": 1}
    assert rig_spread(clips) == {"fov_min": 50.0, "fov_max": 90.0, "mount_min": 1.5, "mount_max": 1.5}
    assert clip_truth(tmp_path / "other") is None and rig_spread(index) == {}  # no videos: the index as it is
    with pytest.raises(SelfdError, match="web_00002.mp4.*truth"):
        with_clip_truth(pd.concat([index, index.assign(scene="web_00002.mp4")]), clip_truth(tmp_path / "store"))


def test_stage_log_lines_are_json(tmp_path):
    cache = Cache(tmp_path)
    cache.ensure(Node("toy", {"name": "j"}), CTX)
    lines = Path(tmp_path, "stage_log.jsonl").read_text().splitlines()
    assert all({"stage", "key", "event", "pid", "time"} <= set(json.loads(line)) for line in lines)
    assert (cache.path(Node("toy", {"name": "j"}).ref) / MANIFEST).is_file()


@stage("toy_copied_in", version="1")
def toy_copied_in(config, inputs, out, ctx):
    """While it computes, a complete entry of its own key appears (a cache copied in by hand)."""
    final = out.with_name(out.name.removeprefix(".tmp-"))
    final.mkdir()
    (final / "value.txt").write_text("copied")
    if config.get("complete"):  # else a copy still under way
        (final / MANIFEST).write_text("{}")
    (out / "value.txt").write_text("computed")


def test_an_entry_copied_in_while_its_key_computes_is_kept_not_an_error(tmp_path):
    cache = Cache(tmp_path)
    node = Node("toy_copied_in", {"complete": True})
    assert cache.ensure(node, CTX) is False
    assert (cache.path(node.ref) / "value.txt").read_text() == "copied"
    assert not cache.temp_dirs("toy_copied_in") and events(cache, "computed")[-1]["kept"]
    half = Node("toy_copied_in", {"complete": False})
    with pytest.raises(SelfdError, match="appeared, incomplete"):
        cache.ensure(half, CTX)
    assert not cache.complete(half.ref) and (tmp_path / "toy_copied_in" / f".tmp-{half.key}" / "value.txt").is_file()
