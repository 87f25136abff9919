"""The prepared-sample store: round trips, digest, atomic writes, damage detection, Dataset."""
import os
import pickle
import signal
import socket
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from selfd.data.dataset import SampleDataset
from selfd.data.schema import K, Sample
from selfd.data.store import Store, StoreWriter, is_complete
from selfd.errors import SelfdError

W, H = 24, 16
ROOT = Path(__file__).resolve().parents[1]


def make_sample(i: int, labelled: bool = True, n_agents: int | None = 2, smooth: bool = False) -> Sample:
    rng = np.random.default_rng(i)
    if smooth:  # JPEG-friendly: a red-dominant gradient
        ramp = np.linspace(0, 1, W)[None, :, None] * np.array([200, 80, 20]) + 30 + i
        image = np.broadcast_to(ramp, (H, W, 3)).astype(np.uint8)
    else:
        image = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    waypoints = rng.normal(size=(K, 2)).astype(np.float32) if labelled else None
    agents = None if n_agents is None else rng.normal(size=(K, n_agents, 5)).astype(np.float32)
    meta = dict(dataset="syn", split="train" if i % 3 else "val", scene=f"scene-{i // 4}", frame=i,
                timestamp=1.5e15 + i, city="boston", time_of_day=("day", "night")[i % 2],
                weather="clear", labelled=labelled)
    return Sample(image=image, speed=0.5 * i, command=i % 3, waypoints=waypoints, meta=meta,
                  agents=agents)


def mixed_samples(n: int = 10, **kw) -> list[Sample]:
    return [make_sample(i, labelled=i % 4 != 3, n_agents=(None, 0, 1, 3)[i % 4], **kw) for i in range(n)]


def write(path, samples, **kw) -> Store:
    kw = {"source": "test", "config": {"seed": 0}, "image_size": (W, H), "shard_size": 3, **kw}
    with StoreWriter(path, **kw) as w:
        for s in samples:
            w.add(s)
    return Store(path)


def assert_same_labels(got: Sample, want: Sample) -> None:
    assert got.command == want.command and got.speed == pytest.approx(want.speed)
    assert got.meta == want.meta
    if want.waypoints is None:
        assert got.waypoints is None
    else:
        np.testing.assert_array_equal(got.waypoints, want.waypoints)
    if want.agents is None:
        assert got.agents is None
    else:
        assert got.agents.shape == want.agents.shape and got.agents.dtype == np.float32
        np.testing.assert_array_equal(got.agents, want.agents)


def test_raw_round_trip(tmp_path):
    samples = mixed_samples(10)
    store = write(tmp_path / "s", samples)
    assert len(store) == 10 and len(store.manifest["shards"]) == 4
    for i, want in enumerate(samples):
        got = store[i]
        np.testing.assert_array_equal(got.image, want.image)
        assert_same_labels(got, want)
    order = [9, 0, 4, 4, 7]
    np.testing.assert_array_equal(store.images(order), np.stack([samples[i].image for i in order]))
    counts = store.manifest["counts"]
    assert counts["samples"] == 10 and counts["labelled"] == 8
    assert counts["split"] == {"train": 6, "val": 4} and counts["time_of_day"] == {"day": 5, "night": 5}
    assert store.manifest["image_size"] == [W, H] and store.manifest["config"] == {"seed": 0}


def test_jpeg_round_trip_keeps_rgb_order(tmp_path):
    samples = mixed_samples(6, smooth=True)
    store = write(tmp_path / "j", samples, encoding="jpeg", jpeg_quality=95)
    for i, want in enumerate(samples):
        got = store[i]
        assert got.image.shape == (H, W, 3) and got.image.dtype == np.uint8
        assert np.abs(got.image.astype(int) - want.image).mean() < 3  # a channel swap is ~100 off
        assert_same_labels(got, want)
    assert store.images([2, 1]).shape == (2, H, W, 3)


def test_unlabelled_samples(tmp_path):
    store = write(tmp_path / "u", [make_sample(0, labelled=False), make_sample(1)])
    assert store[0].waypoints is None and not store.labelled[0] and store.labelled[1]
    item = SampleDataset(store)[0]
    assert not item["labelled"] and torch.equal(item["waypoints"], torch.zeros(K, 2))
    bad = make_sample(2, labelled=False)
    bad.meta["labelled"] = True
    with pytest.raises(SelfdError, match="labelled"):
        write(tmp_path / "bad", [bad])


