# mk/can.mk — CAN protocol (protocol/tauctl.dbc): generated firmware codec, golden vectors,
# the SocketCAN driver program, the vcan VM test and the libFuzzer target of the frame handler.
#
#   protocol/tauctl.dbc -> build/gen/c/tau_can_db.{c,h}     (cantools generate_c_source)
#                       -> build/gen/c/tau_can_vectors.h    (cantools golden vectors for the C test)
#
# The codec is generated with --no-floating-point-numbers, so its pack/unpack/is_in_range code is
# integer only; cantools still emits *_is_in_phys_range(double) helpers, which nothing calls
# (gc-sections drops them from an image). The generated file compiles cleanly with the project's
# -Werror flag set (checked with gcc 12, clang 14 and arm-none-eabi-gcc 12), so it needs no
# relaxed per-file flags. Its object joins libtau.a of every native variant.

CAN_DBC := protocol/tauctl.dbc
CAN_GEN_DIR := $(BUILD)/gen/c
CAN_GEN_SRC := $(CAN_GEN_DIR)/tau_can_db.c
CAN_GEN_HDR := $(CAN_GEN_DIR)/tau_can_db.h
CAN_GEN_VEC := $(CAN_GEN_DIR)/tau_can_vectors.h
CAN_GEN_STAMP := $(CAN_GEN_DIR)/.can-stamp

GEN_C += $(CAN_GEN_HDR) $(CAN_GEN_SRC) $(CAN_GEN_VEC)

# Generate into a fresh folder and move the files in, so a concurrent build never sees half a file.
$(CAN_GEN_STAMP): $(CAN_DBC) mk/can.mk
	@$(if $(Q),echo "  CANTOOLS $(CAN_DBC)";)
	$(Q)mkdir -p $(BUILD) && tmp=$$(mktemp -d $(BUILD)/.cangen.XXXXXX) && \
	  $(PY) -m cantools generate_c_source --no-floating-point-numbers --database-name tau_can_db \
	    -o $$tmp $(CAN_DBC) >/dev/null && \
	  mkdir -p $(CAN_GEN_DIR) && mv -f $$tmp/tau_can_db.c $$tmp/tau_can_db.h $(CAN_GEN_DIR)/ && rmdir $$tmp
	$(Q)touch $@
$(CAN_GEN_SRC) $(CAN_GEN_HDR): $(CAN_GEN_STAMP) ;

$(CAN_GEN_VEC): $(CAN_DBC) protocol/gen_c_vectors.py
	@$(if $(Q),echo "  VECTORS $@";)
	$(Q)$(PY) protocol/gen_c_vectors.py $(CAN_DBC) $@ --seed 1 --per-message 64

# The generated codec object in every native variant's libtau.a (the pattern rule of the top-level
# Makefile compiles it with that variant's flags).
$(foreach v,native native-asan native-cov,$(eval $(BUILD)/$(v)/libtau.a: $(call objs,$(v),$(CAN_GEN_SRC))))
-include $(foreach v,native native-asan native-cov,$(patsubst %.o,%.d,$(call objs,$(v),$(CAN_GEN_SRC))))
# ... and in the Cortex-M4 libtau.a (mk/cortex-m4.mk's pattern rule builds the object; the image
# links with --gc-sections, so the unused double-precision *_is_in_phys_range helpers vanish).
$(BUILD)/cortex-m4/libtau.a: $(BUILD)/cortex-m4/obj/$(CAN_GEN_SRC:.c=.o)

# The DBC of a whole bus (every node's identifiers) for cantools and other DBC tools.
CAN_NODES_DBC := $(BUILD)/gen/can/tauctl_nodes.dbc
$(CAN_NODES_DBC): $(CAN_DBC) protocol/gen_node_dbc.py | $(SETUP_STAMP)
	@$(if $(Q),echo "  DBC [64 nodes] $@";)
	$(Q)$(PY) protocol/gen_node_dbc.py $(CAN_DBC) $@

.PHONY: can-gen can-dbc
## can-gen: generate the CAN codec and its golden vectors from protocol/tauctl.dbc into build/gen/c
can-gen: $(CAN_GEN_STAMP) $(CAN_GEN_VEC) $(CAN_NODES_DBC)

## can-dbc: build/gen/can/tauctl_nodes.dbc, the DBC of nodes 0..63 (cantools decode reads any node)
can-dbc: $(CAN_NODES_DBC)

