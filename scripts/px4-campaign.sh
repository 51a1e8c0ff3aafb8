#!/usr/bin/env bash
# Fly the daemon on real PX4 SIH through `boatland-sim bridge`, as a user does it, and keep every
# flight's files; then `scripts/campaign-table.py` turns them into the README's table.
#
#   scripts/px4-campaign.sh [--seeds "1 2 3"] [--only REGEX] [--instance N] OUTDIR
#   scripts/px4-campaign.sh --mock [--seeds "1 2 3"] [--only REGEX] OUTDIR
#
# Without --mock: for each boat of the `px4-flights` suite (static, linear-1.0, linear-2.0,
# circular-0.1-0.2), each camera path (rendered frames, LANDING_TARGET) and each seed: a fresh
# PX4 SIH (`start_px4.sh --lidarlite`, PX4 built per ../shared/peers/PX4.md; PX4_DIR, default
# ~/peers/px4), the bridge, the daemon from config/sitl-camera.toml or config/sitl.toml with only
# the link address (the bridge's daemon side) and the /tmp/boatland paths (to the flight's
# directory) changed, then `arm`, `takeoff --alt 4`, (the height at 3.8 m, 1 s of hover) `land` through the CLI. A flight ends with
# the bridge's touchdown line and the daemon's disarm (or after FLIGHT_S, default 150 s).
# With --mock: the same boats without wind against the mock (`boatland-sim demo --suite px4-sih
# --scenario S-calm`), the demo's JSON report and its kept daemon logs per flight.
#
# Per flight OUTDIR/<boat>-<frames|landing-target>-s<seed>/: bridge.out (its lines; the touchdown
# JSON), daemon.out, config.toml, bl/logs/controller.csv, px4/ (PX4's run directory with its
# .ulg logs). Mock: demo.json, demo.err, keep/ (the demo's directory, logs/controller.csv).
# HOVER_M (default 3.8): the height the take-off must reach before `land`.
# EXTRA_CONFIG (TOML, `\n` for newlines) is appended to every flight's daemon config, for a
# side-by-side of one setting (e.g. EXTRA_CONFIG='[controller.estimate]\nkalman_coupling_sigma = 0.0').
# STALL_S (PX4 flights only): SIGSTOP the daemon for that long once its status shows Land at
# STALL_AT_M (default 2) m or lower, as `boatland-sim faults`' daemon-sigstop cell does on the mock;
# what was done is in the flight's stall.out.
# Needs target/release/{boatland,boatland-sim} (cargo build --release --workspace). PX4 flights
# are real time: run nothing else heavy on the machine meanwhile.
set -euo pipefail

ROOT=$(cd "$(dirname "$0")/.." && pwd)
BIN=${BIN:-$ROOT/target/release}
PX4_DIR=${PX4_DIR:-$HOME/peers/px4}
START_PX4=${START_PX4:-$ROOT/../shared/peers/start_px4.sh}
FLIGHT_S=${FLIGHT_S:-150}
EXTRA_CONFIG=${EXTRA_CONFIG:-}
HOVER_M=${HOVER_M:-3.8}
STALL_S=${STALL_S:-}
STALL_AT_M=${STALL_AT_M:-2}
SEEDS="1 2 3"
ONLY=""
INSTANCE=0
MOCK=0
BOATS="static linear-1.0 linear-2.0 circular-0.1-0.2"
CAMERAS="frames landing-target"

usage() { sed -n '2,24p' "$0" | sed 's/^# \{0,1\}//'; }
while [ $# -gt 0 ]; do
	case "$1" in
		--seeds) SEEDS=$2; shift ;;
		--only) ONLY=$2; shift ;;
		--instance) INSTANCE=$2; shift ;;
		--mock) MOCK=1 ;;
		-h|--help) usage; exit 0 ;;
		-*) echo "px4-campaign.sh: unknown option $1" >&2; usage >&2; exit 2 ;;
		*) break ;;
	esac
	shift
