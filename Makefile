# heli-sil: `make test`, `make lint` and `make demo` do all set-up first (idempotent, quick when already set up).
SHELL := /bin/bash
ENV := source ./env.sh &&

.PHONY: setup lint test test-core test-fast test-loaded demo publish-results compare study study-controllers study-controllers-tuned tune study-sensors bench train train-check clean

setup:
	@./tools/setup.sh

# ruff check + ruff format --check + mypy (pyproject.toml); fails on any finding. CI runs it before the tests.
lint: setup
	@$(ENV) ./tools/lint.sh

# The test targets run on every core: pytest-xdist workers (-n auto: one per core), --dist loadgroup (tests that
# share one run carry an xdist_group mark and go to one worker, so the run is made once). Graph tests take a
# machine-wide ROS_DOMAIN_ID lease each (heli_bringup.domains), so runs of two workers never meet.
# TEST_WORKERS=0 runs every test in the pytest process itself.
TEST_WORKERS ?= auto
PYTEST := python -m pytest tests -n $(TEST_WORKERS) --dist loadgroup

test: setup
	@$(ENV) $(PYTEST)

# without ROS graphs (no processes, no DDS)
test-core: setup
	@$(ENV) $(PYTEST) -m "not graph"

# without ROS graphs and without the `slow` tests (long closed loops, training, report figures): the edit-test loop
test-fast: setup
	@$(ENV) $(PYTEST) -m "not slow and not graph"

# the whole suite while a bounded background load keeps every core busy (tools/cpu_load.py: one busy process per
# core, each stopping by itself after LOAD_LIMIT_S or when the suite ends): it must pass as make test does
LOAD_LIMIT_S ?= 3600
test-loaded: setup
	@$(ENV) python tools/cpu_load.py --limit-s $(LOAD_LIMIT_S) -- $(PYTEST)

# writes runs/demo-<time>/ only (bags, report, report/results.json)
demo: setup
	@$(ENV) python bringup/demo.py

# the results block of docs/results.md and docs/results.json from a full demo: DEMO=runs/demo-<time> (default
# the newest)
publish-results: setup
	@$(ENV) python -m heli_analysis.readme_results $(or $(DEMO),$(lastword $(sort $(wildcard runs/demo-*))),runs/demo-none)

# estimators x sensor/actuator conditions through the ROS graph: the sweep sweeps/compare.yaml (graph backend)
# -> $(COMPARE_OUT)/report/compare.md; running it again resumes (finished runs are kept); COMPARE_ARGS passes
# sweep options, e.g. COMPARE_ARGS="--retry-failed" or COMPARE_OUT=runs/compare-2 for a fresh directory
COMPARE_OUT ?= runs/compare
compare: setup
	@$(ENV) python -m heli_sweep run sweeps/compare.yaml --out $(COMPARE_OUT) $(COMPARE_ARGS)

# the shipped robustness study (sweeps/paper_robustness.yaml, 2800 runs, batched engine) -> runs/study-*/report
study: setup
	@$(ENV) python -m heli_sweep run sweeps/paper_robustness.yaml --out runs/study-paper_robustness

# the controller study (sweeps/controllers.yaml, 1000 runs, batched engine) -> runs/study-controllers/report
study-controllers: setup
	@$(ENV) python -m heli_sweep run sweeps/controllers.yaml --out runs/study-controllers

