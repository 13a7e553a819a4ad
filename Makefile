# Convenience targets; the README's commands are the reference.
S2M ?= .venv/bin/sketch2motion
PY ?= .venv/bin/python
GALLERY_OUT ?= gallery
EVAL_OUT ?= eval-out

.PHONY: gallery drawings eval bench

gallery:  ## every example drawing × prompt → $(GALLERY_OUT)/index.html
	$(S2M) gallery --examples examples --out $(GALLERY_OUT)

drawings:  ## regenerate examples/drawings/*.png (deterministic)
	$(PY) examples/make_drawings.py

eval:  ## metrics and the ablation table over the examples → $(EVAL_OUT)/metrics.md
	$(S2M) eval examples/drawings --prompts examples/prompts.tsv --out $(EVAL_OUT)

bench:  ## stage timings and scaling → bench/out/
	$(PY) bench/e2e.py
	$(PY) bench/scaling.py
