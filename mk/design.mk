# mk/design.mk — fixed-structure design (tauctl design): its tests and benchmark.

.PHONY: design-test bench-design

## design-test: pytest of tauctl.design (the papers' design targets; a few minutes)
design-test: host-native
	$(Q)$(PY) -m pytest -q tests/host/test_design.py

BENCH_STEPS += bench-design

## bench-design: tauctl design time (wall, CPU) and optimum per paper case, verify on the PID+TDF designs, tdcpy peer -> build/bench.d/design.json
bench-design: host-native
	@mkdir -p $(BUILD)/bench.d
	$(Q)$(PY) scripts/bench_design.py --out $(BUILD)/bench.d/design.json
