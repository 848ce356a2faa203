# CADENet for ROS 2. `make demo` and `make test` set up whatever is missing first.
SHELL := /bin/bash
DAWN ?= $(abspath ../shared/dawn)
DATA ?= data
RUN := source ./setup.sh &&

.PHONY: setup demo test bag sed benchmark eval clean

setup:
	@bash tools/bootstrap.sh

bag: setup
	@$(RUN) make_bag "$(DAWN)" "$(DATA)/dawn_bag" --rate 10 --skip-existing

# The experience stream's scene database, seeded from DAWN (embeddings and labels); seed_sed adds
# only the images it does not hold yet for the current descriptor, so a rerun takes seconds.
sed: setup
	@$(RUN) seed_sed --sed "$(DATA)/sed.sqlite3" --dawn "$(DAWN)" --no-quality

demo: bag sed
	@$(RUN) cadenet_demo --bag "$(DATA)/dawn_bag" -p "experience_node:sed_path:=$(abspath $(DATA))/sed.sqlite3"

test: setup
	@$(RUN) python -m pytest

benchmark: bag
	@$(RUN) benchmark_safety --bag "$(DATA)/dawn_bag"

eval: setup
	@$(RUN) evaluate_dawn --dawn "$(DAWN)"

clean:
	rm -rf ros_ws/build ros_ws/install ros_ws/log