def test_digest_depends_on_content_only(tmp_path):
    samples = mixed_samples(7)
    a = write(tmp_path / "a", samples, shard_size=2)
    b = write(tmp_path / "b", samples, shard_size=5, config={"other": 1})
    assert a.digest == b.digest
    samples[5].image[3, 4, 1] ^= 1
    assert write(tmp_path / "c", samples).digest != a.digest
    samples[5].image[3, 4, 1] ^= 1
    samples[2].agents[0, 0, 0] += 1e-3
    assert write(tmp_path / "d", samples).digest != a.digest
    a.verify()
    shard = tmp_path / "a" / "frames-00001.u8"
    data = bytearray(shard.read_bytes())
    data[100] ^= 0xFF  # same size: only the digest can notice
    shard.write_bytes(bytes(data))
    with pytest.raises(SelfdError, match="digest"):
        Store(tmp_path / "a").verify()


def test_exception_inside_with_leaves_nothing(tmp_path):
    path = tmp_path / "s"
    with pytest.raises(RuntimeError):
        with StoreWriter(path, source="t", config={}, image_size=(W, H)) as w:
            w.add(make_sample(0))
            raise RuntimeError("boom")
    assert not path.exists() and list(tmp_path.iterdir()) == []
    with pytest.raises(SelfdError, match=str(path)):
        Store(path)


def test_killed_writer_leaves_no_complete_store(tmp_path):
    path = tmp_path / "s"
    child = textwrap.dedent(f"""
        import itertools, sys
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        from test_store import make_sample, W, H
        from selfd.data.store import StoreWriter
        with StoreWriter({str(path)!r}, source="t", config={{}}, image_size=(W, H), shard_size=8) as w:
            for i in itertools.count():
                w.add(make_sample(i))
                if i == 20:
                    print("writing", flush=True)
    """)
    env = {**os.environ, "PYTHONPATH": f"{ROOT}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    proc = subprocess.Popen([sys.executable, "-c", child], stdout=subprocess.PIPE, text=True, env=env)
    try:
        assert proc.stdout.readline().strip() == "writing"
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    assert any(p.name.startswith("s.tmp-") for p in tmp_path.iterdir())  # it died mid-write
    assert not path.exists() and not is_complete(path)
    with pytest.raises(SelfdError):
        Store(path)
    write(path, mixed_samples(4))  # the next writer of the target sweeps the dead one's temp dir
    assert [p.name for p in tmp_path.iterdir()] == ["s"]


def dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_writer_removes_only_dead_writers_temp_dirs_of_its_target(tmp_path):
    host = socket.gethostname()
    stale = [tmp_path / f"s.tmp-{dead_pid()}-0badf00d-{host}", tmp_path / f"s.tmp-{dead_pid()}-0badf00d"]
    kept = [tmp_path / f"s.tmp-{os.getpid()}-cafecafe-{host}",  # alive
            tmp_path / f"s.tmp-{dead_pid()}-0badf00d-elsewhere.example",  # another host's writer
            tmp_path / f"t.tmp-{dead_pid()}-0badf00d-{host}"]  # another target
    for d in stale + kept:
        d.mkdir()
        (d / "frames-00000.u8").write_bytes(b"x")
    write(tmp_path / "s", mixed_samples(3))
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["s"] + [d.name for d in kept])


def test_origin_is_recorded_and_outside_the_digest(tmp_path):
    samples = mixed_samples(5)
    made_of = {"kind": "adapter", "name": "waymo", "root": "/data/wo", "files": 3, "listing_digest": "ab"}
    a = write(tmp_path / "a", samples, origin=made_of)
    b = write(tmp_path / "b", samples)
    assert a.origin == made_of and b.origin is None and a.digest == b.digest
    with pytest.raises(SelfdError, match="not JSON-serialisable"):
        StoreWriter(tmp_path / "c", source="t", config={}, image_size=(W, H), origin={"root": Path("/x")})
    assert not (tmp_path / "c").exists() and not list(tmp_path.glob("c.tmp-*"))


