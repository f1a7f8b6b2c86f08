#!/usr/bin/env bash
# Set up and run the fast test suite (what CI runs). Slow tests: scripts/test_slow.sh
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
. .venv/bin/activate
python -m pytest -q "$@"
