"""The power section (selfd/report/power.py): variance components of paired differences, the
resolution they imply against the report's own bootstrap, and the seeds or routes needed."""
from __future__ import annotations

import numpy as np
import pytest
from test_closed_loop_lockstep import _closed_loop_runs

from selfd.report.aggregate import runs_to_long, summarize
from selfd.report.intervals import bootstrap, cell
from selfd.report.layouts import BY_NAME
from selfd.report.paired import table_data
from selfd.report.power import components, half_width, needed, power_section


def test_components_recover_seed_scene_and_rest():
    rng = np.random.default_rng(0)
    seeds, scenes = 40, 60
    d = (rng.normal(0, 3.0, (seeds, 1)) + rng.normal(0, 5.0, (1, scenes)) + rng.normal(0, 10.0, (seeds, scenes)))
    seed, scene, rest = components(d)
    assert np.sqrt(seed) == pytest.approx(3.0, rel=0.3) and np.sqrt(scene) == pytest.approx(5.0, rel=0.3)
    assert np.sqrt(rest) == pytest.approx(10.0, rel=0.1)
    assert components(np.zeros((3, 5))) == (0.0, 0.0, 0.0)


def test_the_model_matches_the_reports_bootstrap_and_sizes_by_it():
    rng = np.random.default_rng(1)
    p = rng.uniform(0.1, 0.7, 30)  # a route's success chance
    a, b = ((rng.random((4, 30)) < q) * 100.0 for q in (p, 0.8 * p))
    iv = bootstrap(cell(a, np.ones(a.shape)), cell(b, np.ones(b.shape)))
    model = half_width(components(a - b), 4, 30)
    assert model == pytest.approx((iv.hi - iv.lo) / 2, rel=0.25)  # the residual counted twice, as it does
    parts = [components(a - b)]
    seeds, routes = needed(parts, 4, 30, model / 2)
    assert int(seeds) > 4 and (routes == "none suffices" or int(routes) > 30)
    assert needed([(400.0, 0.0, 0.0)], 4, 30, 1.0)[1] == "none suffices"  # the seeds' share bounds routes


def test_power_section_of_table_5():
    layout = BY_NAME["closed_loop"]
    runs = _closed_loop_runs({"bev_planner": 30.0, "selfd_town1": 40.0, "selfd_town1_2": 40.0})
    data = table_data(layout, summarize(runs_to_long(runs, layout)).drop(columns=["profile", "data"]), runs)
    text = power_section("closed_loop", "smoke, synthetic", data)
    assert "### Power (smoke, synthetic)" in text and "| town2 all " in text and "3 × 25" in text
    assert "seeds for ≤ 6" in text
    assert power_section("pseudo_labeling", "g", data) == ""  # not sized for a difference


def test_world_components_and_the_worlds_a_pooled_effect_needs():
    from selfd.report.power import pooled_half, world_components
    rng = np.random.default_rng(3)
    worlds = [list(w + rng.normal(0, 2.0, 400)) for w in rng.normal(-5.0, 3.0, 30)]
    world, seed = world_components(worlds)
    assert np.sqrt(seed) == pytest.approx(2.0, rel=0.1) and np.sqrt(world) == pytest.approx(3.0, rel=0.35)
    assert world_components([[1.0, 1.0], [1.0, 1.0]]) == (0.0, 0.0)
    assert pooled_half((4.0, 9.0), 3, 3) > pooled_half((4.0, 9.0), 6, 3) > pooled_half((4.0, 9.0), 6, 30)


def test_world_power_section_of_a_pooled_table():
    import pandas as pd
    from selfd.report.aggregate import LONG_COLUMNS
    from selfd.report.paired import TableData, pooled_data
    from selfd.report.power import world_power_section
    rng, worlds = np.random.default_rng(4), []
    for w, shift in enumerate((-0.10, -0.06, -0.08)):  # the headline row's relative gain in each world
        long = pd.DataFrame([("laptop", f"synthetic world {w}", row, str(s), f"{row}-{w}-{s}", "waymo", "all", "ade",
                              1.0 * (1 + (shift if row == "finetuned_whatif_uniform" else 0)) + rng.normal(0, 0.01))
                             for row in ("bev_planner", "finetuned_whatif_uniform") for s in range(3)],
                            columns=LONG_COLUMNS)
        worlds.append(TableData(summarize(long).drop(columns=["profile", "data"]), long))
    text = world_power_section("pseudo_labeling", "laptop, synthetic pooled", pooled_data(worlds))
    assert "### Power over world draws (laptop, synthetic pooled)" in text and "| waymo " in text and "3 × 3" in text
    effect = float(text.splitlines()[-1].split("|")[3])  # the mean effect over the worlds, %
    assert effect == pytest.approx(-8.0, abs=1.0)
    assert world_power_section("pseudo_labeling", "laptop, synthetic world 0", worlds[0]) == ""