@pytest.mark.parametrize("damage, name", [
    (lambda d: os.truncate(d / "frames-00001.u8", 100), "frames-00001.u8"),
    (lambda d: os.truncate(d / "agents.npy", 200), "agents.npy"),
    (lambda d: (d / "index.parquet").unlink(), "index.parquet"),
    (lambda d: (d / "index.parquet").write_bytes(b"PAR1 not really"), "index.parquet"),
    (lambda d: (d / "manifest.json").write_text("{not json"), "manifest.json"),
    (lambda d: (d / "manifest.json").write_text('{"format": "x"}'), "manifest.json"),
])
def test_damaged_store_is_refused_naming_the_file(tmp_path, damage, name):
    path = tmp_path / "s"
    write(path, mixed_samples(8))
    damage(path)
    assert not is_complete(path)
    with pytest.raises(SelfdError, match=name) as err:
        Store(path)
    assert "\n" not in str(err.value)


def test_bad_samples_are_refused(tmp_path):
    path = tmp_path / "s"
    wrong_size = make_sample(1)
    wrong_size.image = wrong_size.image[:, :-1]
    wrong_dtype = make_sample(2)
    wrong_dtype.image = wrong_dtype.image.astype(np.float32)
    wrong_plan = make_sample(3)
    wrong_plan.waypoints = np.zeros((K + 1, 2), np.float32)
    wrong_agents = make_sample(4)
    wrong_agents.agents = np.zeros((K, 2, 4), np.float32)
    for bad, what in [(wrong_size, "image"), (wrong_dtype, "image"), (wrong_plan, "waypoints"),
                      (wrong_agents, "agents")]:
        with pytest.raises(SelfdError, match=f"{path}.*{what}"):
            write(path, [make_sample(0), bad])
        assert not path.exists()


def test_dataloader_two_workers_sees_every_index_once(tmp_path):
    store = write(tmp_path / "s", mixed_samples(22), shard_size=5)
    store[3]  # the parent has its shards open when the workers fork
    loader = DataLoader(SampleDataset(store), batch_size=4, num_workers=2, shuffle=True,
                        generator=torch.Generator().manual_seed(0))
    seen = []
    for batch in loader:
        assert batch["image"].dtype == torch.uint8 and batch["image"].shape[1:] == (3, H, W)
        assert batch["waypoints"].shape[1:] == (K, 2) and batch["speed"].dtype == torch.float32
        for row, i in enumerate(batch["index"].tolist()):
            assert torch.equal(batch["image"][row], torch.from_numpy(store.image(i)).permute(2, 0, 1))
            assert batch["command"][row] == store.commands[i]
        seen += batch["index"].tolist()
    assert sorted(seen) == list(range(22))
    subset = SampleDataset(str(tmp_path / "s"), indices=[5, 1])
    assert [subset[j]["index"].item() for j in range(len(subset))] == [5, 1]
    with pytest.raises(SelfdError, match="indices"):
        SampleDataset(store, indices=[22])


def test_frames_are_read_not_mapped(tmp_path):
    """A stage's resident memory must not count the frames it visited (docs/ARCHITECTURE.md "Stores")."""
    store = write(tmp_path / "s", mixed_samples(10))
    store.images(range(10)), [store.image(i) for i in range(10)]
    maps = Path("/proc/self/maps")
    if maps.exists():
        assert ".u8" not in maps.read_text()
    os.truncate(tmp_path / "s" / store.manifest["shards"][-1]["file"], 10)  # damaged after it opened
    with pytest.raises(SelfdError, match=r"frames-0000\d\.u8: truncated"):
        store.images(range(10))


def test_store_pickles_without_its_open_files(tmp_path):
    store = write(tmp_path / "s", mixed_samples(4))
    size = len(pickle.dumps(store))
    store.image(0)
    assert len(pickle.dumps(store)) == size  # frames are not copied into spawned workers
    copy = pickle.loads(pickle.dumps(store))
    np.testing.assert_array_equal(copy.image(2), store.image(2))


def test_existing_store_is_not_overwritten_by_default(tmp_path):
    path = tmp_path / "s"
    first = write(path, mixed_samples(3))
    with pytest.raises(SelfdError, match="overwrite"):
        write(path, mixed_samples(5))
    assert Store(path).digest == first.digest
    second = write(path, mixed_samples(5), overwrite=True)
    assert len(Store(path)) == 5 and second.digest != first.digest
    assert [p.name for p in tmp_path.iterdir()] == ["s"]
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "file").write_text("x")
    with pytest.raises(SelfdError, match="not a complete selfd store"):
        write(tmp_path / "junk", mixed_samples(1), overwrite=True)
