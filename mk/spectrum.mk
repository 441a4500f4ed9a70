# mk/spectrum.mk — host analysis: DDE spectrum engine, sampled-data spectrum, scenario loader.

.PHONY: spectrum-test spectrum-check bench-spectrum

SPECTRUM_TESTS := tests/host/test_dde.py tests/host/test_spectrum.py tests/host/test_sampled.py \
                  tests/host/test_scenario.py tests/host/test_models.py tests/host/test_budget.py \
                  tests/host/test_zroots.py

## spectrum-test: pytest of the spectrum engine, sampled model, scenario loader and models
spectrum-test: host-native
	$(Q)$(PY) -m pytest -q $(SPECTRUM_TESTS)

## spectrum-check: print the certified rightmost roots of every shipped scenario
spectrum-check: host-native
	$(Q)set -e; for f in scenarios/*.toml; do $(ROOT)/$(VENV)/bin/tauctl spectrum $$f --count 4; done

BENCH_STEPS += bench-spectrum

## bench-spectrum: spectrum engines (shipped scenarios, spring-mass chains with the tdcpy peer, delay lines of 500..65 535 samples) -> build/bench.d/spectrum.json
bench-spectrum: $(SETUP_STAMP) host-native
	@mkdir -p $(BUILD)/bench.d
	$(Q)$(PY) scripts/bench_spectrum.py $(BUILD)/bench.d/spectrum.json --scenarios scenarios
