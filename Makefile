# Reproduces CI locally: `make ci` runs .ci/run (install + main job + tests) in a fresh clone.
.PHONY: ci test lint bench

ci:
	d=$$(mktemp -d) && git clone -q . "$$d" && cd "$$d" && bash .ci/run

test:
	. .venv/bin/activate && python -m pytest -q

lint:
	. .venv/bin/activate && ruff check .

bench:
	. .venv/bin/activate && for b in world goal search model replay; do python -m benchmarks.$$b --quick; done
