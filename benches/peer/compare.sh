#!/usr/bin/env bash
# The numba peer against forcesweep, one thread, on this machine: installs
# the peer's packages (requirements.txt) into a virtual environment beside
# cargo's target folder, builds forcesweep, checks that the peer computes the
# same metrics as `forcesweep simulate`, then alternates the two studies.
#   bash benches/peer/compare.sh [ROUNDS]
set -euo pipefail
cd "$(dirname "$0")/../.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-${XDG_CACHE_HOME:-$HOME/.cache}/forcesweep/target}"
venv="${PEER_VENV:-$(dirname "$CARGO_TARGET_DIR")/peer-venv}"
if [ ! -x "$venv/bin/python" ]; then
    python3 -m venv "$venv"
fi
"$venv/bin/pip" install -q -r benches/peer/requirements.txt
cargo build --release --locked --bin forcesweep
bin="$CARGO_TARGET_DIR/release/forcesweep"
"$venv/bin/python" benches/peer/peer.py check --forcesweep "$bin"
"$venv/bin/python" benches/peer/peer.py compare --forcesweep "$bin" --rounds "${1:-5}"
