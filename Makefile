# The two commands of the README: `make run` and `make test`.
# Both install missing Debian packages first, then configure and build.
PRESET ?= release
BUILD_DIR := build
JOBS ?= 2

.PHONY: all deps configure build run test bench clean

all: build

deps:
	@./scripts/install-deps.sh

configure: deps
	@if [ ! -f $(BUILD_DIR)/build.ninja ]; then cmake --preset $(PRESET) >/dev/null; fi

build: configure
	@cmake --build $(BUILD_DIR) -j $(JOBS)

# The main job on the embedded default (see README).
run: build
	@./scripts/run-main.sh $(ARGS)

test: build
	@cd $(BUILD_DIR) && ctest --output-on-failure -j $(JOBS)

bench: build
	@$(BUILD_DIR)/bin/scfl-bench

clean:
	@rm -rf $(BUILD_DIR)
