# sketchmotion set-up, demo, tests and benchmarks. `make demo` and `make test` create .venv first.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
OUT    ?= out/demo
MOCAP  ?= ../shared/mocap
DEMO_CLIP ?= $(MOCAP)/cmu_01_01_forward_jumps.bvh

.PHONY: setup demo test bench clean

$(STAMP): pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	# torch is pinned to the CPU build through constraints.txt (pyproject keeps torch>=2.2)
	$(BIN)/python -m pip install -q -c constraints.txt -e '.[test]'
	touch $(STAMP)

setup: $(STAMP)

demo: $(STAMP)
	@test -f "$(DEMO_CLIP)" || { echo "demo clip $(DEMO_CLIP) not found: set DEMO_CLIP=path/to/clip.bvh"; exit 1; }
	mkdir -p $(OUT)
	$(BIN)/sketchmotion info $(DEMO_CLIP)
	$(BIN)/sketchmotion physics $(DEMO_CLIP) --json -o $(OUT)/physics.json --plot $(OUT)/momentum.png
	$(BIN)/sketchmotion detect $(DEMO_CLIP) --json $(OUT)/contacts.json --plot $(OUT)/stages.png
	$(BIN)/sketchmotion export-character $(DEMO_CLIP) --format mjcf -o $(OUT)/character.xml
	$(BIN)/sketchmotion render $(DEMO_CLIP) --frames 1:1441 --fps 30 --contacts -o $(OUT)/motion.mp4
	@echo "demo written to $(OUT): physics.json, momentum.png, contacts.json, stages.png, character.xml, motion.mp4"

test: $(STAMP)
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	@for f in benchmarks/*.py; do echo "== $$f"; $(BIN)/python $$f || exit 1; done

clean:
	rm -rf $(VENV) out *.egg-info .pytest_cache .hypothesis
