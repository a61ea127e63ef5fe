SHELL=/bin/bash
LINT_PATHS=sb3_po2pe/ tests/ benchmarks/

pytest:
	python -m pytest -q

type:
	mypy sb3_po2pe

lint:
	ruff check ${LINT_PATHS}

format:
	ruff check ${LINT_PATHS} --fix
	black ${LINT_PATHS} -l 127

check-codestyle:
	black ${LINT_PATHS} -l 127 --check

.PHONY: pytest type lint format check-codestyle
