# sketchmotion set-up, demo, tests and benchmarks. `make demo` and `make test` create .venv first.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
OUT    ?= out/demo
MOCAP  ?= ../shared/mocap
DEMO_CLIP ?= $(MOCAP)/cmu_01_01_forward_jumps.bvh

.PHONY: setup demo test bench docs lab app clean js

# the 3D viewer's JavaScript: three.js from the npm registry (pinned by package-lock.json),
# bundled by esbuild into one ES module that ships inside the package
JS_BUNDLE := widgets/static/viewer3d.js
$(JS_BUNDLE): widgets/js/viewer3d.js widgets/js/package.json widgets/js/package-lock.json
	cd widgets/js && npm ci --no-audit --no-fund --loglevel=error && npm run --silent build

js: $(JS_BUNDLE)

$(STAMP): pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	# torch is pinned to the CPU build through constraints.txt (pyproject keeps torch>=2.2)
	$(BIN)/python -m pip install -q -c constraints.txt -e '.[test]'
	touch $(STAMP)

setup: $(STAMP) $(JS_BUNDLE)

demo: $(STAMP) $(JS_BUNDLE)
	mkdir -p $(OUT)
	# the main job: the paper's broad jump from a 3-DOF sketch -> motion.bvh, report.json, momentum.png, poses.png, motion.mp4
	$(BIN)/sketchmotion synthesize broad-jump -o $(OUT) --render
	# real data, when the shared mocap is present: physics and detected contacts of a CMU clip
	@if [ -f "$(DEMO_CLIP)" ]; then \
	  mkdir -p $(OUT)/mocap && \
	  $(BIN)/sketchmotion physics $(DEMO_CLIP) --json -o $(OUT)/mocap/physics.json --plot $(OUT)/mocap/momentum.png && \
	  $(BIN)/sketchmotion detect $(DEMO_CLIP) --json $(OUT)/mocap/contacts.json --plot $(OUT)/mocap/stages.png; \
	else echo "($(DEMO_CLIP) not found: skipping the mocap part)"; fi
	@echo "demo written to $(OUT): motion.bvh, report.json, momentum.png, poses.png, motion.mp4 (+ mocap/)"

test: $(STAMP) $(JS_BUNDLE)
	$(BIN)/python -m pytest -q

docs: $(STAMP) $(JS_BUNDLE)
	# the documentation site from docs/ (warnings are errors): docs/_build/html/index.html
	$(BIN)/python -m sphinx -E -W --keep-going -b html docs docs/_build/html

lab: $(STAMP) $(JS_BUNDLE)
	# the notebooks' extras (torch stays pinned), then JupyterLab on the tutorials
	$(BIN)/python -m pip install -q -c constraints.txt -e '.[notebooks]'
	$(BIN)/jupyter lab tutorials/

app: $(STAMP) $(JS_BUNDLE)
	# the sketcher as a web app (Voila: widgets only, code hidden) at http://localhost:8866
	$(BIN)/python -m pip install -q -c constraints.txt -e '.[notebooks]'
	$(BIN)/voila apps/sketcher.ipynb --no-browser --port=8866

bench: $(STAMP)
	@for f in benchmarks/*.py; do echo "== $$f"; $(BIN)/python $$f || exit 1; done

clean:
	rm -rf $(VENV) out *.egg-info .pytest_cache .hypothesis docs/_build widgets/js/node_modules widgets/static
