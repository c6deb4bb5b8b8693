# maskmvs_ros: `make demo` runs the main job, `make test` runs the tests, `make lint` runs ruff and mypy.
# Each target creates or reuses .venv and installs the pinned requirements idempotently (requirements.txt;
# setup, test and lint add the dev tools of requirements-dev.txt): a stamp file records what was installed.

PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.stamp-install
DEV_STAMP := $(VENV)/.stamp-dev
TF2_STAMP := $(VENV)/.stamp-tf2-msgs
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST
export ROS_DOMAIN_ID ?= 73
PYTEST_ARGS ?=

.PHONY: setup tf2-msgs demo test lint soak bench bench-gpu eval eval-data eval-weights eval-synth eval-synth-data clean-venv

setup: $(STAMP) $(DEV_STAMP) $(TF2_STAMP)

$(STAMP): requirements.txt setup.py setup.cfg package.xml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -r requirements.txt
	$(BIN)/python -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation -e .
	@touch $(STAMP)

$(DEV_STAMP): $(STAMP) requirements-dev.txt
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -r requirements-dev.txt
	@touch $(DEV_STAMP)

# tf2_msgs/msg/TFMessage built from interfaces/tf2_msgs into .venv (the node's pose_source: tf; ~30 s once).
tf2-msgs: $(TF2_STAMP)

$(TF2_STAMP): $(STAMP) interfaces/tf2_msgs/CMakeLists.txt interfaces/tf2_msgs/package.xml interfaces/tf2_msgs/msg/TFMessage.msg scripts/build_tf2_msgs.sh
	scripts/build_tf2_msgs.sh $(VENV)
	@touch $(TF2_STAMP)

demo: $(STAMP)
	$(BIN)/maskmvs demo $(DEMO_ARGS)

test: $(STAMP) $(DEV_STAMP) $(TF2_STAMP)
	$(BIN)/python -m pytest -m "not soak" $(PYTEST_ARGS)

