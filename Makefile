# heli-sil: `make test` and `make demo` do all set-up first (idempotent, quick when already set up).
SHELL := /bin/bash
ENV := source ./env.sh &&

.PHONY: setup test test-core demo bench train clean

setup:
	@./tools/setup.sh

test: setup
	@$(ENV) python -m pytest tests

test-core: setup
	@$(ENV) python -m pytest tests -m "not graph"

demo: setup
	@$(ENV) python bringup/demo.py

bench: setup
	@$(ENV) python bringup/bench_lockstep.py && python -m heli_estimator.core.forward_numpy --calls 5000

clean:
	rm -rf ros2_ws/build ros2_ws/install ros2_ws/log ros2_ws/build.log .stamps

train: setup
	@$(ENV) python -m heli_estimator.train --model all --axis both --out src/heli_estimator/models