# ---------------------------------------------------------------- the simulated CAN driver
CAN_DRIVER := $(BUILD)/native/tauctl-driver-can
$(CAN_DRIVER): drivers/can/tauctl_driver_can.c $(BUILD)/native/libtausim.a $(BUILD)/native/libtau.a | gen-c
	@mkdir -p $(@D)
	@$(if $(Q),echo "  LD [native] $@";)
	$(Q)$(CC) $(NATIVE_CFLAGS) $< -o $@ $(BUILD)/native/libtausim.a \
	  $(BUILD)/native/libtau.a -lm
-include $(CAN_DRIVER).d

.PHONY: can-driver
## can-driver: build build/native/tauctl-driver-can (tau_loop + tau_can + a sim plant on SocketCAN)
can-driver: $(CAN_DRIVER)

# ---------------------------------------------------------------- real SocketCAN in a VM
VCAN_VM := $(PY) tools/vcan-vm/vm.py
VCAN_TIMEOUT ?= 600 # a bound for a broken run: a loaded host boots the TCG guest in ~110 s

.PHONY: test-can
## test-can: boot a qemu VM with vcan0 and run the driver against the host client (SocketCAN)
# Inside the VM pytest runs without plugin autoloading (hypothesis and friends cost ~20 s of
# imports under TCG) and without its cache (the host root is mounted read-only). vm.py exits 77
# after printing "SKIP: test-can: <reason>" when qemu cannot run here; that alone is not a failure.
test-can: host-native
	$(Q)$(VCAN_VM) --timeout $(VCAN_TIMEOUT) -- env PYTEST_DISABLE_PLUGIN_AUTOLOAD=1 \
	  $(VENV)/bin/python -m pytest -q -p no:cacheprovider -o addopts= -rs --durations=3 \
	  tests/host/test_can_vcan.py; rc=$$?; [ $$rc -eq 77 ] || exit $$rc

TEST_STEPS += test-can

# ---------------------------------------------------------------- libFuzzer: the frame handler
# tests/fuzz/fuzz_tau_can.c drives tau_can on the real tau_loop (all firmware/src + the generated
# codec) with ASan and UBSan; UBSan must not recover, or it only warns and the fuzzer goes on.
# The handler, the codec, the fake HAL and the harness get full libFuzzer instrumentation
# (edges and comparison tracing); the rest of the firmware keeps the sanitizers and edge
# coverage but not comparison tracing: the loop runs every period of every input, and tracing
# its comparisons doubled the cost per input while the mutator has nothing to learn from them
# (the loop's inputs are the handler's outputs).
FUZZ_CC ?= clang-14
FUZZ_SAN := -g -O2 -fsanitize=address,undefined -fno-sanitize-recover=undefined
FUZZ_FLAGS := $(FUZZ_SAN) -fsanitize=fuzzer
FUZZ_DIR := $(BUILD)/fuzz
FUZZ_CAN := $(FUZZ_DIR)/fuzz_tau_can
FUZZ_CORPUS := tests/fuzz/corpus/can
FUZZ_SECONDS ?= 300
FUZZ_TEST_SECONDS ?= 30
FUZZ_RUNS ?= 10000000
FUZZ_FULL_SRCS := firmware/src/tau_can.c $(CAN_GEN_SRC) $(FAKE_HAL_SRC)
FUZZ_EDGE_SRCS := $(filter-out $(FUZZ_FULL_SRCS),$(FW_SRCS))
FUZZ_OBJS := $(patsubst %.c,$(FUZZ_DIR)/obj/%.o,$(FUZZ_FULL_SRCS) $(FUZZ_EDGE_SRCS))
FUZZ_INCS := $(INCS) -Itests/fake

$(patsubst %.c,$(FUZZ_DIR)/obj/%.o,$(FUZZ_FULL_SRCS)): $(FUZZ_DIR)/obj/%.o: %.c | gen-c
	@mkdir -p $(@D)
	@$(if $(Q),echo "  FUZZ-CC $<";)
	$(Q)$(FUZZ_CC) $(CSTD) $(WARN) $(FUZZ_INCS) $(FUZZ_SAN) -fsanitize=fuzzer-no-link -MMD -MP -c $< -o $@