done
[ $# -eq 1 ] || { usage >&2; exit 2; }
OUT=$1
mkdir -p "$OUT"
for b in boatland boatland-sim; do
	[ -x "$BIN/$b" ] || { echo "px4-campaign.sh: no $BIN/$b (cargo build --release --workspace)" >&2; exit 2; }
done

PIDS=()
stop_all() {
	for p in "${PIDS[@]}"; do kill "$p" 2>/dev/null || true; done
	for p in "${PIDS[@]}"; do wait "$p" 2>/dev/null || true; done
	PIDS=()
}
trap 'stop_all' EXIT

# Waits up to $2 s for file $1 to hold a line matching $3.
wait_for() {
	local i
	for ((i = 0; i < $2 * 10; i++)); do
		grep -q -- "$3" "$1" 2>/dev/null && return 0
		sleep 0.1
	done
	return 1
}

# Waits up to $3 s for the daemon's height (config $1) to reach $2 m: `takeoff` answers once the
# climb has begun; the landing starts from the hover at the take-off height, as the mock's does.
wait_height() {
	local i h
	for ((i = 0; i < $3 * 5; i++)); do
		h=$("$BIN/boatland" status --json --config "$1" 2>/dev/null | sed -n 's/.*"height_m":\([0-9.]*\).*/\1/p')
		[ -n "$h" ] && awk -v h="$h" -v m="$2" 'BEGIN { exit !(h >= m) }' && { sleep 1; return 0; }
		sleep 0.2
	done
	echo "the take-off did not reach $2 m in $3 s" >&2
	return 1
}

# The daemon (pid $2, config $1) stopped for STALL_S s once in Land at STALL_AT_M m or lower.
stall_daemon() {
	local i s h
	for ((i = 0; i < FLIGHT_S * 10; i++)); do
		s=$("$BIN/boatland" status --json --config "$1" 2>/dev/null) || { sleep 0.1; continue; }
		h=$(sed -n 's/.*"height_m":\([0-9.]*\).*/\1/p' <<<"$s")
		if grep -q '"phase":"land"' <<<"$s" && [ -n "$h" ] && awk -v h="$h" -v m="$STALL_AT_M" 'BEGIN { exit !(h <= m) }'; then
			echo "$(date -u +%H:%M:%S.%N) SIGSTOP at height $h m for $STALL_S s"
			kill -STOP "$2"; sleep "$STALL_S"; kill -CONT "$2"
			echo "$(date -u +%H:%M:%S.%N) SIGCONT"
			return 0
		fi
		sleep 0.1
	done
	echo "never in Land at $STALL_AT_M m"
}

fly_mock() { # boat camera seed dir
	local target=camera
	[ "$2" = landing-target ] && target=landing-target
	rm -rf "$4/keep"
	"$BIN/boatland-sim" demo --suite px4-sih --scenario "$1-calm" --target "$target" --seed "$3" \
		--json --keep "$4/keep" >"$4/demo.json" 2>"$4/demo.err" || true
}

fly_px4() { # boat camera seed dir
	local dir=$4 cfg=$4/config.toml src=config/sitl-camera.toml cam=frames
	if [ "$2" = landing-target ]; then src=config/sitl.toml; cam=landing-target; fi
	rm -rf "$dir/px4" "$dir/bl"
	mkdir -p "$dir/bl"
	local out
	out=$(PX4_DIR=$PX4_DIR "$START_PX4" --lidarlite --instance "$INSTANCE" --rundir "$dir/px4" 2>&1) || {
		echo "$out" >"$dir/px4-start.err"; echo "PX4 did not start (see $dir/px4-start.err)" >&2; return 1; }
	PIDS+=("$(sed -n 's/.*PX4_PID=\([0-9]*\).*/\1/p' <<<"$out" | head -1)")
	"$BIN/boatland-sim" bridge --suite px4-flights --scenario "$1" --seed "$3" --camera "$cam" \
		--sitl "udpin:0.0.0.0:$((14540 + INSTANCE))" --json --stats-every 5 \
		>"$dir/bridge.out" 2>"$dir/bridge.err" &
	PIDS+=($!)
	wait_for "$dir/bridge.out" 10 '^daemon ' || { echo "the bridge did not start" >&2; return 1; }
	local daemon_addr
	daemon_addr=$(sed -n 's/^daemon //p' "$dir/bridge.out" | head -1)
	sed -e "s|udpout:127.0.0.1:14540|udpout:$daemon_addr|" -e "s|/tmp/boatland|$dir/bl|g" "$ROOT/$src" >"$cfg"
	if [ -n "$EXTRA_CONFIG" ]; then printf '\n%b\n' "$EXTRA_CONFIG" >>"$cfg"; fi
	"$BIN/boatland" run --config "$cfg" >"$dir/daemon.out" 2>&1 &
	local daemon_pid=$!
	PIDS+=($daemon_pid)
	local i
	for ((i = 0; i < 100; i++)); do [ -S "$dir/bl/boatland.sock" ] && break; sleep 0.1; done
	sleep 2 # the link up and the first telemetry in
	[ -n "$STALL_S" ] && { stall_daemon "$cfg" "$daemon_pid" >"$dir/stall.out" 2>&1 & PIDS+=($!); }
	{
		"$BIN/boatland" arm --config "$cfg" &&
		"$BIN/boatland" takeoff --alt 4 --config "$cfg" &&
		wait_height "$cfg" "$HOVER_M" 30 &&
		"$BIN/boatland" land --config "$cfg"
	} >"$dir/cli.out" 2>&1 || echo "a CLI command failed (see $dir/cli.out)" >&2
	wait_for "$dir/bridge.out" "$FLIGHT_S" '"verdict"' || echo "no touchdown within ${FLIGHT_S} s" >&2
	for ((i = 0; i < 200; i++)); do # the daemon's disarm, once PX4 reports ON_GROUND
		"$BIN/boatland" status --json --config "$cfg" 2>/dev/null | grep -q '"armed":false' && break
		sleep 0.1
	done
	"$BIN/boatland" status --json --config "$cfg" >"$dir/status.json" 2>/dev/null || true
	stop_all
}

for boat in $BOATS; do
	for cam in $CAMERAS; do
		for seed in $SEEDS; do
			name=$boat-$cam-s$seed
			[ -n "$ONLY" ] && ! [[ $name =~ $ONLY ]] && continue
			dir=$OUT/$name
			mkdir -p "$dir"
			echo "$(date -u +%H:%M:%S) $name" >&2
			if [ $MOCK = 1 ]; then fly_mock "$boat" "$cam" "$seed" "$dir"; else fly_px4 "$boat" "$cam" "$seed" "$dir" || stop_all; fi
		done
	done
done
