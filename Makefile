# boatland: the two commands a newcomer needs are `make demo` and `make test`.
CARGO ?= cargo

.PHONY: setup interop-setup build test interop eval bench clean

setup:
	@scripts/setup.sh

# Independent MAVLink peers for the interop tests (pymavlink, MAVSDK in target/interop-venv).
interop-setup: setup
	@scripts/setup-interop.sh

build: setup
	$(CARGO) build --release --workspace

# The whole suite, in release mode: the closed-loop landing tests fly hundreds of simulated
# episodes and are 20-50x slower unoptimised. BOATLAND_REQUIRE_INTEROP=1 makes the interop
# tests fail, not skip, when their Python peers are missing.
test: setup interop-setup
	BOATLAND_REQUIRE_INTEROP=1 $(CARGO) test --release --workspace

interop: interop-setup
	BOATLAND_REQUIRE_INTEROP=1 $(CARGO) test --release -p boatland-hil --test autopilot_interop

# The paper's table, in simulated time.
eval: build
	$(CARGO) run --release -p boatland-hil --bin boatland-sim -- eval --suite paper-table

bench: setup
	$(CARGO) bench -p boatland-hil --bench sim --bench link
	$(CARGO) bench -p boatland --bench vision

clean:
	$(CARGO) clean

# The main job: the mock PX4 autopilot and the daemon as real processes on loopback UDP; arms,
# takes off from the deck of a boat going 1 m/s, triggers the landing through the control socket
# and prints the touchdown report (`--json` for one JSON line; `--scenario` picks another).
.PHONY: demo
demo: build
	$(CARGO) run --release -q -p boatland-hil --bin boatland-sim -- demo
