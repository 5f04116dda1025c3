# RISoUAV: both commands do all set-up on a fresh machine (ros2_ws/bootstrap.sh, idempotent).
SHELL := /bin/bash
WS := ros2_ws
ENV := source $(WS)/env.sh &&
OUT ?= out/demo
PYTEST_ARGS ?=
TEST_WORKERS ?= 3

.PHONY: bootstrap demo test test-container bench clean

bootstrap:
	@$(WS)/bootstrap.sh

demo: bootstrap
	@$(ENV) risouav demo --out $(OUT)

# Two phases (test/run_suite.sh): the tests that fly no mission on TEST_WORKERS workers, then
# the end-to-end missions one at a time. PYTEST_ARGS go to both (paths, -k, -x, ...).
test: bootstrap
	@$(ENV) test/run_suite.sh $(TEST_WORKERS) $(PYTEST_ARGS)

# Builds the image (buildah, chroot isolation) and flies a mission against the vehicle in it.
test-container: bootstrap
	@docker/build_image.sh risouav:latest
	@$(ENV) RISOUAV_CONTAINER_TESTS=1 python -m pytest -m container test/test_container.py

bench: bootstrap
	@$(ENV) python bench/run.py

clean:
	rm -rf $(WS)/build $(WS)/install $(WS)/log out
