#!/usr/bin/env bash
# Runs the cargo-fuzz targets of fuzz/ (issue 12): each for RUNS executions (default 10^7),
# starting from the seeds in fuzz/corpus/TARGET, growing a scratch corpus outside the repo.
#
#   scripts/fuzz.sh [TARGET ...]            # default: all four targets
#   RUNS=1000000 scripts/fuzz.sh link_decoder
#
# Needs the nightly toolchain and cargo-fuzz (`cargo install cargo-fuzz`). No sanitizer
# (`-s none`): the targets are safe Rust over the daemon's parsers, where a bug shows as a
# panic or a failed assertion, which libFuzzer reports with the input (fuzz/artifacts/).
# Prints one line per target: executions, seconds, executions per second, corpus size.
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
RUNS=${RUNS:-10000000}
WORK=${WORK:-/tmp/boatland-fuzz}
TARGETS=("$@")
[ ${#TARGETS[@]} -gt 0 ] || TARGETS=(link_decoder daemon_config socket_request frame_header)
cd "$ROOT/fuzz"
for t in "${TARGETS[@]}"; do
	mkdir -p "$WORK/$t"
	log="$WORK/$t.log"
	start=$(date +%s.%N)
	cargo +nightly fuzz run -s none "$t" "$WORK/$t" "corpus/$t" -- -runs="$RUNS" -print_final_stats=1 >"$log" 2>&1 || {
		echo "fuzz $t: FAILED (see $log and fuzz/artifacts/$t/)" >&2
		tail -30 "$log" >&2
		exit 1
	}
	end=$(date +%s.%N)
	execs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | grep -o '[0-9]*$' | tail -1)
	corpus=$(ls "$WORK/$t" | wc -l)
	python3 -c "import sys; e=int(sys.argv[1]); s=float(sys.argv[3])-float(sys.argv[2]); print(f'fuzz {sys.argv[4]}: {e} executions in {s:.0f} s ({e/s:,.0f}/s, build included), corpus {sys.argv[5]}, no crash')" "${execs:-0}" "$start" "$end" "$t" "$corpus"
done
