# qref_ros: set-up, main job and tests. `make run` and `make test` create .venv when needed.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.qref_installed
WHEELS := $(VENV)/wheels
OUT ?= out
PYTEST_ARGS ?=

.PHONY: venv run test bench clean

venv: $(STAMP)

SCRIPTS := qref gyro_emulator attitude_integrator drift_evaluator
SHARE := $(VENV)/share/qref_ros

$(STAMP): requirements.txt constraints.txt setup.py package.xml Makefile
	test -x $(PY) || python3 -m venv $(VENV)
	# Every pinned package as a wheel in .venv/wheels first: the install below, and the test
	# that pip-installs the package into a scratch venv, then need no network.
	$(PY) -m pip wheel -q --disable-pip-version-check --wheel-dir $(WHEELS) -r requirements.txt -c constraints.txt
	$(PY) -m pip install -q --disable-pip-version-check --no-index --find-links $(WHEELS) -r requirements.txt -c constraints.txt
	$(PY) -m pip install -q --disable-pip-version-check --no-deps --no-build-isolation -e .
	# The console scripts go to lib/qref_ros (where ros2 run looks); put them on the venv's
	# PATH too, and the package's share files (config, launch) where an install has them.
	for s in $(SCRIPTS); do ln -sf ../lib/qref_ros/$$s $(VENV)/bin/$$s; done
	mkdir -p $(SHARE) $(VENV)/share/ament_index/resource_index/packages
	ln -sfn $(CURDIR)/config $(SHARE)/config
	ln -sfn $(CURDIR)/launch $(SHARE)/launch
	ln -sf $(CURDIR)/package.xml $(SHARE)/package.xml
	touch $(VENV)/share/ament_index/resource_index/packages/qref_ros
	touch $(STAMP)

run: venv
	$(PY) -m qref_ros table
	$(PY) -m qref_ros run --config config/paper_fig3.yaml --dt 0.1 --duration 600 --bag $(OUT)/paper_fig3 --overwrite --quiet

test: venv
	$(PY) -m pytest -q -p no:cacheprovider test $(PYTEST_ARGS)

bench: venv
	$(PY) benchmarks/offline_speed.py

clean:
	rm -rf $(VENV) build install log $(OUT) *.egg-info
