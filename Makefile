# The two commands of the README's quick start.
.PHONY: sweep test
sweep:
	bash scripts/sweep.sh
test:
	bash scripts/test.sh
