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

.PHONY: can-gen
## can-gen: generate the CAN codec and its golden vectors from protocol/tauctl.dbc into build/gen/c
can-gen: $(CAN_GEN_STAMP) $(CAN_GEN_VEC)

# ---------------------------------------------------------------- the simulated CAN driver
CAN_DRIVER := $(BUILD)/native/tauctl-driver-can
$(CAN_DRIVER): tools/can-driver/tauctl_driver_can.c $(BUILD)/native/libtausim.a $(BUILD)/native/libtau.a | gen-c
	@mkdir -p $(@D)
	@$(if $(Q),echo "  LD [native] $@";)
	$(Q)$(CC) $(NATIVE_CFLAGS) -Ifirmware/port/native $< -o $@ $(BUILD)/native/libtausim.a \
	  $(BUILD)/native/libtau.a -lm
-include $(CAN_DRIVER).d

.PHONY: can-driver
## can-driver: build build/native/tauctl-driver-can (tau_loop + tau_can + a sim plant on SocketCAN)
can-driver: $(CAN_DRIVER)

# ---------------------------------------------------------------- real SocketCAN in a VM
VCAN_VM := $(PY) tools/vcan-vm/vm.py
VCAN_TIMEOUT ?= 180

.PHONY: test-can
## test-can: boot a qemu VM with vcan0 and run the driver against the host client (SocketCAN)
# Inside the VM pytest runs without plugin autoloading (hypothesis and friends cost ~20 s of
# imports under TCG) and without its cache (the host root is mounted read-only).
test-can: $(SETUP_STAMP) $(CAN_DRIVER) lcm-gen
	$(Q)$(VCAN_VM) --timeout $(VCAN_TIMEOUT) -- env PYTEST_DISABLE_PLUGIN_AUTOLOAD=1 \
	  $(VENV)/bin/python -m pytest -q -p no:cacheprovider -o addopts= -rs --durations=3 \
	  tests/host/test_can_vcan.py

TEST_STEPS += test-can
