# Two commands do all the set-up on a fresh machine:
#   make book   the whole book on the embedded sample (quick profile) -> book/_build/html
#   make test   the unit tests and the notebook checks (pytest --nbval)
# Both create .venv, install the pins and the package, and build the sample city.

PYTHON  ?= python3
PROFILE ?= quick
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.riskpred-installed
SAMPLE  := cache/sample_city
NBVAL   := tests/nbval_reference
# make test: notebooks papermill runs at once, then pytest-xdist workers (the notebooks
# run in one, the unit tests in the others)
TEST_WORKERS ?= 2
# make book: notebooks executed at once (the quick profile gives each kernel one torch thread)
BOOK_JOBS ?= 2

.PHONY: venv sample fetch notebooks book test nbval-reference clean

$(STAMP): requirements.txt pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q -r requirements.txt
	$(BIN)/python -m pip install -q --no-deps -e .
	touch $@

venv: $(STAMP)

sample: venv
	$(BIN)/riskpred sample-city --out $(SAMPLE)

# the public releases (ETH/UCY, released weights, the paper's heatmap counts) from where
# they are published; without network the chapters that need them say so in one line
fetch: venv
	$(BIN)/riskpred fetch-data --offline-ok

notebooks: sample fetch
	$(BIN)/riskpred book --profile $(PROFILE) --jobs $(BOOK_JOBS)

book: notebooks
	$(BIN)/jupyter-book build book/ -W --keep-going

# lint (ruff, configured in pyproject.toml), then the unit tests and nbval re-executing the
# committed ci-profile notebooks in $(NBVAL), every output compared with the committed one
test: sample fetch
	$(BIN)/ruff check .
	$(BIN)/pytest --nbval -n $(TEST_WORKERS) --dist loadgroup

# after a deliberate change of what a notebook shows: rewrite the references (review the diff)
nbval-reference: sample fetch
	$(BIN)/riskpred book --profile ci --out $(NBVAL) --jobs $(TEST_WORKERS) --force --reference

clean:
	rm -rf book/_build book/notebooks
