# CADENet for ROS 2. `make demo` and `make test` set up whatever is missing first.
SHELL := /bin/bash
DAWN ?= $(abspath ../shared/dawn)
DATA ?= data
RUN := source ./setup.sh &&

.PHONY: setup demo test bag sed weather benchmark isolation eval clean

setup:
	@bash tools/bootstrap.sh

bag: setup
	@$(RUN) make_bag "$(DAWN)" "$(DATA)/dawn_bag" --rate 10 --skip-existing

# The experience stream's weather classifier: a softmax probe on EfficientNet-Lite0's stage features, trained
# on DAWN's even (tuning) half, beside the tuning-half scene database that `make eval` (evaluate_graph) seeds
# with the same command. Trained once (about 2 minutes here; `seed_sed --classifier-kind finetune` fine-tunes
# the network instead, 34-37 minutes), then reused: a rerun checks its training key and skips in seconds.
weather: setup
	@$(RUN) seed_sed --sed "$(DATA)/sed_even.sqlite3" --dawn "$(DAWN)" --split even

# The demo's scene database, seeded from all of DAWN (embeddings and labels); seed_sed adds only the
# images it does not hold yet for the current descriptor, so a rerun takes seconds. The demo's
# experience node uses the tuning-half classifier above where `make weather` (or `make eval`) has
# trained it, and the k-NN vote until then: the demo itself never waits for a training.
sed: setup
	@$(RUN) seed_sed --sed "$(DATA)/sed.sqlite3" --dawn "$(DAWN)" --no-quality --no-classifier

demo: bag sed
	@$(RUN) cadenet_demo --bag "$(DATA)/dawn_bag" -p "experience_node:sed_path:=$(abspath $(DATA))/sed.sqlite3" \
		-p "experience_node:weather_classifier:=$(abspath $(DATA))/sed_even.weather.safetensors"

test: setup
	@$(RUN) python -m pytest

benchmark: bag
	@$(RUN) benchmark_safety --bag "$(DATA)/dawn_bag"

# The paper's central claim: at saturation (DAWN at 30 fps), the safety stream alone vs the full graph,
# same core budget, side by side (results/benchmark_isolation/). About 4 minutes.
isolation: bag sed
	@$(RUN) benchmark_isolation --bag "$(DATA)/dawn_bag" -p "experience_node:sed_path:=$(abspath $(DATA))/sed.sqlite3"

# The real graph on DAWN's held-out (odd) half, scored from its output topics: builds the held-out bag
# and the tuning-half scene database, runs the shipped defaults and the paper / CLAHE / union baselines
# through the real nodes (paced: every frame reaches the quality stream) and the defaults at 10 fps,
# writes results/graph_eval/ (report.md, metrics.json, figures). About 20-25 minutes on this 2-core
# machine (the first time 2 more to train the weather classifier). ROS_DOMAIN_ID=N picks the domain.
eval: setup
	@$(RUN) nice -n 5 evaluate_graph --dawn "$(DAWN)" --data "$(DATA)"

clean:
	rm -rf ros_ws/build ros_ws/install ros_ws/log
