# make verify: the main job. Sets the machine up, runs tauctl verify over every
# shipped scenario, writes build/verify/report.{md,html}, exits non-zero on any failure.

.PHONY: verify

## verify: firmware-in-the-loop verification of every shipped scenario, report in build/verify/
verify: setup
	@echo "verify: set-up done; tauctl verify over $(words $(wildcard scenarios/*.toml)) scenarios"
	$(Q)$(PY) -m tauctl verify scenarios/*.toml --report $(BUILD)/verify

.PHONY: readme-verify
## readme-verify: run make verify's job and write its output into README.md (scripts/readme_verify.py)
readme-verify: setup
	$(Q)$(PY) scripts/readme_verify.py
