# Crease: `make demo` runs the main job end to end; `make test` is the full check (CI runs it).
CARGO ?= cargo
BIN := target/release/crease
DEMO := out/demo

.PHONY: all build demo test bench fuzz clean

all: build

build:
	$(CARGO) build --release

demo: build
	@mkdir -p $(DEMO)
	$(CARGO) run --release --quiet --example shapes -- $(DEMO)
	$(BIN) sample $(DEMO)/torus.obj -o $(DEMO)/torus_noisy.ply --points 50000 --noise 1.5 --seed 1
	$(BIN) convert $(DEMO)/torus_noisy.ply $(DEMO)/torus_noisy.bin
	$(BIN) info $(DEMO)/torus_noisy.bin
	$(BIN) normals $(DEMO)/torus_noisy.bin -o $(DEMO)/torus_normals.ply
	$(BIN) eval $(DEMO)/torus_normals.ply --reference $(DEMO)/torus.obj
	@echo
	@echo "demo outputs in $(DEMO)/:"
	@echo "  torus.obj            reference mesh"
	@echo "  torus_noisy.ply      50k samples, noise 1.5 delta along the normals"
	@echo "  torus_noisy.bin      the same points without normals (.bin xyz)"
	@echo "  torus_normals.ply    oriented PCA normals recomputed from the bare points"

test:
	$(CARGO) fmt --check
	$(CARGO) clippy --all-targets -- -D warnings
	$(CARGO) test

bench:
	$(CARGO) bench --bench core

clean:
	rm -rf out
	$(CARGO) clean
