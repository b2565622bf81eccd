# The two commands of the README: `make run` and `make test`.
# Both install missing Debian packages first, then configure and build.
PRESET ?= release
BUILD_DIR := build
JOBS ?= 2

.PHONY: all deps configure build run test test-double bench clean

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
	@$(MAKE) --no-print-directory test-double

# The numeric tests again with double-precision networks (-DSCFL_SCALAR=double): the release build's
# networks are float32, and these binaries hold the finite-difference and identity checks to
# double's tolerances (tests/unit/tolerance.h).
DOUBLE_DIR := build-double
DOUBLE_TESTS := nn rl align baselines experiment learning
test-double: deps
	@if [ ! -f $(DOUBLE_DIR)/build.ninja ]; then cmake --preset double >/dev/null; fi
	@cmake --build $(DOUBLE_DIR) -j $(JOBS) --target $(addsuffix _tests,$(DOUBLE_TESTS))
	@set -e; for t in $(DOUBLE_TESTS); do \
	  echo "test-double: $${t}_tests (double-precision networks)"; \
	  $(DOUBLE_DIR)/bin/$${t}_tests --gtest_brief=1; \
	done

bench: build
	@$(BUILD_DIR)/bin/scfl-bench

clean:
	@rm -rf $(BUILD_DIR) $(DOUBLE_DIR)