# every built-in controller tuned with the same budget (sweeps/tune_*.yaml: 200 trials x 24 validation plants
# each, heli-sil tune) into runs/tune-<method>/, each best published as sweeps/tuned/<method>.yaml; resumable
# (run it again after an interruption); TUNE_ARGS passes tune options, e.g. TUNE_ARGS="--trials 20" for a try
TUNE_FILES := $(sort $(wildcard sweeps/tune_*.yaml))
tune: setup
	@$(ENV) for f in $(TUNE_FILES); do m=$${f#sweeps/tune_}; m=$${m%.yaml}; \
	  python -m heli_sweep.tune $$f --out runs/tune-$$m --publish sweeps/tuned/$$m.yaml $(TUNE_ARGS) || exit $$?; done

# the controller study with the tuned methods (make tune first) and the paper's Table 1 gains as one more row
# (sweeps/controllers_tuned.yaml, 1200 runs, batched engine) -> runs/study-controllers-tuned/report, then its
# results into sweeps/results/controllers_tuned.json and the generated blocks of docs/studies.md and README.md
study-controllers-tuned: tune
	@$(ENV) python -m heli_sweep run sweeps/controllers_tuned.yaml --out runs/study-controllers-tuned \
	  && python -m heli_sweep.readme runs/study-controllers-tuned --tunings runs

# the sensor generalisation study (sweeps/sensor_generalisation.yaml, 1440 runs, batched engine), then the
# headline block of docs/studies.md regenerated from it (and sweeps/results/sensor_generalisation.json)
study-sensors: setup
	@$(ENV) python -m heli_sweep run sweeps/sensor_generalisation.yaml --out runs/study-sensor_generalisation \
	  && python -m heli_sweep.readme runs/study-sensor_generalisation \
	  && cp runs/study-sensor_generalisation/report/ratio_vs_axes.png sweeps/results/sensor_generalisation_ratio.png

# speed (lockstep graph, forward pass, batched engine), the stop time after a fault (20 SIGKILL trials), the bag
# writer, heli-sil identify on two 120 s bags, and the command watchdog (10 SIGKILLs of the controller in real time)
bench: setup
	@$(ENV) python -m heli_bringup.bench && python -m heli_bringup.bench_viewer && python -m heli_estimator.bench_forward --calls 5000 \
		&& python -m heli_sim.batched_bench --runs 1000 --duration 120 --trials pid,lqr \
		&& python -m heli_bringup.bench_stops --trials 4 \
		&& python -m heli_bringup.bench_bag_writer --messages 100000 --repeat 5 \
		&& python -m heli_bringup.bench_identify --duration 120 \
		&& python -m heli_bringup.bench_watchdog --kills 10

clean:
	rm -rf ros2_ws/build ros2_ws/install ros2_ws/log ros2_ws/build.log .stamps

# every learned estimator for every (sensor preset, Ts) and the randomised families: 34 networks on one thread,
# ~60 min on this 2-core machine (the time column of train_summary.md: 772 s for the 24 preset ones, 1340 s for
# the six randomised 1 ms ones, 258 s for the randomised 10 ms DNN pair; the randomised 10 ms MLP pair 305 + 943 s
# niced while the machine was loaded). The randomised 10 ms CNN pair is not trained here: it destabilises the
# closed loop (docs/decisions.md#randomised-sensor-training), so it is not shipped and the selection rule cannot
# pick it. Every model of a data set gets the same budget; the 10 ms sets get
# up to 12000 steps of 64 with a patience of 40 checks (the CNN needs them: with 3000 of 256 its closed-loop velocity
# error was 0.085 rad/s), the ten-times larger 1 ms sets up to 3000 of 256 with a patience of 12. Deterministic on
# one machine; bitwise equal to the committed files only where their machine fingerprint matches yours
# (docs/decisions.md#training-reproducibility). TRAIN_OUT chooses the directory (default: the committed models/).
TRAIN_OUT ?= src/heli_estimator/models
TRAIN_10MS := --axis both --ts 0.01 --data-dir src/heli_estimator/data --out $(TRAIN_OUT) --no-progress
train: setup
	@$(ENV) python -m heli_estimator.train --model all --axis both --sensors exact realistic randomised --ts 0.001 \
	  --max-steps 3000 --batch-size 256 --patience 12 \
	  --data-dir src/heli_estimator/data --out $(TRAIN_OUT) --no-progress \
	  && python -m heli_estimator.train --model all --sensors exact realistic $(TRAIN_10MS) \
	  && python -m heli_estimator.train --model mlp --sensors randomised $(TRAIN_10MS) \
	  && python -m heli_estimator.train --model dnn --sensors randomised $(TRAIN_10MS)

# make train into runs/train-check, then every checkpoint against the committed one: bitwise where the machine
# fingerprints match, within the stated tolerance elsewhere (heli_estimator.training_reproduction)
train-check: setup
	@$(MAKE) --no-print-directory train TRAIN_OUT=runs/train-check \
	  && $(ENV) python -m heli_estimator.training_reproduction runs/train-check src/heli_estimator/models
