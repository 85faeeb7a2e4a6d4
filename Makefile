# Entry points of the project. `make run` / `make test` set up .venv/ on first use
# (scripts/setup_env.sh; cheap when nothing changed).
SHELL := /bin/bash
.DEFAULT_GOAL := help

REPO   := $(abspath $(dir $(lastword $(MAKEFILE_LIST))))
VENV   ?= $(REPO)/.venv
PY     := $(VENV)/bin/python
PYTEST_ARGS ?= -q -p no:cacheprovider

# Runtime environment of every ROS process started from here: discovery stays on this
# machine, logs go to a scratch dir, ament_index finds the packages installed in the venv.
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export ROS_LOG_DIR ?= /tmp/bee-swarm-ros-log-$(shell id -u)
export AMENT_PREFIX_PATH := $(VENV)$(if $(AMENT_PREFIX_PATH),:$(AMENT_PREFIX_PATH))
# the domain of `make run` (tests pick their own, in 40..99)
export ROS_DOMAIN_ID ?= 37
# a venv python must re-run the ROS wheels' bootstrap itself
unexport _ROS_WHEELS_BOOTSTRAP_COMPLETE

COLCON_DIR ?= /tmp/bee-swarm-colcon-$(shell id -u)
# ros2cli + launch built from their Jazzy sources (../shared/tools/ros2-cli, next to the clone)
# into a git-ignored folder; the tests that drive the system through `ros2` use them.
ROS2_CLI_SRC ?= $(abspath $(REPO)/../shared/tools/ros2-cli)
ROS2_TOOLS   ?= $(REPO)/.ros2-tools

.PHONY: help setup ros2-tools test run colcon-check clean

help:
	@echo "make run           set up .venv if needed, then run the main job"
	@echo "make test          set up .venv if needed, then run the whole test suite"
	@echo "make setup         create/update .venv (scripts/setup_env.sh)"
	@echo "make ros2-tools    build ros2cli + launch into .ros2-tools/ (when ../shared/tools/ros2-cli exists)"
	@echo "make colcon-check  colcon build of the workspace into $(COLCON_DIR)"
	@echo "make clean         remove .venv and build outputs"

setup:
	@bash $(REPO)/scripts/setup_env.sh

ros2-tools: setup
	@if [ -f "$(ROS2_CLI_SRC)/setup.sh" ]; then \
		bash "$(ROS2_CLI_SRC)/setup.sh" --dest "$(ROS2_TOOLS)" --venv "$(VENV)"; \
	else \
		echo "ros2-tools: skipped: no $(ROS2_CLI_SRC)/setup.sh (the tests driving the system through ros2 will skip)"; \
	fi

# with the ros2 tools on PATH when they were built (tests/test_ros_cli.py skips without them)
test: setup ros2-tools
	cd $(REPO) && PATH="$$(test -x $(ROS2_TOOLS)/bin/ros2 && echo $(ROS2_TOOLS)/bin:)$$PATH" $(PY) -m pytest tests $(PYTEST_ARGS)

# the main job: the built-in wind scenario, closed loop, through the three node processes over DDS
run: setup
	cd $(REPO) && bash scripts/run_experiment.sh --scenario wind $(RUN_ARGS)

colcon-check: setup
	@bash $(REPO)/scripts/colcon_check.sh "$(COLCON_DIR)"

clean:
	rm -rf $(VENV) $(ROS2_TOOLS) $(REPO)/build $(REPO)/install $(REPO)/log
