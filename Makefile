PY ?= python3
OUT ?= out

.PHONY: install demo test lint bench gallery stress

install:
	$(PY) -m pip install -q -e ".[test,bench,gallery,cluster]"

demo: install
	$(PY) -m sdf_fracture.cli demo --out $(OUT)

test: install
	$(PY) -m pytest -q -rs tests

stress: install
	$(PY) benchmarks/stress.py --cases 1000

gallery: install
	$(PY) -m sdf_fracture.cli gallery --out gallery

lint:
	$(PY) -m ruff format --check sdf_fracture tests benchmarks gallery patterns
	$(PY) -m ruff check sdf_fracture tests benchmarks gallery patterns

bench: install
	$(PY) benchmarks/bench_core.py
	$(PY) benchmarks/bench_patterns.py
	$(PY) benchmarks/bench_sampling.py
	$(PY) benchmarks/bench_meshing.py
	$(PY) benchmarks/bench_fracture.py
	$(PY) benchmarks/bench_render.py
	$(PY) benchmarks/bench_speed.py
	$(PY) benchmarks/bench_memory.py
	$(PY) benchmarks/bench_mesh.py
	$(PY) benchmarks/bench_destruction.py
	$(PY) benchmarks/bench_batch.py
	$(PY) benchmarks/bench_split.py
