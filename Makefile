# Convenience targets; the README's commands are the reference.
S2M ?= .venv/bin/sketch2motion
PY ?= .venv/bin/python
GALLERY_OUT ?= gallery
EVAL_OUT ?= eval-out

.PHONY: gallery drawings eval bench lint typecheck test test-fast

lint:  ## ruff over the repository, then mypy over pipeline, store, worker and api (pyproject.toml)
	$(PY) -m ruff check .
	$(PY) -m mypy

typecheck:  ## mypy alone
	$(PY) -m mypy

test:  ## the whole suite (services, browser and slow tests included): the README's command
	bash scripts/test.sh

test-fast:  ## no PostgreSQL, Redis, browser or slow tests (a few minutes)
	HF_HUB_OFFLINE=1 TRANSFORMERS_OFFLINE=1 OMP_WAIT_POLICY=PASSIVE \
	  $(PY) -m pytest -q -p no:cacheprovider -m "not slow and not services and not browser"

gallery:  ## every example drawing × prompt → $(GALLERY_OUT)/index.html
	$(S2M) gallery --examples examples --out $(GALLERY_OUT)

drawings:  ## regenerate examples/drawings/*.png (deterministic)
	$(PY) examples/make_drawings.py

eval:  ## metrics and the ablation table over the examples → $(EVAL_OUT)/metrics.md
	$(S2M) eval examples/drawings --prompts examples/prompts.tsv --out $(EVAL_OUT)

bench:  ## stage timings and scaling → bench/out/
	$(PY) bench/e2e.py
	$(PY) bench/scaling.py
