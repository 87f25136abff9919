"""What a researcher looks at after a sweep, in `mlflow server`'s web UI, in headless Chromium.

A tiny Table 2 sweep (one row, one target, 2 epochs so the training curves have two points)
writes mlflow.db and mlartifacts/ in tmp_path; a real server is started on that store and
Playwright drives Debian's Chromium (no browser download) through:
  (a) the experiment's runs table: the sweep's parent run, and its child run nested under it;
  (b) the child run's Model metrics: the chart of the fine-tuning loss, a line of two points;
  (c) the child run's Artifacts: the what-if figure, whatif.png, decoded at its real size.
Screenshots of each go to tmp_path/shots, and to $SELFD_BROWSER_SHOTS if set (and failure.png
if a step fails). Without Chromium or Playwright the test skips, unless $CI is set: then it fails.

The selectors are MLflow 3.x UI ones (visible text and roles where the UI has them); see
_card_of for the one that depends on the chart library (Plotly).
"""
from __future__ import annotations

import os
import re
import shutil
import struct
from pathlib import Path

import pytest

from mlflow_server import mlflow_server
from test_sweep import PARENT, SMOKE, sweep

CHROMIUM = "/usr/bin/chromium"  # Debian's package (.ci/run installs it); Playwright downloads nothing
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]
SHOTS = os.environ.get("SELFD_BROWSER_SHOTS")  # a folder to keep the screenshots in, to look at them
ROW, TARGET = "finetuned_whatif_uniform", "nuscenes_singapore"
CHILD = f"{ROW}/seed0"
METRIC = "finetune.1/loss"  # the fine-tuned model's training loss, one point per epoch
FIGURE = "whatif.png"       # the what-if pseudo-label figure (the label stage's artefact)
WAIT_MS = 45_000            # per UI step: the first page load compiles a big bundle on a busy CPU
# The UI opens its Assistant side panel on a first visit; keep it shut so the page is full width.
NO_ASSISTANT = ("try { localStorage.setItem('mlflow.assistant.fab.autoOpenedOnFirstLoad_v1', 'true');"
                " localStorage.setItem('mlflow.assistant.panelOpen_v1', 'false'); } catch (e) {}")


def unavailable(why: str):
    """Skip here; fail under CI, which must not pass without having run the browser."""
    if os.environ.get("CI"):
        pytest.fail(f"browser UI test cannot run under CI: {why}", pytrace=False)
    pytest.skip(why)


def png_size(path: Path) -> tuple[int, int]:
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n", f"{path} is not a PNG"
    return struct.unpack(">II", head[16:24])


def _card_of(page, legend: str):
    """The chart card whose legend reads `legend`: its nearest ancestor holding a plot
    (Plotly's svg.main-svg, or a canvas should the UI change chart library)."""
    plot = "(local-name()='svg' and contains(concat(' ', @class, ' '), ' main-svg ')) or local-name()='canvas'"
    return page.get_by_text(legend, exact=True).locator(f"xpath=ancestor::div[.//*[{plot}]][1]")


@pytest.fixture
def chromium():
    """A fresh headless Chromium (temporary profile), closed after the test."""
    if not (Path(CHROMIUM).is_file() and os.access(CHROMIUM, os.X_OK)):
        unavailable(f"no Chromium at {CHROMIUM} (apt-get install chromium)")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        unavailable("the playwright package is missing (pip install -e '.[dev]')")
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS, headless=True)
        try:
            yield browser
        finally:
            browser.close()


def test_mlflow_ui_shows_sweep_runs_curves_and_figure(tmp_path, monkeypatch, chromium):
    from mlflow.tracking import MlflowClient

    monkeypatch.chdir(tmp_path)
    result = sweep(["+table=pseudo_labeling", *SMOKE, f"rows=[{ROW}]", f"targets=[{TARGET}]", "profile.epochs=2"])
    assert not result.failed and len(result.logged) == 1

    # What the store holds: the UI below must show the same.
    backend = f"sqlite:///{tmp_path / 'mlflow.db'}"
    client = MlflowClient(backend)
    experiment = client.get_experiment_by_name("selfd/pseudo_labeling")
    every = client.search_runs([experiment.experiment_id])
    parents = [r for r in every if PARENT not in r.data.tags]
    children = [r for r in every if PARENT in r.data.tags]
    assert len(parents) == 1 and [r.info.run_name for r in children] == [CHILD]
    parent, child = parents[0], children[0]
    assert child.data.tags[PARENT] == parent.info.run_id
    assert [m.step for m in client.get_metric_history(child.info.run_id, METRIC)] == [1, 2]
    assert FIGURE in [a.path for a in client.list_artifacts(child.info.run_id)]
    figure = Path(client.download_artifacts(child.info.run_id, FIGURE, str(tmp_path / "download")))
    width, height = png_size(figure)

    shots = tmp_path / "shots"
    shots.mkdir()

    def shoot(page, name: str) -> None:
        page.screenshot(path=str(shots / name))
        if SHOTS:
            Path(SHOTS).mkdir(parents=True, exist_ok=True)
            shutil.copy(shots / name, Path(SHOTS) / name)

    with mlflow_server(tmp_path / "server", backend=backend) as url:
        context = chromium.new_context(viewport={"width": 1400, "height": 1000})
        context.add_init_script(NO_ASSISTANT)
        page = context.new_page()
        page.set_default_timeout(WAIT_MS)
        try:
            # (a) the experiment's runs: the parent, and the child nested under it (expand it).
            page.goto(f"{url}/#/experiments/{experiment.experiment_id}/runs")
            parent_row = page.get_by_role("row").filter(has_text=parent.info.run_name).first
            parent_row.wait_for()
            child_link = page.get_by_role("link", name=CHILD, exact=True)
            if not child_link.is_visible():
                parent_row.get_by_role("button").first.click()  # the row's +/- (nested runs) toggle
            child_link.wait_for()
            assert page.get_by_role("link", name="selfd/pseudo_labeling").first.is_visible()
            shoot(page, "1_experiment_runs.png")

            # (b) the child run's page, Model metrics: the loss chart, a line through both epochs.
            child_link.click()
            page.get_by_role("heading", name=CHILD, exact=True).first.wait_for()
            page.get_by_role("tab", name="Model metrics").click()
            page.get_by_placeholder(re.compile("search metric", re.I)).fill(METRIC)
            card = _card_of(page, f"{CHILD} ({METRIC})")
            card.wait_for()
            plot = card.locator("svg.main-svg, canvas").first
            plot.wait_for()
            box = plot.bounding_box()
            assert box and box["width"] > 100 and box["height"] > 100, f"chart of {METRIC} too small: {box}"
            line = card.locator(".scatterlayer path.js-line").first  # Plotly's trace: M x,y L x,y
            line.wait_for()
            assert re.fullmatch(r"M[\d.,-]+L[\d.,-]+", line.get_attribute("d") or ""), line.get_attribute("d")
            shoot(page, "2_run_metric_chart.png")

            # (c) Artifacts: the what-if figure opens, decoded at the logged PNG's size.
            page.get_by_role("tab", name="Artifacts").click()
            page.get_by_text(FIGURE, exact=True).click()
            image = page.get_by_alt_text(FIGURE).first
            image.wait_for()
            page.wait_for_function("img => img.complete && img.naturalWidth > 0", arg=image.element_handle())
            assert image.evaluate("img => [img.naturalWidth, img.naturalHeight]") == [width, height]
            shoot(page, "3_run_artifact_whatif.png")
        except BaseException:
            try:
                shoot(page, "failure.png")
            except Exception:  # the page may be gone: keep the first error
                pass
            raise
        finally:
            context.close()
