PY ?= python

.PHONY: install test test-all bench export report preview clean

install:  ## torch/torchvision pinned to releases this machine has on disk
	$(PY) -m pip install "torch==2.14.1" "torchvision==0.29.1"
	$(PY) -m pip install -e ".[dev]"

test:  ## fast tests plus smoke-profile end-to-end runs (what CI runs); a test file per worker, 2 workers
	$(PY) -m pytest -q -n 2 --dist loadfile

test-all:  ## everything, including the slow end-to-end tests
	$(PY) -m pytest -q -n 2 --dist loadfile -m "slow or not slow"

bench:  ## performance benchmarks -> reports/performance.md
	$(PY) -m benchmarks

export:  ## FINISHED laptop runs in mlflow.db -> reports/runs/laptop/<table>/<run_id>.json
	$(PY) -m selfd.cli.export

report:  ## reports/runs/ + mlflow.db (if any) -> reports/<table>.md/.tex, reports/index.md (laptop)
	$(PY) -m selfd.cli.report

preview:  ## contact sheet of every world preset -> reports/preview_<preset>.png
	for p in nuscenes_boston nuscenes_singapore argoverse waymo web; do \
		$(PY) -m selfd.cli.preview source=$$p out=reports/preview_$$p.png || exit 1; done

clean:
	rm -rf cache data .pytest_cache