# ruff (lint, then the format check) and mypy, with the settings of pyproject.toml.
lint: $(DEV_STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy

# The soak tests (pytest -m soak): test/node/test_node_soak.py runs the shipped profile for SOAK_S seconds
# (default 600; e.g. make soak SOAK_S=60), and the 75 s load soak of test/node/test_node_load.py.
SOAK_S ?= 600
soak: $(STAMP) $(DEV_STAMP) $(TF2_STAMP)
	MASKMVS_SOAK_S=$(SOAK_S) $(BIN)/python -m pytest -m soak -s $(PYTEST_ARGS)

bench: $(STAMP)
	$(BIN)/maskmvs bench $(BENCH_ARGS)

# The GPU check of issue 13: the default profile, then the paper-size model (width 1.0) at 320x240.
bench-gpu: $(STAMP)
	$(BIN)/maskmvs bench --device cuda --size 128x160 --json bench-gpu-default.json --overwrite $(BENCH_ARGS)
	$(BIN)/maskmvs bench --device cuda --width 1.0 --size 240x320 --no-messages --json bench-gpu-paper.json --overwrite $(BENCH_ARGS)

clean-venv:
	rm -rf $(VENV)

# Accuracy on held-out real data (issue 7): convert, then replay with each method.
# Writes maskmvs-eval/{7scenes,tum}_{maskmvs,planesweep}.json and prints each table.
EVAL := maskmvs-eval
SHARED := ../shared/data
eval-data: $(STAMP)
	mkdir -p $(EVAL)
	test -d $(EVAL)/7scenes_test || $(BIN)/maskmvs convert 7scenes $(SHARED)/7scenes-redkitchen --frames 800:1000 --out $(EVAL)/7scenes_test --quiet
	test -d $(EVAL)/tum_cabinet || $(BIN)/maskmvs convert tum $(SHARED)/tum-fr3-cabinet --out $(EVAL)/tum_cabinet --quiet

# EVAL_ARGS adds replay options to every run and EVAL_SUFFIX to every output name, e.g.
#   make eval EVAL_ARGS="--set num_neighbours=4" EVAL_SUFFIX=_n4
# planesweep runs twice: on the weights' own planes (the same planes as MaskMVS) and on the
# 7-Scenes histogram planes (its best plane set here).
HIST_PLANES := config/planes/hist16_7scenes.yaml
eval: eval-data
	for set in 7scenes_test tum_cabinet; do \
	  $(BIN)/maskmvs replay $(EVAL)/$$set --out $(EVAL)/$${set}_maskmvs$(EVAL_SUFFIX) --overwrite --quiet --params config/maskmvs.yaml \
	    --method maskmvs --gt-depth-topic /camera/depth_gt --metrics $(EVAL)/$${set}_maskmvs$(EVAL_SUFFIX).json $(EVAL_ARGS) || exit 1; \
	  for planes in config/planes/maskmvs_w025.yaml $(HIST_PLANES); do \
	    tag=$$( [ $$planes = $(HIST_PLANES) ] && echo _hist ); \
	    $(BIN)/maskmvs replay $(EVAL)/$$set --out $(EVAL)/$${set}_planesweep$${tag}$(EVAL_SUFFIX) --overwrite --quiet \
	      --params config/maskmvs.yaml --method planesweep --set planes=$$planes --set network_height=128 \
	      --set network_width=160 --gt-depth-topic /camera/depth_gt \
	      --metrics $(EVAL)/$${set}_planesweep$${tag}$(EVAL_SUFFIX).json $(EVAL_ARGS) || exit 1; \
	  done; \
	done

# Any weights file on both held-out sets (the ablation rows of docs/training.md):
#   make eval-weights WEIGHTS=path/to.safetensors TAG=inverse
# writes maskmvs-eval/{7scenes_test,tum_cabinet}_$(TAG).json.
eval-weights: eval-data
	test -n "$(WEIGHTS)" && test -n "$(TAG)" || { echo "eval-weights: set WEIGHTS=<file> and TAG=<name>"; exit 2; }
	for set in 7scenes_test tum_cabinet; do \
	  $(BIN)/maskmvs replay $(EVAL)/$$set --out $(EVAL)/$${set}_$(TAG) --overwrite --quiet --params config/maskmvs.yaml \
	    --method maskmvs --set weights=$(WEIGHTS) --gt-depth-topic /camera/depth_gt \
	    --metrics $(EVAL)/$${set}_$(TAG).json $(EVAL_ARGS) || exit 1; \
	done

# Held-out synthetic scenes (issue 12): surfaces wear photographs that training never sees
# (Kodak24; training uses BSDS500 + Urban100), two rooms and two near-range scenes (scene
# scale 0.3: about 0.1-2 m, baselines scaled alike). NAME,TRAJECTORY,SCALE,SEED each.
# Writes maskmvs-eval/synth_<name>_<run>.json and prints one table (maskmvs table).
SYNTH_EVAL := room_handheld,handheld,1.0,9101 room_orbit,orbit,1.0,9102 near_orbit,orbit,0.3,9103 near_handheld,handheld,0.3,9104
NEAR_ARGS := --gt-min-depth 0.1 --set min_baseline_m=0.024 --set optimal_baseline_m=0.045 --set max_baseline_m=0.15 --set keyframe_min_distance=0.03
eval-synth-data: $(STAMP)
	mkdir -p $(EVAL)
	for spec in $(SYNTH_EVAL); do set -- $$(echo $$spec | tr , ' '); \
	  test -d $(EVAL)/synth_$$1 || $(BIN)/maskmvs synth --out $(EVAL)/synth_$$1 --frames 40 --width 320 --height 240 \
	    --trajectory $$2 --scene-scale $$3 --seed $$4 --texture-photos $(SHARED)/textures/kodak24 --quiet || exit 1; \
	done

eval-synth: eval-synth-data
	for spec in $(SYNTH_EVAL); do set -- $$(echo $$spec | tr , ' '); \
	  extra=$$( [ $$3 = 1.0 ] || echo "$(NEAR_ARGS)" ); \
	  for run in "maskmvs auto" "maskmvs adaptive" "planesweep adaptive"; do set -- $$1 $$run; \
	    size=$$( [ $$2 = planesweep ] && echo "--set network_height=128 --set network_width=160" ); \
	    $(BIN)/maskmvs replay $(EVAL)/synth_$$1 --out $(EVAL)/synth_$$1_$$2_$$3$(EVAL_SUFFIX) --overwrite --quiet \
	      --params config/maskmvs.yaml --method $$2 --set planes=$$3 $$size $$extra --gt-depth-topic /camera/depth_gt \
	      --metrics $(EVAL)/synth_$$1_$$2_$$3$(EVAL_SUFFIX).json $(EVAL_ARGS) || exit 1; \
	  done; \
	done
	$(BIN)/maskmvs table $(EVAL)/synth_*$(EVAL_SUFFIX).json