$(patsubst %.c,$(FUZZ_DIR)/obj/%.o,$(FUZZ_EDGE_SRCS)): $(FUZZ_DIR)/obj/%.o: %.c | gen-c
	@mkdir -p $(@D)
	@$(if $(Q),echo "  FUZZ-CC $<";)
	$(Q)$(FUZZ_CC) $(CSTD) $(WARN) $(FUZZ_INCS) $(FUZZ_SAN) -fsanitize=fuzzer-no-link \
	  -fno-sanitize-coverage=trace-cmp -MMD -MP -c $< -o $@
$(FUZZ_CAN): tests/fuzz/fuzz_tau_can.c $(FUZZ_OBJS) | gen-c
	@mkdir -p $(@D)
	@$(if $(Q),echo "  FUZZ-LD $@";)
	$(Q)$(FUZZ_CC) $(CSTD) $(WARN) $(FUZZ_INCS) $(FUZZ_FLAGS) -MMD -MP -MF $@.d $< $(FUZZ_OBJS) -o $@
-include $(FUZZ_CAN).d $(FUZZ_OBJS:.o=.d)

.PHONY: fuzz fuzz-test fuzz-merge
## fuzz: fuzz the CAN frame handler for FUZZ_RUNS executions (default 10 M) into build/fuzz/corpus-can
fuzz: $(FUZZ_CAN)
	@mkdir -p $(FUZZ_DIR)/corpus-can $(FUZZ_DIR)/artifacts
	$(Q)cp -n $(FUZZ_CORPUS)/* $(FUZZ_DIR)/corpus-can/ 2>/dev/null || true
	$(Q)set -o pipefail; $(FUZZ_CAN) -runs=$(FUZZ_RUNS) -print_final_stats=1 \
	  -artifact_prefix=$(FUZZ_DIR)/artifacts/ $(FUZZ_DIR)/corpus-can 2>&1 | \
	  grep -E '^stat::|ERROR|SUMMARY|crash-|Test unit written|^Done' | tail -12

## fuzz-test: replay the saved corpus, then fuzz FUZZ_TEST_SECONDS (default 30) (in make test)
fuzz-test: $(FUZZ_CAN)
	@mkdir -p $(FUZZ_DIR)/artifacts
	$(Q)n=$$(ls $(FUZZ_CORPUS) | wc -l); out=$$($(FUZZ_CAN) $(FUZZ_CORPUS)/* 2>&1); rc=$$?; \
	  echo "  fuzz-test: saved corpus: $$(grep -c '^Executed' <<<"$$out") of $$n inputs ran clean"; \
	  if [ $$rc -ne 0 ]; then echo "$$out" | tail -30; exit $$rc; fi
	$(Q)set -o pipefail; tmp=$$(mktemp -d $(FUZZ_DIR)/run.XXXXXX) && cp $(FUZZ_CORPUS)/* $$tmp/ && \
	  $(FUZZ_CAN) -max_total_time=$(FUZZ_TEST_SECONDS) -print_final_stats=1 \
	    -artifact_prefix=$(FUZZ_DIR)/artifacts/ $$tmp 2>&1 | \
	    grep -E '^Done|stat::peak_rss|ERROR|SUMMARY|crash-|Test unit written' \
	    | sed 's/^/  fuzz-test: /'; rc=$$?; rm -rf $$tmp; exit $$rc

## fuzz-merge: minimise build/fuzz/corpus-can into the saved corpus tests/fuzz/corpus/can
fuzz-merge: $(FUZZ_CAN)
	$(Q)$(FUZZ_CAN) -merge=1 $(FUZZ_CORPUS) $(FUZZ_DIR)/corpus-can 2>&1 | grep -E 'MERGE-OUTER: [0-9]+ new' || true

TEST_STEPS += fuzz-test

.PHONY: bench-fuzz
## bench-fuzz: executions per second of the CAN fuzz target (20 s from the saved corpus) -> build/bench.d/fuzz-can.json
bench-fuzz: $(FUZZ_CAN)
	@mkdir -p $(BUILD)/bench.d
	$(Q)$(PY) scripts/bench_fuzz.py --target $(FUZZ_CAN) --corpus $(FUZZ_CORPUS) --seconds 20 \
	  --name can --out $(BUILD)/bench.d/fuzz-can.json

BENCH_STEPS += bench-fuzz
