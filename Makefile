# The two entry points: `make reproduce` (the main job) and `make test`.
# Both create .venv on first use and install the project into it.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
comma  := ,
EXTRAS ?= dev,rl,peers,server,distributed
STAMP  := $(VENV)/.installed-$(subst $(comma),-,$(EXTRAS))

RUNS   ?= 2
TRIALS ?= 750
OUT    ?= results

.PHONY: install test test-slow lint reproduce reproduce-full demo bench clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e ".[$(EXTRAS)]"
	touch $(STAMP)

install: $(STAMP)

lint: $(STAMP)
	$(BIN)/ruff check emdb_kg sim tests bench
	$(BIN)/ruff format --check emdb_kg sim tests bench
	$(BIN)/mypy

# -n auto: one pytest worker per core (pytest-xdist)
test: lint
	$(BIN)/pytest -n auto --nbmake tests notebooks

test-slow: $(STAMP)
	$(BIN)/pytest -n auto -m slow

demo: $(STAMP)
	$(BIN)/emdb-kg demo --out $(OUT)/demo

reproduce: $(STAMP)
	$(BIN)/emdb-kg reproduce --out $(OUT) --runs $(RUNS) --trials $(TRIALS)

# The paper's full protocol (3 methods x 10 runs x 750 trials); its figure, summary,
# Table 2 and goal trees are kept under docs/results/.
reproduce-full: $(STAMP)
	$(BIN)/emdb-kg reproduce --out results/full --runs 10 --trials 750
	mkdir -p docs/results
	cp results/full/figure4.png results/full/summary.json results/full/table2.md \
	   results/full/goal-tree-*.html docs/results/

bench: $(STAMP)
	for f in bench/*_bench.py; do $(BIN)/python $$f || exit 1; done

clean:
	rm -rf $(VENV) build dist .pytest_cache .mypy_cache .ruff_cache .hypothesis
