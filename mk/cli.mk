# mk/cli.mk — the command line as a user meets it: start-up time and bounded memory (make bench),
# and the walk of every command over a corpus of bad arguments (pytest, tests/host/test_cli_edges.py).

.PHONY: bench-cli

BENCH_STEPS += bench-cli

## bench-cli: tauctl start-up (--help, a small spectrum; min of 5) and sim peak memory (2000 s, with and without --out) -> build/bench.d/cli.json
bench-cli: host-native
	@mkdir -p $(BUILD)/bench.d
	$(Q)$(PY) scripts/bench_cli.py --out $(BUILD)/bench.d/cli.json
