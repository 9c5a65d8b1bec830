# Developer entry points of ddmr_lti_controller. Everything runs from a local venv (.venv)
# built from requirements.txt; ROS 2 (rclpy, messages, Fast DDS) comes from PyPI wheels.

PYTHON ?= python3
VENV := .venv
VPY := $(VENV)/bin/python
STAMP := $(VENV)/.stamp

# Keep DDS discovery on this machine; pick another domain with `make test ROS_DOMAIN_ID=7`.
ROS_DOMAIN_ID ?= 42
export ROS_DOMAIN_ID
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export RMW_IMPLEMENTATION := rmw_fastrtps_cpp
export MPLBACKEND := Agg

.PHONY: venv test lint demo bench clean

venv: $(STAMP)

$(STAMP): requirements.txt setup.py setup.cfg package.xml
	test -x $(VPY) || $(PYTHON) -m venv $(VENV)
	$(VPY) -m pip install --upgrade pip
	$(VPY) -m pip install -r requirements.txt
	$(VPY) -m pip install -e .
	@# colcon must never crawl into the venv (site-packages hold package.xml files).
	touch $(VENV)/COLCON_IGNORE
	touch $@

test: venv
	$(VPY) -m pytest -q test

# the ament linters alone (make test runs them too, as test/test_flake8.py and test_pep257.py)
lint: venv
	$(VENV)/bin/ament_flake8
	$(VENV)/bin/ament_pep257 . test

# make demo: synthesise K for the paper's scenario and drive it over DDS; keeps the gains
# file and the x-y plot in $(DEMO_OUT)/.
DEMO_OUT ?= demo_output
demo: venv
	mkdir -p $(DEMO_OUT)
	$(VENV)/bin/ddmr-demo --gains $(DEMO_OUT)/gains.yaml --plot $(DEMO_OUT)/paths.png

bench: venv
	$(VPY) -m bench.run_all

clean:
	rm -rf $(VENV) build install log .pytest_cache .hypothesis *.egg-info $(DEMO_OUT)
	find . -name __pycache__ -type d -prune -exec rm -rf {} +
