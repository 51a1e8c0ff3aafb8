# boatland: the two commands a newcomer needs are `make demo` and `make test`.
CARGO ?= cargo

.PHONY: setup build test eval bench clean

setup:
	@scripts/setup.sh

build: setup
	$(CARGO) build --release --workspace

# The whole suite, in release mode: the closed-loop landing tests fly hundreds of simulated
# episodes and are 20-50x slower unoptimised.
test: setup
	$(CARGO) test --release --workspace

# The paper's table, in simulated time.
eval: build
	$(CARGO) run --release -p boatland-hil --bin boatland-sim -- eval --suite paper-table

bench: setup
	$(CARGO) bench -p boatland-hil --bench sim

clean:
	$(CARGO) clean

# The main job. Until the MAVLink mock autopilot and the daemon land (issues 3 and 4), the demo
# flies one landing in-process: the controller core against the simulated world, a boat at
# 0.2 m/s, the paper's dual marker, and prints the touchdown report as JSON.
.PHONY: demo
demo: build
	$(CARGO) run --release -q -p boatland-hil --bin boatland-sim -- episode --suite paper-table --scenario linear-0.2/dual
