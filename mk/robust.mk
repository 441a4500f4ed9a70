# mk/robust.mk — tauctl robust: uncertain samples on Dask, and the timing margins in simulation.

.PHONY: bench-robust jitter-check

BENCH_STEPS += bench-robust jitter-check

## bench-robust: samples/s of tauctl robust on 1 and 2 Dask workers (4x the base sample counts: several seconds a run), engine overhead -> build/bench.d/robust.json
bench-robust: host-native
	@mkdir -p $(BUILD)/bench.d
	$(Q)$(PY) scripts/bench_robust.py --out $(BUILD)/bench.d/robust.json --scale 4

## jitter-check: 1000 seeded runs per shipped stable scenario at 0.9 x its jitter margin -> build/bench.d/jitter.json
jitter-check: host-native
	@mkdir -p $(BUILD)/bench.d
	$(Q)$(PY) scripts/jitter_check.py --out $(BUILD)/bench.d/jitter.json
