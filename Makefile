# tauctl top-level Makefile. `make help` lists the targets. Quiet by default; V=1 shows commands.
#
# The same firmware/src is compiled three times: build/native (cc), build/native-asan (cc with
# ASan+UBSan), build/cortex-m4 (arm-none-eabi-gcc). Feature fragments in mk/*.mk add their own
# rules and append to TEST_STEPS / BENCH_STEPS, so this file stays the one entry point.

SHELL := /bin/bash
.DEFAULT_GOAL := help
ROOT := $(CURDIR)
BUILD := build
VENV := .venv
PY := $(ROOT)/$(VENV)/bin/python
SETUP_STAMP := $(BUILD)/.setup-stamp

ifeq ($(V),1)
Q :=
else
Q := @
endif

# ---------------------------------------------------------------- native (host) C flags
CC ?= cc
WARN := -Wall -Wextra -Werror -Wshadow -Wundef -Wstrict-prototypes -Wmissing-prototypes
CSTD := -std=c99 -D_POSIX_C_SOURCE=200809L
INCS := -Ifirmware/include -Isim -Isim/harness -Ifirmware/port/native -I$(BUILD)/gen/c
NATIVE_CFLAGS := $(CSTD) $(WARN) -O2 -g -MMD -MP $(INCS) $(EXTRA_CFLAGS)
ASAN_FLAGS := -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer
COV_FLAGS := --coverage -O0

