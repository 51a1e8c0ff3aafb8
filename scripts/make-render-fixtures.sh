#!/bin/sh
# Regenerates the rendered fixtures of tests/fixtures/render/ (PGM + true pose JSON each).
# hil/tests/render_fixtures.rs re-renders every one from its JSON and expects the same bytes.
set -eu
cd "$(dirname "$0")/.."
cargo build --release -q -p boatland-hil
sim=target/release/boatland-sim
out=tests/fixtures/render
r() { name=$1; shift; "$sim" render --out "$out" --name "$name" "$@"; }
r h0.25       --height 0.25 --seed 11
r h0.5        --height 0.5 --tilt 5 --yaw 20 --seed 12
r h1.0        --height 1.0 --tilt=-8 --offset 0.05 -0.03 --seed 13
r h2.0        --height 2.0 --yaw 90 --seed 14 --time 3
r h3.5        --height 3.5 --tilt 6 --seed 15 --time 5
r h5.0        --height 5.0 --offset -0.3 0.2 --seed 16 --time 8
r tilt25      --height 1.5 --tilt 25 --yaw=-30 --seed 17
r blur        --height 1.0 --blur 0.012 --seed 18
r glare       --height 1.2 --render-config "$out/glare.toml" --seed 19
r partial     --height 1.0 --offset -0.52 0.0 --seed 20
r dark        --height 2.0 --tilt 10 --render-config "$out/dark.toml" --seed 21
