# CADENet for ROS 2. `make demo` and `make test` set up whatever is missing first.
SHELL := /bin/bash
DAWN ?= $(abspath ../shared/dawn)
DATA ?= data
RUN := source ./setup.sh &&

.PHONY: setup models demo test test-under-load bag sed weather benchmark isolation load eval eval-clips soak clean

setup:
	@bash tools/bootstrap.sh

# The shipped YOLO11n at the frames' own aspects and larger inputs (640x384, 640x448, 640x512, 960x544,
# 1280x736), int8, made from
# ../shared/models' export and calibrated on DAWN's even half, each checked against the original
# (cadenet_evaluation.export_detector; 5-10 minutes here, a rerun skips in seconds). Written to data/models,
# where the detector finds them; without them the nodes run the shipped 640x640 export and log why.
models: setup
	@$(RUN) export_detector --dawn "$(DAWN)" --out data/models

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

# The test suite beside one busy process per core at nice 19 (other programs of a car's computer, each in a
# session of its own): what must pass on a busy machine as well as on an idle one.
test-under-load: setup
	@$(RUN) CADENET_TEST_LOAD_NICE=19 python -m pytest

# The safety stream's speed and issue 18's goals side by side: each detector alone, held-out accuracy, the node
# at saturation, the quality stream's latency in the full graph against today's (results/benchmark_safety/).
# About 10 minutes here.
benchmark: bag sed models
	@$(RUN) benchmark_safety --bag "$(DATA)/dawn_bag" --dawn "$(DAWN)" \
		-p "experience_node:sed_path:=$(abspath $(DATA))/sed.sqlite3"

# The paper's central claim: at saturation (DAWN at 30 fps), the safety stream alone vs the full graph,
# same core budget, side by side (results/benchmark_isolation/). About 4 minutes.
isolation: bag sed models
	@$(RUN) benchmark_isolation --bag "$(DATA)/dawn_bag" -p "experience_node:sed_path:=$(abspath $(DATA))/sed.sqlite3"

# The safety stream beside other programs (one busy process per core at nice 0), quiet vs loaded in one run,
# under the real-time policy and the normal scheduler; and the quality stream's restart after SIGKILL beside
# nice-19 programs (results/benchmark_load/; the offline YOLO11n as the quality detector, so that a restart's
# time is the model load and not an offline download attempt). About 10 minutes. ROS_DOMAIN_ID=N picks the domain.
load: bag sed
	@$(RUN) benchmark_load --bag "$(DATA)/dawn_bag" --compare-normal \
		-p "experience_node:sed_path:=$(abspath $(DATA))/sed.sqlite3" \
		-p quality_node:quality_model:=yolo11n -p quality_node:allow_download:=false

# The real graph on DAWN's held-out (odd) half, scored from its output topics: builds the held-out bag
# and the tuning-half scene database, runs the shipped defaults and the paper / CLAHE / union baselines
# through the real nodes (paced: every frame reaches the quality stream) and the defaults at 10 fps,
# writes results/graph_eval/ (report.md, metrics.json, figures). About 20-25 minutes on this 2-core
# machine (the first time 2 more to train the weather classifier). ROS_DOMAIN_ID=N picks the domain.
eval: setup models
	@$(RUN) nice -n 5 evaluate_graph --dawn "$(DAWN)" --data "$(DATA)"
	@$(RUN) evaluate_clips --dawn "$(DAWN)" --data "$(DATA)"

# The graph at the camera's real rate on moving-camera clips of DAWN's held-out half (issue 17): each still a 1 s
# clip (zoom in, drift, shake, sensor noise; the ground truth moves with the crop), played unpaced at 10 and 30 fps
# with the shipped priorities, beside a tracker ignoring the quality stream; safety, fused-else-safety and tracks
# scored per condition, with the quality stream's coverage and lag (results/clip_eval_odd/). CLIPS_SPLIT=even
# is where choices are made (with --save-events, then tracker_replay). About 25 minutes here, and the first time 15 more
# to write the two JPEG clip bags (5,130 and 15,390 frames).
CLIPS_SPLIT ?= odd
eval-clips: setup models
	@$(RUN) evaluate_clips --dawn "$(DAWN)" --data "$(DATA)" --split $(CLIPS_SPLIT)

# The soak (issue 22): the whole graph on a looping DAWN bag at the camera's rate for SOAK_MINUTES, with faults at
# random (background streams killed, the player stopped, bursts of bad frames, the scene database's disk full);
# prints safety frames answered, memory growth per node, restarts, SED rows lost and errors by kind, writes
# results/soak/ (soak.json, soak.png, soak_table.txt) and fails when a goal is missed. Not in `make test`: the
# test suite runs its 2-minute version (tests/test_system_soak.py). ROS_DOMAIN_ID=N picks the domain.
SOAK_MINUTES ?= 30
soak: setup
	@$(RUN) nice -n 5 cadenet_soak --minutes $(SOAK_MINUTES) --dawn "$(DAWN)" --data "$(DATA)"

clean:
	rm -rf ros_ws/build ros_ws/install ros_ws/log
