"""Same key, same result: a smoke cell's training twice (fresh caches, a process whose generators
were drawn from in between) gives bit-identical weights on the CPU, a label stage the same
labels, and `selfd-cache` verifies, sizes and prunes entries."""
from __future__ import annotations

import json
import random
import shutil

import numpy as np
import pytest
import torch

from selfd.cli.cache import command
from selfd.errors import SelfdError
from selfd.stages import Cache, Node, StageContext
from selfd.stages.cache import OWNER
from selfd.stages.label import labels_digest
from selfd.stages.train import HISTORY, state_digest, weights_digest
from selfd.sweep.cells import expand

# one architecture cell at smoke size, cut to 8 frames in batches of 4 (two steps)
CELL = ["+table=architecture", "profile=smoke", "rows=[bev_command_speed]", "profile.samples.train=8",
        "profile.batch_size=4"]
CTX = StageContext(device="cpu", prepare_workers=1, threads=1)


@pytest.fixture(autouse=True)
def no_figure(monkeypatch):
    """The what-if figure is a record beside the labels (not in labels_digest): skip its matplotlib."""
    monkeypatch.setattr("selfd.stages.label.plot_whatif", lambda frames, labels, path: None)


def _draw_from_every_generator() -> None:
    torch.rand(3), np.random.rand(3), random.random()


@pytest.fixture(scope="module")
def cell(tmp_path_factory):
    """(train node, its prepare node, a cache holding the prepared store)."""
    plan = expand(CELL)[0].plan
    train, = (n for n in plan.nodes.values() if n.stage == "train")
    data = Cache(tmp_path_factory.mktemp("data"))
    data.ensure(plan.nodes["prepare.nuscenes_boston.train"], CTX)
    return train, plan.nodes["prepare.nuscenes_boston.train"], data


def fresh_cache(tmp_path, name: str, data: Cache, prepare: Node) -> Cache:
    """A new cache holding a copy of the prepared store: identical data, nothing else."""
    cache = Cache(tmp_path / name)
    shutil.copytree(data.path(prepare.ref), cache.path(prepare.ref))
    return cache


@pytest.fixture(scope="module")
def trained(cell, tmp_path_factory):
    """Two caches in which the same train node was computed."""
    train, prepare, data = cell
    root = tmp_path_factory.mktemp("twice")
    caches = []
    with torch.random.fork_rng():
        for name in ("first", "second"):
            _draw_from_every_generator()  # what ran before in the process must not matter
            caches.append(fresh_cache(root, name, data, prepare))
            assert caches[-1].ensure(train, CTX) is False
    return caches


def test_training_twice_gives_bit_identical_weights(cell, trained):
    train = cell[0]
    first, second = (weights_digest(c.path(train.ref)) for c in trained)
    assert first == second
    for cache in trained:  # recorded in the cache manifest and the entry's history
        assert cache.manifest(train.ref)["digest"] == first
        assert json.loads((cache.path(train.ref) / HISTORY).read_text())["weights_sha256"] == first
        assert not (cache.path(train.ref) / OWNER).exists()


def test_weights_digest_sees_one_bit_and_no_layout():
    weights = {"a": torch.arange(6, dtype=torch.float32).reshape(2, 3), "n": torch.tensor(3)}
    flipped = dict(weights, a=weights["a"].clone())
    flipped["a"].view(torch.int32)[0, 0] ^= 1  # the last mantissa bit of one value
    assert state_digest(flipped) != state_digest(weights)
    assert state_digest({"a": weights["a"].t().contiguous().t(), "n": weights["n"]}) == state_digest(weights)
    assert state_digest(dict(reversed(weights.items()))) == state_digest(weights)


def label_node(train: Node, prepare: Node) -> Node:
    labeler = {"name": "whatif_uniform", "queries": 3, "seed": 5}
    return Node("label", {"labeler": labeler}, {"frames": prepare.ref, "teacher": train.ref})


def test_label_stage_twice_gives_the_same_labels_and_verify_says_so(cell, trained, capsys):
    train, prepare, _ = cell
    node = label_node(train, prepare)
    for cache in trained:
        _draw_from_every_generator()
        cache.ensure(node, CTX)
    first, second = (labels_digest(c.path(node.ref)) for c in trained)
    assert first == second == trained[0].manifest(node.ref)["digest"]
    assert command(["verify", f"label/{node.key[:8]}", f"cache_dir={trained[0].root}"]) == 0
    out = capsys.readouterr().out.strip()
    assert out.startswith(f"{node.ref}: match (digest {first[:16]}, recomputed in ") and "\n" not in out


def test_verify_says_mismatch_for_a_changed_entry(cell, trained, capsys):
    train, prepare, _ = cell
    node = label_node(train, prepare)
    cache = trained[1]
    manifest = cache.path(node.ref) / "manifest.json"
    record = json.loads(manifest.read_text())
    manifest.write_text(json.dumps(record | {"digest": "0" * 64}))  # as if the entry were altered
    assert command(["verify", node.ref, f"cache_dir={cache.root}"]) == 1
    out = capsys.readouterr().out.strip()
    assert out.startswith(f"{node.ref}: mismatch (the entry changed") and "\n" not in out
    manifest.write_text(json.dumps(record))


@pytest.mark.parametrize("argv, message", [
    (["verify", "nostage/abc"], "expected <stage>/<key prefix>"),
    (["verify", "train/ffff"], "no complete entry with key ffff"),
    (["verify", "train/0", "colour=red"], "unknown option 'colour'"),
    (["du", "cache_dir=/proc/no/such"], "no such folder"),
    (["gc", "profile=smoke"], "no table given"),
    (["shrink"], "invalid choice"),
])
def test_bad_input_is_one_selfd_error(argv, message, tmp_path):
    argv = argv + ([f"cache_dir={tmp_path}"] if argv[0] == "verify" else [])
    with pytest.raises(SelfdError, match=message):
        command(argv)


def test_du_lists_each_stage_and_the_total(trained, capsys):
    assert command(["du", f"cache_dir={trained[0].root}"]) == 0
    rows = [line.split() for line in capsys.readouterr().out.splitlines()]
    assert rows[0][0] == "stage" and rows[-1][0] == "total" and {"prepare", "train"} <= {r[0] for r in rows}
    assert int(rows[-1][1]) == sum(int(r[1]) for r in rows[1:-1]) >= 2  # complete entries


def test_gc_keeps_what_the_table_references_and_resume_state(cell, tmp_path, capsys):
    train, prepare, _ = cell
    cache = Cache(tmp_path)
    unused, stale = cache.path("label/" + "a" * 20), cache.path("prepare/.tmp-" + "b" * 20)
    resume = cache.path(f"train/.tmp-{train.key}")  # a referenced training's resume point
    for folder in (cache.path(train.ref), cache.path(prepare.ref), unused, stale, resume):
        folder.mkdir(parents=True)
    for entry in (cache.path(train.ref), cache.path(prepare.ref), unused):
        (entry / "manifest.json").write_text("{}")
    (resume / "last.pt").write_bytes(b"resume state")
    argv = ["gc", *CELL, f"cache_dir={tmp_path}"]
    assert command(argv + ["--dry-run"]) == 0
    assert "would remove 2 " in capsys.readouterr().out and unused.is_dir() and stale.is_dir()
    assert command(argv) == 0
    assert capsys.readouterr().out.splitlines()[-1].startswith("removed 2 ")
    assert not unused.exists() and not stale.exists()
    assert all(p.is_dir() for p in (cache.path(train.ref), cache.path(prepare.ref), resume))
