# CADENet for ROS 2. `make demo` and `make test` set up whatever is missing first.
SHELL := /bin/bash
DAWN ?= $(abspath ../shared/dawn)
DATA ?= data
RUN := source ./setup.sh &&

.PHONY: setup demo test test-unit test-system bag benchmark eval clean

setup:
	@bash tools/bootstrap.sh

bag: setup
	@$(RUN) make_bag "$(DAWN)" "$(DATA)/dawn_bag" --rate 10 --skip-existing

demo: bag
	@$(RUN) cadenet_demo --bag "$(DATA)/dawn_bag"

test: setup
	@$(RUN) python -m pytest

benchmark: bag
	@$(RUN) benchmark_safety --bag "$(DATA)/dawn_bag"

eval: setup
	@$(RUN) evaluate_dawn --dawn "$(DAWN)"

clean:
	rm -rf ros_ws/build ros_ws/install ros_ws/log