FW_SRCS := $(wildcard firmware/src/*.c)
SIM_SRCS := $(wildcard sim/*.c) $(wildcard sim/harness/*.c) $(wildcard firmware/port/native/*.c)
FW_TESTS := $(wildcard tests/firmware/test_*.c)
SIM_TESTS := $(wildcard tests/sim/test_*.c)
FAKE_HAL_SRC := tests/fake/tau_hal_fake.c # the one HAL test double (C tests and the fuzzer)

# $(call objs,VARIANT,SRCS)
objs = $(patsubst %.c,$(BUILD)/$(1)/obj/%.o,$(2))

# One set of rules per native variant: native, native-asan, native-cov.
define native_variant
$(1)_CFLAGS := $(NATIVE_CFLAGS) $(2)
$(1)_LDFLAGS := $(2)
$(BUILD)/$(1)/obj/%.o: %.c | gen-c
	@mkdir -p $$(@D)
	@$(if $(Q),echo "  CC [$(1)] $$<";)
	$(Q)$(CC) $$($(1)_CFLAGS) -c $$< -o $$@
$(BUILD)/$(1)/libtau.a: $(call objs,$(1),$(FW_SRCS))
	@mkdir -p $$(@D)
	$(Q)rm -f $$@ && ar rcs $$@ $$^
$(BUILD)/$(1)/libtausim.a: $(call objs,$(1),$(SIM_SRCS))
	@mkdir -p $$(@D)
	$(Q)rm -f $$@ && ar rcs $$@ $$^
$(BUILD)/$(1)/tests/%: tests/firmware/%.c $(BUILD)/$(1)/libtau.a $(call objs,$(1),$(FAKE_HAL_SRC))
	@mkdir -p $$(@D)
	@$(if $(Q),echo "  LD [$(1)] $$@";)
	$(Q)$(CC) $$($(1)_CFLAGS) -Itests/fake -Wno-missing-prototypes $$< -o $$@ \
	  $(call objs,$(1),$(FAKE_HAL_SRC)) $(BUILD)/$(1)/libtau.a $$($(1)_LDFLAGS) -lcmocka -lm
$(BUILD)/$(1)/simtests/%: tests/sim/%.c $(BUILD)/$(1)/libtausim.a $(BUILD)/$(1)/libtau.a
	@mkdir -p $$(@D)
	@$(if $(Q),echo "  LD [$(1)] $$@";)
	$(Q)$(CC) $$($(1)_CFLAGS) -Wno-missing-prototypes $$< -o $$@ $(BUILD)/$(1)/libtausim.a $(BUILD)/$(1)/libtau.a $$($(1)_LDFLAGS) -lcmocka -lm
$(1)_TEST_BINS := $(patsubst tests/firmware/%.c,$(BUILD)/$(1)/tests/%,$(FW_TESTS)) \
                  $(patsubst tests/sim/%.c,$(BUILD)/$(1)/simtests/%,$(SIM_TESTS))
-include $(patsubst %.o,%.d,$(call objs,$(1),$(FW_SRCS) $(SIM_SRCS) $(FAKE_HAL_SRC)))
endef
$(eval $(call native_variant,native,))
$(eval $(call native_variant,native-asan,$(ASAN_FLAGS)))
$(eval $(call native_variant,native-cov,$(COV_FLAGS)))
# The fake HAL object is reached only through the test pattern rule: keep it (not intermediate).
.SECONDARY: $(foreach v,native native-asan native-cov,$(call objs,$(v),$(FAKE_HAL_SRC)))

# Fragments append to these.
TEST_STEPS :=
BENCH_STEPS :=
GEN_C :=
-include mk/*.mk
-include $(wildcard $(BUILD)/*/tests/*.d $(BUILD)/*/simtests/*.d)

.PHONY: help setup host-native native firmware test ctest ctest-asan pytest coverage bench clean gen-c lint

## help: list the targets
help:
	@grep -hE '^## [a-zA-Z0-9_-]+:' $(MAKEFILE_LIST) | sed -E 's/^## ([a-zA-Z0-9_-]+): */\1|/' | \
	  awk -F'|' '{printf "  %-14s %s\n", $$1, $$2}'

## setup: install Debian packages and the .venv, build what the host loads (idempotent; fast when present)
setup: $(SETUP_STAMP) host-native
$(SETUP_STAMP): scripts/setup.sh pyproject.toml
	@echo "setup: Debian packages and the .venv (scripts/setup.sh)"
	$(Q)./scripts/setup.sh
	@mkdir -p $(@D) && touch $@

# What tauctl loads or starts at run time; the package never builds it itself.
HOST_NATIVE := $(BUILD)/native/libtausim.so $(DRIVER_LCM) $(CAN_DRIVER) $(LCM_GEN_PY_STAMP)
## host-native: the simulator library, the simulated drivers and the LCM bindings that tauctl loads
host-native: $(SETUP_STAMP)
	@echo "setup: what tauctl loads, built if out of date: simulator library, LCM and CAN drivers, LCM bindings"
	$(Q)$(MAKE) -s --no-print-directory $(HOST_NATIVE)

gen-c: $(GEN_C)

## native: compile firmware/src and sim/ with cc into build/native/
native: $(SETUP_STAMP) $(BUILD)/native/libtau.a $(BUILD)/native/libtausim.a

## ctest: build and run every C unit test (native)
ctest: $(SETUP_STAMP) $(native_TEST_BINS)
	$(Q)scripts/run_ctests.sh native $(native_TEST_BINS)

## ctest-asan: build and run every C unit test under ASan+UBSan
ctest-asan: $(SETUP_STAMP) $(native-asan_TEST_BINS)
	$(Q)ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=halt_on_error=1:print_stacktrace=1 \
	  scripts/run_ctests.sh native-asan $(native-asan_TEST_BINS)

## pytest: run the Python tests
pytest: host-native
	$(Q)$(PY) -m pytest

## test: run every test: C (plain and sanitized), the feature checks, then pytest
test: $(SETUP_STAMP)
	$(Q)$(MAKE) --no-print-directory ctest
	$(Q)$(MAKE) --no-print-directory ctest-asan
	$(Q)set -e; for s in $(TEST_STEPS); do $(MAKE) --no-print-directory $$s; done
	$(Q)$(MAKE) --no-print-directory pytest

## coverage: line+branch coverage of firmware/ and sim/ -> build/coverage/{coverage.txt,index.html}
coverage: $(SETUP_STAMP) $(native-cov_TEST_BINS)
	$(Q)find $(BUILD)/native-cov -name '*.gcda' -delete
	$(Q)scripts/run_ctests.sh native-cov $(native-cov_TEST_BINS) >/dev/null
	@mkdir -p $(BUILD)/coverage
	$(Q)$(VENV)/bin/gcovr -r . --object-directory $(BUILD)/native-cov -f firmware -f sim \
	  --exclude-unreachable-branches --txt-metric line --txt $(BUILD)/coverage/lines.txt \
	  --html-details $(BUILD)/coverage/index.html
	$(Q)$(VENV)/bin/gcovr -r . --object-directory $(BUILD)/native-cov -f firmware -f sim \
	  --exclude-unreachable-branches --txt-metric branch --txt $(BUILD)/coverage/branches.txt
	$(Q)cat $(BUILD)/coverage/lines.txt $(BUILD)/coverage/branches.txt > $(BUILD)/coverage/coverage.txt
	$(Q)cat $(BUILD)/coverage/coverage.txt
	@echo "coverage: $(BUILD)/coverage/coverage.txt, $(BUILD)/coverage/index.html"

## bench: run the benchmarks and write build/bench.json
bench: $(SETUP_STAMP)
	$(Q)rm -rf $(BUILD)/bench.d && mkdir -p $(BUILD)/bench.d
	$(Q)set -e; for s in $(BENCH_STEPS); do $(MAKE) --no-print-directory $$s; done
	$(Q)$(PY) scripts/merge_bench.py $(BUILD)/bench.d $(BUILD)/bench.json

## lint: ruff over host/ and tests/
lint: $(SETUP_STAMP)
	$(Q)$(VENV)/bin/ruff check host tests scripts

## clean: remove build/
clean:
	rm -rf $(BUILD)
